"""The paper's five results, judged from a report's numbers: holds, fails, or cannot be decided.

Paillusson & Frenkel's claims (Figs. 1-5) as tests on the summary that
:func:`analysis.report.analyze` returns (and the volumes it was computed from). Each
:class:`Claim` carries the paper's number, ours with its error or the test's power, a
verdict, and, when the data cannot decide, what size would. Verdict words:

* **holds**: the data show the paper's effect beyond its error;
* **fails**: the data show the opposite, or its absence where the test had the power to see it;
* **cannot be decided at this size**: neither; ``to_decide`` says what would decide it.

What keeps a verdict from outrunning its power: claim 4a fails, and 4c holds, only where the
replicas' spread is bounded (its upper bound at 1 - 0.05 / k over the k amplitudes of the
claim) below the spread at which the paper's own test would reject only 5 % of the time
(PAPER_GAP_BAR_SD); claim 2 never fails, and 3b is never judged, on equilibrium steps found
at a KS resolution coarser than I_RESOLVED_EPS; 3b compares only equal replica counts
(`tapsuite analyze --common-replicas`), and I's error is floored at one tap; claim 5 fails
only at the size where the paper's curvature is detectable (EDWARDS_CURVATURE_REPLICAS); claim 3a is the
weighted least-squares slope of <V>(A), each <V> the replicas' time averages over one window
common to every amplitude, from the latest burn-in the replica test used (Spearman beside it:
with six amplitudes one neighbour swap already misses p = 0.01); 4b orders spreads only by
non-overlapping intervals; 4c fails only where a spread is bounded *above* PAPER_GAP_BAR_SD
(the symmetric of 4a's failure); a "size that would decide" is projected with the test's own
law (the F distribution of the replica test, the verdict's own t quantile for 3a).

A run at another bed size maps the paper's amplitudes onto its own by a factor
(``amplitude_factor``: the reproduction's N = 250 uses A' = 0.50 A, studies/reproduction);
an amplitude the run does not have makes its claims "not run".
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from analysis.exact import spearman_exact
from analysis.render import flatten
from analysis.replica_ergodicity import MAX_BATCHES, spread_bound
from analysis.scope import EDWARDS_CURVATURE_REPLICAS, I_RESOLVED_EPS, RESOLVED_EPS, replicas_for_eps

HOLDS, FAILS, UNDECIDED, NOT_RUN = "holds", "fails", "cannot be decided at this size", "not run"
#: The paper's amplitudes of each claim.
FIG1_AMPLITUDE = 6.0
I_RISE, I_FALL = (6.0, 7.5), (7.5, 8.0)
NONERGODIC, ERGODIC = (4.5, 6.5, 7.5), (7.9, 8.0)
I_PAPER = {7.5: 164}
#: Two-sided z for "beyond the error" (95 %), and the narrowing bootstrap's resamples and seed.
Z = 1.96
BOOTSTRAP, SEED = 1000, 20120601
#: Claim 2's "much later": I(A) at least this many times the first tap at which the k = 1
#: criterion holds (the paper: the k = 1 test passes within a few taps, I(7.5) = 164).
LATER_FACTOR = 3.0
#: ... and at least this many taps later: with the k = 1 pass at tap 0 or 1 a factor alone would
#: call I = 4 "much later" (the paper's gap is ~160 taps).
LATER_MIN_TAPS = 10
#: The replica spread (ensemble sd) below which the paper's own Fig. 4 test would reject
#: ergodicity only 5 % of the time: KS at 99 % (eps* = 1.63 sqrt(1/1000 + 1/2000) = 0.063)
#: between ~1000 uncorrelated trajectory values, whose mean sits mu ~ N(0, sigma_r) off the
#: ensemble's, and ~2000 ensemble values. Simulated (1500 ensembles per sigma_r, normal
#: values; tests/test_analysis_claims.py checks it): rejection 0.009 at 0, 0.027 at 0.03,
#: 0.078 at 0.05, 0.28 at 0.1, 0.45 at 0.158, so 5 % at ~0.04. A spread bounded below it (the
#: upper bound at 1 - 0.05 / k over the k amplitudes of the claim) makes the paper's rejection
#: a 5 % event: claim 4a fails there, and 4c holds when both ergodic amplitudes are bounded
#: below it (or below the smallest spread measured at the nonergodic amplitudes, if smaller).
PAPER_GAP_BAR_SD = 0.04
#: Claims 2 and 3b judge equilibrium steps; one found at a KS resolution coarser than
#: I_RESOLVED_EPS (analysis.scope) cannot show the paper's relaxation, so they are not judged
#: there. I's bootstrap error is floored at one tap.
I_SE_FLOOR = 1.0


@dataclass
class Claim:
    id: str
    claim: str
    paper: str
    ours: str
    verdict: str
    to_decide: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def _key(a: float) -> str:
    return repr(float(a))


class _Map:
    """The paper's amplitude -> the run's, by the factor, matched to 1e-6 relative."""

    def __init__(self, amplitudes, factor: float):
        self.amps = [float(a) for a in amplitudes]
        self.factor = float(factor)

    def __call__(self, paper_a: float) -> float | None:
        want = self.factor * paper_a
        hit = [a for a in self.amps if math.isclose(a, want, rel_tol=1e-6, abs_tol=1e-9)]
        return hit[0] if hit else None

    def label(self, paper_a: float) -> str:
        a = self(paper_a)
        return f"A = {paper_a:g}" if self.factor == 1 else f"A = {paper_a:g} (here {a if a is not None else self.factor * paper_a:g})"


def _fmt(x, se=None) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    if se is None or not math.isfinite(se) or se <= 0:
        return f"{x:.4g}"
    digits = max(0, -int(math.floor(math.log10(se))) + 1)
    return f"{x:.{digits}f} ± {se:.{digits}f}"


def _eps(c: dict) -> float:
    """A convergence entry's eps* (NaN when the summary has none)."""
    return float(c["eps_star"]) if c.get("eps_star") is not None else math.nan


def _replicas_to_tell(n: int, effect: float, se: float, z: float = Z) -> int | None:
    """Replicas at which an effect of this size lies ``z`` errors from 0, errors ~ 1/sqrt(n)."""
    if not (math.isfinite(effect) and math.isfinite(se) and math.isfinite(z)) or effect == 0 or se <= 0:
        return None
    return int(math.ceil(n * (z * se / abs(effect)) ** 2))


#: Claim 3a's window must leave at least this many taps after its start.
MIN_WINDOW_TAPS = 10


def common_window(summary: dict, ensembles: dict) -> tuple[tuple[int | None, int], str]:
    """(first, last) tap of the window every amplitude's <V> is averaged over, and why: the latest
    burn-in the replica test used at any amplitude (--replica-burn-in, or I(A) + 1 if later), or,
    where it did not run, I(A) + 1 (half the taps if not converged); None when fewer than
    MIN_WINDOW_TAPS taps would remain (first None)."""
    rep, conv = summary.get("replica_ergodicity") or {}, summary["convergence"]
    given = (summary.get("settings") or {}).get("replica_burn_in")
    starts = {}
    for a in summary["amplitudes"]:
        e, c = rep.get(_key(a)), conv.get(_key(a)) or {}
        taps = ensembles[a].shape[1] - 1
        b = (int(e["burn_in"]) if e and e.get("burn_in") is not None else
             int(c["I"]) + 1 if c.get("converged") and c.get("I") is not None else (taps + 1) // 2)
        starts[float(a)] = max(b, int(given)) if given is not None else b
    if not starts:
        return (None, 0), "no amplitude"
    a_max = max(starts, key=starts.get)
    start, last = starts[a_max], min(e.shape[1] for e in ensembles.values()) - 1
    origin = f"the latest burn-in, A = {a_max:g}'s"
    if start > last - MIN_WINDOW_TAPS:
        return (None, last), f"{origin} at tap {start} leaves fewer than {MIN_WINDOW_TAPS} taps"
    return (start, last), origin


def window_mean(ensemble, start: int) -> tuple[float, float | None, int]:
    """<V> over taps start..T: the mean of the complete replicas' time averages, its standard
    error over the replicas (independent runs), and their number."""
    e = np.asarray(ensemble, dtype=np.float64)
    e = e[np.isfinite(e).all(axis=1)]
    avg = e[:, start:].mean(axis=1)
    if len(avg) < 2:
        return (float(avg.mean()) if len(avg) else math.nan), None, len(avg)
    return float(avg.mean()), float(avg.std(ddof=1) / math.sqrt(len(avg))), len(avg)


def narrowing(ensemble, invariant_tap: int, *, seed: int = SEED, resamples: int = BOOTSTRAP):
    """sd of the invariant tap's volumes over the prepared beds' (tap 0), with a paired
    replica-bootstrap standard error: (ratio, se, n)."""
    e = np.asarray(ensemble, dtype=np.float64)
    e = e[np.isfinite(e).all(axis=1)]
    x0, x1 = e[:, 0], e[:, invariant_tap]
    ratio = float(np.std(x1, ddof=1) / np.std(x0, ddof=1))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x0), size=(resamples, len(x0)))
    with np.errstate(divide="ignore", invalid="ignore"):  # a resample of one repeated bed has sd 0
        boot = np.std(x1[idx], axis=1, ddof=1) / np.std(x0[idx], axis=1, ddof=1)
    boot = boot[np.isfinite(boot)]
    return ratio, (float(np.std(boot, ddof=1)) if len(boot) > 1 else math.nan), len(x0)


def judge(summary: dict, ensembles: dict, *, amplitude_factor: float = 1.0) -> list[Claim]:
    """The claims, judged on a report summary and its ensembles ({A: replicas x taps})."""
    conv, rep, erg = summary["convergence"], summary.get("replica_ergodicity") or {}, summary.get("ergodicity") or {}
    m = _Map(summary["amplitudes"], amplitude_factor)
    out: list[Claim] = []

    # --- 1. narrowing to an invariant shape at A = 6
    a = m(FIG1_AMPLITUDE)
    if a is None:
        out.append(Claim("1", "histograms narrow from rho_0 and reach an invariant shape", "Fig. 1 (A = 6)",
                         "", NOT_RUN))
    else:
        c = conv[_key(a)]
        ratio, se, n = narrowing(ensembles[a], int(c["invariant_tap"]))
        eps1 = _eps(c)
        ours = (f"sd(invariant) / sd(rho_0) = {_fmt(ratio, se)} ({n} replicas, tap {c['invariant_tap']}); "
                f"invariant: {c['verdict'] or ('converged' if c['converged'] else 'never converges')} "
                f"at eps* = {eps1:.2g}")
        # the invariant shape counts only where KS resolves the histograms' coarse features
        if ratio + Z * se < 1 and c["converged"] and eps1 <= RESOLVED_EPS:
            v, need = HOLDS, ""
        elif ratio + Z * se < 1 and c["converged"]:
            v, need = UNDECIDED, (f"narrowed, but the invariant shape is seen only at eps* = {eps1:.2g}"
                                  + (f": ~{replicas_for_eps(RESOLVED_EPS, eps1, n)} replicas resolve {RESOLVED_EPS:g}"
                                     if math.isfinite(eps1) else ""))
        elif ratio - Z * se > 1:
            v, need = FAILS, ""
        else:
            # not converged within the run (or not testable) is a finite window, not the opposite
            v = UNDECIDED
            k = _replicas_to_tell(n, 1 - ratio, se)
            if c["converged"]:
                window = ""
            elif c["verdict"] == "never converges":
                taps = f"'s {int(c['taps'])} taps" if c.get("taps") is not None else ""
                window = f"no invariant shape within the run{taps}: a longer run"
            else:
                window = f"the convergence test: {c.get('reason') or c['verdict']}"
            need = "; ".join(x for x in (
                f"~{k} replicas to tell the narrowing" if k and ratio + Z * se >= 1 else "", window) if x)
        out.append(Claim("1", "histograms narrow from rho_0 and reach an invariant shape",
                         f"Fig. 1 ({m.label(FIG1_AMPLITUDE)})", ours, v, need))

    # --- 2. the k = 1 test passes early, I(A) is much later: I at least LATER_FACTOR times the
    # first tap at which the k = 1 criterion holds, beyond I's bootstrap error
    rows, verdicts, needs = [], [], []
    for pa in sorted({I_RISE[0], I_RISE[1], I_FALL[1]}):
        a = m(pa)
        if a is None:
            continue
        c = conv[_key(a)]
        k1, i, ise = c.get("first_k1_below"), c.get("I"), c.get("I_se")
        eps = _eps(c)
        rows.append(f"{m.label(pa)}: k = 1 below eps* from tap {k1}, I = {_fmt(i, ise)} (eps* = {eps:.2g})")
        if c["converged"] and k1 is not None and ise is not None:
            ise = max(float(ise), I_SE_FLOOR)
            bar = max(LATER_FACTOR * max(int(k1), 1), int(k1) + LATER_MIN_TAPS)
            if i - Z * ise > bar:
                verdicts.append(HOLDS)
            elif i + Z * ise < bar and eps <= I_RESOLVED_EPS:
                verdicts.append(FAILS)
            elif not eps <= I_RESOLVED_EPS:   # early or not, a coarse I cannot show the paper's relaxation
                verdicts.append(UNDECIDED)
                more = (f": ~{replicas_for_eps(I_RESOLVED_EPS, eps, int(c['n_replicas']))} replicas"
                        if math.isfinite(eps) else "")
                needs.append(f"{m.label(pa)}: I = {_fmt(i, ise)} at eps* = {eps:.2g}: the test cannot "
                             f"see the paper's slow relaxation (eps* <= {I_RESOLVED_EPS:.3g}{more})")
            else:
                verdicts.append(UNDECIDED)
                needs.append(f"{m.label(pa)}: I = {_fmt(i, ise)} against tap {bar:g} ({LATER_FACTOR:g} x tap {k1}, "
                             f"and {LATER_MIN_TAPS} taps later at least): a smaller error on I (more replicas)")
        else:
            verdicts.append(UNDECIDED)
            needs.append(f"{m.label(pa)}: {c.get('reason') or c['verdict']}")
    v = (NOT_RUN if not rows else HOLDS if verdicts and all(x == HOLDS for x in verdicts)
         else FAILS if FAILS in verdicts else UNDECIDED)
    out.append(Claim("2", f"D[rho_i, rho_i+1] falls below eps* early, yet I(A) is much later (here: I >= "
                          f"{LATER_FACTOR:g} x the first k = 1 pass and {LATER_MIN_TAPS} taps after it, "
                          "beyond I's error)",
                     f"I(7.5) = {I_PAPER[7.5]}", "; ".join(rows), v, "; ".join(needs)))

    # --- 3a. <V> grows with A
    amps = sorted(float(x) for x in summary["amplitudes"])
    (start, last), origin = common_window(summary, ensembles)
    means = [window_mean(ensembles[x], start) for x in amps] if start is not None else []
    vols, ses, counts = (list(t) for t in zip(*means)) if means else ([], [], [])
    n3 = min(counts, default=0)
    if len(amps) >= 2 and means and all(e is not None and math.isfinite(e) and e > 0 for e in ses):
        # the weighted least-squares slope of <V> against A with its error (each <V> the mean of
        # independent replicas' time averages over one window common to every amplitude, so that
        # no amplitude's mean includes taps another's excludes); Spearman beside it
        w = 1.0 / np.asarray(ses) ** 2
        x, y = np.asarray(amps), np.asarray(vols)
        xm = float(np.sum(w * x) / np.sum(w))
        sxx = float(np.sum(w * (x - xm) ** 2))
        slope = float(np.sum(w * (x - xm) * y) / sxx)
        slope_se = 1.0 / math.sqrt(sxx)
        # the errors are the replicas' own, each from n3 replicas: Student t with n3 - 1 degrees
        # of freedom; where the scatter about the line exceeds them (chi^2 / dof > 1), the error
        # is the scatter's, with k - 2 degrees of freedom (Birge's ratio)
        z3 = float(stats.t.ppf(0.975, n3 - 1)) if n3 >= 2 else math.inf
        birge = 1.0
        if len(amps) >= 3:
            icpt = float(np.sum(w * y) / np.sum(w)) - slope * xm
            chi2 = float(np.sum(w * (y - icpt - slope * x) ** 2))
            birge = chi2 / (len(amps) - 2)
            if birge > 1.0:
                slope_se *= math.sqrt(birge)
                z3 = float(stats.t.ppf(0.975, len(amps) - 2))
        steps = [(vols[i + 1] - vols[i]) / math.hypot(ses[i], ses[i + 1]) for i in range(len(amps) - 1)]
        sp = spearman_exact(amps, vols) if len(amps) >= 3 else None
        ours = (f"d<V>/dA = {_fmt(slope, slope_se)} (weighted least squares, {len(amps)} amplitudes, "
                f"{n3} replicas' averages over taps {start}-{last}, "
                f"from {origin}"
                + (f"; scatter about the line chi^2/dof = {birge:.2g}" if birge > 1 else "") + "); "
                + (f"Spearman rho = {sp.rho:.2f}, exact p = {sp.pvalue:.2g}; " if sp else "")
                + f"neighbour steps in errors: {', '.join(f'{z:+.1f}' for z in steps)}")
        if slope > z3 * slope_se:
            v, need = HOLDS, ""
        elif slope < -z3 * slope_se:
            v, need = FAILS, ""
        else:
            v = UNDECIDED
            # at the verdict's own quantile; the scatter counted as if it shrank with the
            # replicas, so a lower bound where it is curvature rather than noise
            k = _replicas_to_tell(n3, slope, slope_se, z=z3)
            need = ((f"~{k} replicas per amplitude if the slope stays as measured"
                     + (" (at least: the scatter about the line may not shrink with replicas)" if birge > 1 else ""))
                    if k else "smaller errors on <V>")
    else:
        ours, v = f"{len(amps)} amplitudes", UNDECIDED
        need = ("at least 2 amplitudes with errors on <V>" if start is not None or len(amps) < 2
                else f"a window common to every amplitude ({origin})")
    out.append(Claim("3a", "<V> grows with A", "Fig. 3", ours, v, need))

    # --- 3b. I(A) non-monotonic: rises 6 -> 7.5, falls 7.5 -> 8
    def step(p1, p2):
        a1, a2 = m(p1), m(p2)
        if a1 is None or a2 is None:
            return None, f"{p1:g} -> {p2:g}: not run"
        c1, c2 = conv[_key(a1)], conv[_key(a2)]
        if not (c1["converged"] and c2["converged"]) or c1.get("I_se") is None or c2.get("I_se") is None:
            return None, f"I({p1:g}) = {_fmt(c1.get('I'), c1.get('I_se'))}, I({p2:g}) = {_fmt(c2.get('I'), c2.get('I_se'))}"
        d = c2["I"] - c1["I"]
        se = math.hypot(max(c1["I_se"], I_SE_FLOOR), max(c2["I_se"], I_SE_FLOOR))
        return (d, se), f"I({p2:g}) - I({p1:g}) = {_fmt(float(d), se)}"
    rise, rtext = step(*I_RISE)
    fall, ftext = step(*I_FALL)
    three = [conv[_key(m(pa))] for pa in (*I_RISE, I_FALL[1])] if rise is not None and fall is not None else []
    ns3b, eps3 = {int(c["n_replicas"]) for c in three}, [_eps(c) for c in three]
    if (rise is None and rtext.endswith("not run")) or (fall is None and ftext.endswith("not run")):
        v, need = NOT_RUN, ""
    elif rise is None or fall is None:
        v, need = UNDECIDED, "an equilibrium step with a bootstrap error at each of the three amplitudes"
    elif len(ns3b) > 1:
        # I depends on the replica count (eps* does): only the same n at every amplitude compares
        v, need = UNDECIDED, f"the same replica count at the three amplitudes (now {sorted(ns3b)})"
    elif not all(e <= I_RESOLVED_EPS for e in eps3):
        worst = max((e for e in eps3 if math.isfinite(e)), default=math.nan)
        more = f": ~{replicas_for_eps(I_RESOLVED_EPS, worst, min(ns3b))} replicas" if math.isfinite(worst) else ""
        v, need = UNDECIDED, f"I resolved at eps* <= {I_RESOLVED_EPS:.3g} (now {_fmt(worst)}{more})"
    else:
        up, down = rise[0] > Z * rise[1], fall[0] < -Z * fall[1]
        if up and down:
            v, need = HOLDS, ""
        elif rise[0] < -Z * rise[1] or fall[0] > Z * fall[1]:
            v, need = FAILS, ""
        else:
            v = UNDECIDED
            n = int(conv[_key(m(I_RISE[1]))]["n_replicas"])
            ks = [k for k in (_replicas_to_tell(n, *rise) if not up else None,
                              _replicas_to_tell(n, *fall) if not down else None) if k]
            need = f"~{max(ks)} replicas" if ks else "a larger difference of I"
    out.append(Claim("3b", "I(A) rises from 6.0 to 7.5 and falls from 7.5 to 8.0", "Fig. 3",
                     f"{rtext}; {ftext}", v, need))

    # --- 4. ergodicity: nonergodic at 4.5, 6.5, 7.5 (the gap growing as A falls); ergodic at 7.9, 8.
    # One source for all five amplitudes: the test across replicas when it ran at all of them,
    # else the trajectory test. A "consistent" verdict counts only where it bounds the gap: across
    # replicas, the spread's upper bound at 1 - 0.05 / k (k amplitudes tested together) below
    # PAPER_GAP_BAR_SD (and below the smallest spread measured at the nonergodic amplitudes,
    # for claim 4c); by trajectory, its detectable shift below the same.
    amps4 = NONERGODIC + ERGODIC
    mapped = {pa: m(pa) for pa in amps4}
    # the replica test wherever it ran at every amplitude this run maps (an amplitude the run does
    # not have leaves its claim "not run", not a switch to the trajectory test)
    run_here = [a for a in mapped.values() if a is not None]
    use_rep = bool(run_here) and all(_key(a) in rep for a in run_here)
    src = rep if use_rep else erg
    res = {pa: (src.get(_key(a)) if a is not None else None) for pa, a in mapped.items()}

    def word(e):
        t = str(e.get("outcome") or e.get("verdict", ""))
        if t.startswith(("nonergodic", "replica averages disagree")):
            return "nonergodic"
        return "ergodic" if t.startswith("consistent") else "undecided"

    def bound(e, k):
        """The largest spread (ensemble sd) the data allow at 1 - 0.05 / k, or the trajectory
        test's detectable shift; None when the test did not run."""
        if not use_rep:
            return e.get("detectable_shift_sd")
        f, w, r, b = (e.get(x) for x in ("f_statistic", "within_fraction", "replicas", "batches"))
        if None in (f, w, r, b) or not (math.isfinite(f) and math.isfinite(w)) or b < 2:
            return None
        return spread_bound(f, int(r), int(b), w, 0.05 / k)

    words = {pa: word(e) if e else None for pa, e in res.items()}
    spreads = [res[pa].get("between_fraction") for pa in NONERGODIC
               if words[pa] == "nonergodic" and res[pa].get("between_fraction") is not None]
    tol = min([PAPER_GAP_BAR_SD] + spreads)
    def k_of(pa):            # the amplitudes claim 4a or 4c tests together
        return len(NONERGODIC) if pa in NONERGODIC else len(ERGODIC)
    bounds = {pa: (bound(e, k_of(pa)) if e else None) for pa, e in res.items()}
    bounded = {pa: (b is not None and b < (PAPER_GAP_BAR_SD if pa in NONERGODIC else tol))
               for pa, b in bounds.items()}

    def txt(pa):
        e = res[pa]
        if e is None:
            return "not run"
        d = bounds[pa]
        what = ("" if d is None or words[pa] == "nonergodic" else
                f"; spread <= {d:.2g} sd at {100 * (1 - 0.05 / k_of(pa)):.3g} %" if use_rep
                else f"; detects shifts >= {d:.2g} sd")
        head = str(e.get("verdict")).split(": could")[0].split(": their spread")[0]
        if words[pa] == "nonergodic" and use_rep:
            # what a disagreement shows, kept: the window it was seen over and its two readings
            head += (f"; spread {e['between_fraction']:.2g} sd" if e.get("between_fraction") is not None else "")
            if e.get("between_low") is not None and math.isfinite(e["between_low"]):
                head += f" [{e['between_low']:.2g}, {e['between_high']:.2g}]"
            if e.get("taps") is not None:
                head += f" over {int(e['taps'])} taps: nonergodic, or mixing slower than that window"
            return head
        return (head + what + (f"; spread {e['between_fraction']:.2g} sd" if words[pa] == "nonergodic"
                               and e.get("between_fraction") is not None else ""))

    source = ("across the replicas" if use_rep else "by trajectory" if any(r is not None for r in res.values())
              else "neither across the replicas nor by trajectory at every amplitude")
    ws = [words[pa] for pa in NONERGODIC]
    if None in ws:
        v4a, need4a = NOT_RUN, ""
    elif all(w == "nonergodic" for w in ws):
        v4a, need4a = HOLDS, ""
    elif any(w == "ergodic" and bounded[pa] for pa, w in zip(NONERGODIC, ws)):
        # in the time averages: the replica test compares first moments only, so a difference in
        # the distributions' shape (what the paper's KS test sees) is not excluded
        v4a = FAILS
        need4a = ("in the means: " + ", ".join(m.label(pa) for pa, w in zip(NONERGODIC, ws) if w == "ergodic"
                                               and bounded[pa])
                  + " bounded below the bar; a difference of shape between the replicas' histograms is not "
                    "tested (the paper's KS compares whole distributions)") if use_rep else ""
    else:
        v4a = UNDECIDED
        need4a = "; ".join(f"{m.label(pa)}: " + (f"{res[pa].get('verdict')}" if words[pa] != "ergodic" else
                                                 f"consistent, but a gap up to "
                                                 f"{f'{bounds[pa]:.2g}' if bounds[pa] is not None else 'n/a'} sd is allowed "
                                                 f"(to fail the claim: bounded below {PAPER_GAP_BAR_SD:.2g} sd, "
                                                 "where the paper's test would reject 5 % of the time"
                                                 + _to_bound(res[pa], PAPER_GAP_BAR_SD, 0.05 / k_of(pa)) + ")")
                           for pa in NONERGODIC if words[pa] != "nonergodic")
    out.append(Claim("4a", "trajectories are nonergodic at A = 4.5, 6.5, 7.5", f"Fig. 4 (tested {source})",
                     "; ".join(f"{m.label(pa)}: {txt(pa)}" for pa in NONERGODIC), v4a, need4a))
    v4b, ours4b, need4b = _gap_grows(res, m, use_rep) if None not in ws else (NOT_RUN, "", "")
    out.append(Claim("4b", "the ergodicity gap grows as A falls (4.5 > 6.5 > 7.5)", "Fig. 4", ours4b, v4b, need4b))
    ws = [words[pa] for pa in ERGODIC]
    if None in ws:
        v4c, need4c = NOT_RUN, ""
    elif all(w == "ergodic" and bounded[pa] for pa, w in zip(ERGODIC, ws)):
        v4c, need4c = HOLDS, ""
    elif any(w == "nonergodic" and (not use_rep or _above_bar(res[pa])) for pa, w in zip(ERGODIC, ws)):
        # by trajectory, the paper's own test rejecting; across replicas, the symmetric of 4a's
        # failure: a spread bounded above the bar (below it the paper's test was blind to it)
        v4c, need4c = FAILS, ""
    elif any(w == "nonergodic" for w in ws):
        v4c = UNDECIDED
        need4c = "; ".join(f"{m.label(pa)}: the replica averages disagree, but their spread is not bounded above "
                           f"{PAPER_GAP_BAR_SD:.2g} sd (interval from {_fmt(res[pa].get('between_low'))}), "
                           "where the paper's test would see it at all: a spread this small does not contradict it"
                           for pa, w in zip(ERGODIC, ws) if w == "nonergodic")
    else:
        v4c = UNDECIDED
        sizes = "; ".join(f"{m.label(pa)}{_to_bound(res[pa], tol, 0.05 / k_of(pa))}" for pa in ERGODIC
                          if res[pa] is not None and not bounded[pa] and words[pa] != "nonergodic")
        need4c = (f"power: the spread bounded below {tol:.2g} sd at both amplitudes ({PAPER_GAP_BAR_SD:.2g} sd, "
                  "where the paper's test would reject 5 % of the time, or the smallest nonergodic spread "
                  "measured): more replicas or taps" + (f" ({sizes})" if sizes else ""))
    out.append(Claim("4c", "consistent with ergodic at A = 7.9 and 8.0", f"Fig. 4 (tested {source})",
                     "; ".join(f"{m.label(pa)}: {txt(pa)}" for pa in ERGODIC), v4c, need4c))

    # --- 5. Edwards: the log ratio is linear only locally. Holds when a pair's curvature test
    # rejects the linear form after Holm's correction over the pairs and a tail of the ratio
    # departs from the line (the paper's saturation or drop); the directions are reported.
    edw, skipped = summary.get("edwards") or [], summary.get("edwards_skipped") or []
    alpha = summary["settings"]["alpha"]
    lo, hi = EDWARDS_CURVATURE_REPLICAS
    if edw:
        ps = [e.get("f_p_value") if e.get("f_p_value") is not None else 1.0 for e in edw]
        order = np.argsort(ps)
        rejected = np.zeros(len(ps), dtype=bool)
        for rank, i in enumerate(order):          # Holm: step down until the first non-rejection
            if ps[i] <= alpha / (len(ps) - rank):
                rejected[i] = True
            else:
                break
        parts, shape = [], False
        for e, rej in zip(edw, rejected):
            tails = [f"{k.replace('_', ' ')} {t['direction']} (z = {t['z']:+.1f})"
                     for k, t in (e.get("tails") or {}).items() if t.get("fails")]
            shape |= bool(rej and tails)
            parts.append(f"{e['amplitudes'][0]:g}/{e['amplitudes'][1]:g}: curvature p = "
                         f"{e.get('f_p_value', float('nan')):.2g}{' (rejects, Holm)' if rej else ''}"
                         + (f", {', '.join(tails)}" if tails else ""))
        n5 = min((int(c["n_replicas"]) for c in conv.values()), default=0)
        # at the size where the paper's curvature is detectable, no rejection is its absence
        v5 = HOLDS if shape else FAILS if n5 >= hi else UNDECIDED
        need5 = "" if shape or n5 >= hi else (
            f"no pair's curvature rejects the line after Holm with a departing tail; at {n5} replicas that "
            f"cannot exclude the paper's curvature ({lo}-{hi} replicas per amplitude; at {hi} a non-rejection fails the claim)")
        ours5 = "; ".join(parts)
    else:
        v5, ours5 = UNDECIDED, f"no pair testable ({len(skipped)} skipped: too few counts in the overlap)"
        need5 = f"{lo}-{hi} replicas per amplitude for the curvature"
    out.append(Claim("5", "the log ratio of neighbouring invariant histograms is linear only locally",
                     "Fig. 5", ours5, v5, need5))
    return out


def _above_bar(e: dict | None) -> bool:
    """Whether a replica test bounds the spread above PAPER_GAP_BAR_SD (its 95 % interval's low end)."""
    low = (e or {}).get("between_low")
    return low is not None and math.isfinite(low) and low > PAPER_GAP_BAR_SD


def _median_bound(f_hat: float, r: int, b: int, w: float, q: float) -> float:
    """The spread bound (ensemble sd, at quantile ``q``) that R replicas of b batches give when F
    comes out at its median under the variance ratio f_hat = 1 + b theta (theta in units of the
    batch variance, w = sigma_batch / ensemble sd)."""
    return spread_bound(f_hat * stats.f.ppf(0.5, r - 1, r * (b - 1)), r, b, w, q)


def _smallest(pred, lo: int, cap: int) -> int | None:
    """The smallest integer n in [lo, cap] with pred(n), for pred monotone in n; None if none."""
    hi = lo
    while not pred(hi):
        if hi >= cap:
            return None
        hi = min(cap, 2 * hi)
    while lo < hi:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if pred(mid) else (mid + 1, hi)
    return lo


def _to_bound(e: dict | None, target: float, q: float) -> str:
    """The size at which the replica test's bound on the spread (at quantile ``q``) would fall
    below ``target`` half the time, for a spread that stays as measured: more replicas at these
    taps, or more taps per replica at these replicas. Projected with the test's own law,
    F / (1 + b theta) ~ F(R - 1, R (b - 1)) (analysis.replica_ergodicity.spread_bound): the bound
    falls only about as R^(-1/4) with replicas (the F quantiles close in as 1 / sqrt(R)) and as
    T^(-1/2) with taps (each batch mean sharpens), so taps are the cheaper lever. Batches grow
    with the taps as the test forms them (up to MAX_BATCHES), of the same length in tau_int."""
    e = e or {}
    f, w, r, b, t = (e.get(k) for k in ("f_statistic", "within_fraction", "replicas", "batches", "taps"))
    if None in (f, w, r, b, t) or not (math.isfinite(f) and math.isfinite(w) and w > 0) or b < 2 or not target > 0:
        return ""
    r, b, t = int(r), int(b), int(t)
    theta = max(0.0, (f - 1.0) / b)                   # the point estimate, batch-variance units
    if math.sqrt(theta) * w >= target:
        return (f": the spread as measured ({math.sqrt(theta) * w:.2g} sd) is itself above {target:.2g} sd, "
                "so no size bounds it below")
    cap = 10 ** 6
    rr = _smallest(lambda n: _median_bound(1 + b * theta, n, b, w, q) < target, r, cap)

    def at_taps(n: int) -> bool:                      # n taps per replica after the burn-in
        k = n / t
        b2 = max(b, min(MAX_BATCHES, int(b * k)))
        m_ratio = (n / b2) / (t / b)                  # batch length against the current one
        return _median_bound(1 + b2 * theta * m_ratio, r, b2, w / math.sqrt(m_ratio), q) < target
    tt = _smallest(at_taps, t, cap)
    parts = ([f"~{rr} replicas at these taps"] if rr else []) + (
        [f"~{tt} taps per replica after the burn-in at these {r} replicas"] if tt else [])
    return (": " + " or ".join(parts) + " (the bound's median)") if parts else ""


def _gap_grows(res: dict, m, use_rep: bool) -> tuple[str, str, str]:
    """Claim 4b from the replica test's spreads and their confidence intervals
    (analysis.replica_ergodicity): each neighbouring pair (4.5, 6.5), (6.5, 7.5) is ordered
    when the intervals do not overlap, which is stricter than a test at their level. Holds when
    both pairs are ordered as the paper says, fails when either is ordered the other way."""
    if not use_rep:
        return UNDECIDED, "", "the trajectory test gives no error on its gap: the test across replicas would"
    e = [res[pa] for pa in NONERGODIC]
    if any(str(x.get("verdict", "")).startswith("cannot tell") for x in e):   # a drift, or too few taps
        return UNDECIDED, "; ".join(f"{m.label(pa)}: {res[pa].get('verdict')}" for pa in NONERGODIC), \
            "the test across replicas at each of the three amplitudes (it said cannot tell at one at least)"
    if any(x.get("between_low") is None or not np.isfinite(x.get("between_low", math.nan)) for x in e):
        return UNDECIDED, "; ".join(f"{m.label(pa)}: {res[pa].get('verdict')}" for pa in NONERGODIC), \
            "a spread with its interval at each of the three amplitudes"
    ours = ", ".join(f"{m.label(pa)}: {x['between_fraction']:.2g} [{x['between_low']:.2g}, {x['between_high']:.2g}] sd"
                     for pa, x in zip(NONERGODIC, e)) + " (spread, 95 % interval)"
    grows = [lo["between_low"] > hi["between_high"] for lo, hi in zip(e, e[1:])]
    shrinks = [lo["between_high"] < hi["between_low"] for lo, hi in zip(e, e[1:])]
    if all(grows):
        return HOLDS, ours, ""
    if any(shrinks):
        return FAILS, ours, ""
    need = []
    n = min(int(x.get("replicas") or 0) for x in e)
    for (pa, lo), (pb, hi) in zip(zip(NONERGODIC, e), zip(NONERGODIC[1:], e[1:])):
        if lo["between_low"] > hi["between_high"]:
            continue
        d = lo["between_fraction"] - hi["between_fraction"]
        room = (lo["between_fraction"] - lo["between_low"]) + (hi["between_high"] - hi["between_fraction"])
        pair = f"{m.label(pa)} > {m.label(pb)}"
        if d > 0 and not lo["between_low"] > 0:
            need.append(f"{pair}: the spread at {m.label(pa)} is not itself detected (its interval reaches 0), "
                        "so no size is projected")
            continue
        # the intervals' half-widths fall as 1 / sqrt(replicas) at fixed taps
        need.append(f"{pair}: ~{math.ceil(n * (room / d) ** 2 - 1e-9)} replicas if the spreads stay as measured"
                    if d > 0 and n else f"{pair}: not ordered so as measured ({lo['between_fraction']:.2g} against "
                    f"{hi['between_fraction']:.2g} sd), so no size is projected")
    return UNDECIDED, ours, "; ".join(need)


def claims_markdown(claims: list[Claim]) -> str:
    """The README table: claim, the paper's number, ours, verdict, what would decide it."""
    lines = ["| # | claim | paper | ours (error or power) | verdict | to decide it |", "|---|---|---|---|---|---|"]
    for c in claims:
        cells = [c.id, c.claim, c.paper, c.ours, f"**{c.verdict}**", c.to_decide]
        lines.append("| " + " | ".join(x.replace("|", "/") for x in cells) + " |")
    return "\n".join(lines)


def setup_differences(setups: dict[str, dict]) -> list[str]:
    """The settings (dotted keys of each run's scene, plus anything else the caller adds, e.g.
    the amplitude factor) that differ between the runs, as "key: run1 value, run2 value" lines;
    names and descriptions are left out. A comparison of runs that differ in setup says so."""
    flat = {name: flatten(d) for name, d in setups.items()}
    keys = sorted(set().union(*flat.values()) - {"name", "description"})
    lines = []
    for k in keys:
        vals = [flat[n].get(k, "(none)") for n in flat]
        if any(v != vals[0] for v in vals[1:]):
            lines.append(f"{k}: " + ", ".join(f"{n} {v!r}" for n, v in zip(flat, vals)))
    return lines


def finite_size_markdown(claims_by_run: dict[str, list[Claim]], setups: dict[str, dict]) -> str:
    """Claim by claim, each run's verdict side by side (a claim that holds at one size and not
    at another is a finding), then every setting in which the runs differ."""
    runs = list(claims_by_run)
    ids = []
    for cl in claims_by_run.values():
        ids += [c.id for c in cl if c.id not in ids]
    by = {r: {c.id: c for c in cl} for r, cl in claims_by_run.items()}
    lines = ["| # | claim | " + " | ".join(runs) + " |", "|---|---|" + "---|" * len(runs)]
    for i in ids:
        name = next(by[r][i].claim for r in runs if i in by[r])
        lines.append(f"| {i} | {name.replace('|', '/')} | "
                     + " | ".join(f"**{by[r][i].verdict}**" if i in by[r] else "not run" for r in runs) + " |")
    diff = setup_differences(setups)
    lines += ["", "The runs differ in setup, so a verdict that changes between them may come from any of these, "
              "not from the bed size alone:" if diff else "The runs share every setting but their size.", ""]
    lines += [f"- {d}" for d in diff]
    return "\n".join(lines)

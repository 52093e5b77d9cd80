"""The paper's five results, judged from a report's numbers: holds, fails, or cannot be decided.

Paillusson & Frenkel's claims (Figs. 1-5) as tests on the summary that
:func:`analysis.report.analyze` returns (and the volumes it was computed from). Each
:class:`Claim` carries the paper's number, ours with its error or the test's power, a
verdict, and, when the data cannot decide, what size would. Verdict words:

* **holds**: the data show the paper's effect beyond its error;
* **fails**: the data show the opposite, or its absence where the test had the power to see it;
* **cannot be decided at this size**: neither; ``to_decide`` says what would decide it.

A run at another bed size maps the paper's amplitudes onto its own by a factor
(``amplitude_factor``: the reproduction's N = 250 uses A' = 0.80 A, studies/reproduction);
an amplitude the run does not have makes its claims "not run".
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from analysis.exact import spearman_exact
from analysis.scope import EDWARDS_CURVATURE_REPLICAS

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
#: Claim 4b's power requirement when no nonergodic spread was measured to compare with: a test
#: that could not see replica averages spread by a quarter of the ensemble's sd (the settling
#: tolerance's scale) cannot vouch for ergodicity.
ERGODIC_TOLERANCE_SD = 0.25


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


def _replicas_to_tell(n: int, effect: float, se: float) -> int | None:
    """Replicas at which an effect of this size lies Z errors from 0, errors ~ 1/sqrt(n)."""
    if not (math.isfinite(effect) and math.isfinite(se)) or effect == 0 or se <= 0:
        return None
    return int(math.ceil(n * (Z * se / abs(effect)) ** 2))


def narrowing(ensemble, invariant_tap: int, *, seed: int = SEED, resamples: int = BOOTSTRAP):
    """sd of the invariant tap's volumes over the prepared beds' (tap 0), with a paired
    replica-bootstrap standard error: (ratio, se, n)."""
    e = np.asarray(ensemble, dtype=np.float64)
    e = e[np.isfinite(e).all(axis=1)]
    x0, x1 = e[:, 0], e[:, invariant_tap]
    ratio = float(np.std(x1, ddof=1) / np.std(x0, ddof=1))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x0), size=(resamples, len(x0)))
    boot = np.std(x1[idx], axis=1, ddof=1) / np.std(x0[idx], axis=1, ddof=1)
    return ratio, float(np.std(boot, ddof=1)), len(x0)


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
        ours = (f"sd(invariant) / sd(rho_0) = {_fmt(ratio, se)} ({n} replicas, tap {c['invariant_tap']}); "
                f"invariant: {c['verdict'] or ('converged' if c['converged'] else 'never converges')}")
        if ratio + Z * se < 1 and c["converged"]:
            v, need = HOLDS, ""
        elif ratio - Z * se > 1 or c["verdict"] == "never converges":
            v, need = FAILS, ""
        else:
            v = UNDECIDED
            k = _replicas_to_tell(n, 1 - ratio, se)
            need = "; ".join(x for x in (
                f"~{k} replicas to tell the narrowing" if k and ratio + Z * se >= 1 else "",
                f"the convergence test: {c.get('reason') or c['verdict']}" if not c["converged"] else "") if x)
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
        rows.append(f"{m.label(pa)}: k = 1 below eps* from tap {k1}, I = {_fmt(i, ise)}")
        if c["converged"] and k1 is not None and ise is not None:
            bar = LATER_FACTOR * max(int(k1), 1)
            if i - Z * ise > bar:
                verdicts.append(HOLDS)
            elif i + Z * ise < bar:
                verdicts.append(FAILS)
            else:
                verdicts.append(UNDECIDED)
                needs.append(f"{m.label(pa)}: I = {_fmt(i, ise)} against {LATER_FACTOR:g} x tap {k1}: a smaller "
                             "error on I (more replicas)")
        else:
            verdicts.append(UNDECIDED)
            needs.append(f"{m.label(pa)}: {c.get('reason') or c['verdict']}")
    v = (NOT_RUN if not rows else HOLDS if verdicts and all(x == HOLDS for x in verdicts)
         else FAILS if FAILS in verdicts else UNDECIDED)
    out.append(Claim("2", f"D[rho_i, rho_i+1] falls below eps* early, yet I(A) is much later (here: I >= "
                          f"{LATER_FACTOR:g} x the first k = 1 pass, beyond I's error)",
                     f"I(7.5) = {I_PAPER[7.5]}", "; ".join(rows), v, "; ".join(needs)))

    # --- 3a. <V> grows with A
    amps = sorted(float(x) for x in summary["amplitudes"])
    vols = [conv[_key(x)]["mean_volume"] for x in amps]
    ses = [conv[_key(x)]["mean_volume_se"] for x in amps]
    if len(amps) >= 3:
        sp = spearman_exact(amps, vols)
        steps = [(vols[i + 1] - vols[i]) / math.hypot(ses[i], ses[i + 1]) for i in range(len(amps) - 1)]
        ours = (f"Spearman rho = {sp.rho:.2f}, exact p = {sp.pvalue:.2g} ({len(amps)} amplitudes); "
                f"neighbour steps in errors: {', '.join(f'{z:+.1f}' for z in steps)}")
        alpha = summary["settings"]["alpha"]
        if sp.pvalue < alpha:
            v = HOLDS if sp.rho > 0 else FAILS
            need = ""
        else:
            v = UNDECIDED
            need = (f"more amplitudes (the exact p of {len(amps)} cannot go below {sp.min_pvalue:.2g})"
                    if sp.min_pvalue >= alpha else "smaller errors on <V>")
    else:
        ours, v, need = f"{len(amps)} amplitudes", UNDECIDED, "at least 3 amplitudes"
    out.append(Claim("3a", "<V> grows with A", "Fig. 3", ours, v, need))

    # --- 3b. I(A) non-monotonic: rises 6 -> 7.5, falls 7.5 -> 8
    def step(p1, p2):
        a1, a2 = m(p1), m(p2)
        if a1 is None or a2 is None:
            return None, f"{p1:g} -> {p2:g}: not run"
        c1, c2 = conv[_key(a1)], conv[_key(a2)]
        if not (c1["converged"] and c2["converged"]) or c1.get("I_se") is None or c2.get("I_se") is None:
            return None, f"I({p1:g}) = {_fmt(c1.get('I'), c1.get('I_se'))}, I({p2:g}) = {_fmt(c2.get('I'), c2.get('I_se'))}"
        d, se = c2["I"] - c1["I"], math.hypot(c1["I_se"], c2["I_se"])
        return (d, se), f"I({p2:g}) - I({p1:g}) = {_fmt(float(d), se)}"
    rise, rtext = step(*I_RISE)
    fall, ftext = step(*I_FALL)
    if (rise is None and rtext.endswith("not run")) or (fall is None and ftext.endswith("not run")):
        v, need = NOT_RUN, ""
    elif rise is None or fall is None:
        v, need = UNDECIDED, "an equilibrium step with a bootstrap error at each of the three amplitudes"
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
    # else the trajectory test. A "consistent" verdict counts only with the power to have seen
    # a violation: its detectable spread at most the smallest spread measured at the nonergodic
    # amplitudes (or ERGODIC_TOLERANCE_SD when none was measured).
    amps4 = NONERGODIC + ERGODIC
    mapped = {pa: m(pa) for pa in amps4}
    use_rep = all(a is not None and _key(a) in rep for a in mapped.values())
    src = rep if use_rep else erg
    res = {pa: (src.get(_key(a)) if a is not None else None) for pa, a in mapped.items()}

    def word(e):
        t = str(e.get("outcome") or e.get("verdict", ""))
        if t.startswith(("nonergodic", "replica averages disagree")):
            return "nonergodic"
        return "ergodic" if t.startswith("consistent") else "undecided"

    def detectable(e):
        return e.get("detectable_fraction") if use_rep else e.get("detectable_shift_sd")

    words = {pa: word(e) if e else None for pa, e in res.items()}
    spreads = [res[pa].get("between_fraction") for pa in NONERGODIC
               if words[pa] == "nonergodic" and res[pa].get("between_fraction") is not None]
    tol = min(spreads) if spreads else ERGODIC_TOLERANCE_SD
    powered = {pa: (e is not None and detectable(e) is not None and detectable(e) <= tol) for pa, e in res.items()}

    def txt(pa):
        e = res[pa]
        if e is None:
            return "not run"
        d = detectable(e)
        return (str(e.get("verdict")).split(": could")[0].split(": their spread")[0]
                + (f"; detects spreads >= {d:.2g} sd" if d is not None and words[pa] != "nonergodic" else "")
                + (f"; spread {e['between_fraction']:.2g} sd" if words[pa] == "nonergodic"
                   and e.get("between_fraction") is not None else ""))

    source = "across the replicas" if use_rep else "by trajectory"
    ws = [words[pa] for pa in NONERGODIC]
    if None in ws:
        v4a, need4a = NOT_RUN, ""
    elif all(w == "nonergodic" for w in ws):
        v4a, need4a = HOLDS, ""
    elif any(w == "ergodic" and powered[pa] for pa, w in zip(NONERGODIC, ws)):
        v4a, need4a = FAILS, ""
    else:
        v4a = UNDECIDED
        need4a = "; ".join(f"{m.label(pa)}: {res[pa].get('verdict')}" for pa in NONERGODIC if words[pa] != "nonergodic")
    out.append(Claim("4a", "trajectories are nonergodic at A = 4.5, 6.5, 7.5", f"Fig. 4 (tested {source})",
                     "; ".join(f"{m.label(pa)}: {txt(pa)}" for pa in NONERGODIC), v4a, need4a))
    v4b, ours4b, need4b = _gap_grows(res, m, use_rep) if None not in ws else (NOT_RUN, "", "")
    out.append(Claim("4b", "the ergodicity gap grows as A falls (4.5 > 6.5 > 7.5)", "Fig. 4", ours4b, v4b, need4b))
    ws = [words[pa] for pa in ERGODIC]
    if None in ws:
        v4c, need4c = NOT_RUN, ""
    elif all(w == "ergodic" and powered[pa] for pa, w in zip(ERGODIC, ws)):
        v4c, need4c = HOLDS, ""
    elif any(w == "nonergodic" for w in ws):
        v4c, need4c = FAILS, ""
    else:
        v4c = UNDECIDED
        need4c = (f"power: a detectable spread <= {tol:.2g} sd (the smallest nonergodic spread measured, or "
                  f"{ERGODIC_TOLERANCE_SD:g} sd) at both amplitudes: more replicas or taps")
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
        v5 = HOLDS if shape else UNDECIDED
        need5 = "" if shape else (f"no pair's curvature rejects the line after Holm with a departing tail; at "
                                  f"this size that cannot exclude the paper's curvature ({lo}-{hi} replicas per amplitude)")
        ours5 = "; ".join(parts)
    else:
        v5, ours5 = UNDECIDED, f"no pair testable ({len(skipped)} skipped: too few counts in the overlap)"
        need5 = f"{lo}-{hi} replicas per amplitude for the curvature"
    out.append(Claim("5", "the log ratio of neighbouring invariant histograms is linear only locally",
                     "Fig. 5", ours5, v5, need5))
    return out


def _gap_grows(res: dict, m, use_rep: bool) -> tuple[str, str, str]:
    """Claim 4b from the replica test's spreads and their confidence intervals
    (analysis.replica_ergodicity): each neighbouring pair (4.5, 6.5), (6.5, 7.5) is ordered
    when the intervals do not overlap, which is stricter than a test at their level. Holds when
    both pairs are ordered as the paper says, fails when either is ordered the other way."""
    if not use_rep:
        return UNDECIDED, "", "the trajectory test gives no error on its gap: the test across replicas would"
    e = [res[pa] for pa in NONERGODIC]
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

"""Engine-vs-engine comparison of two results stores (e.g. EDMD and LAMMPS).

``EngineComparison(a, b).run()`` compares, per amplitude present in both files and for
both volume measures (the paper's V and the bulk Lx Ly 2<z>):

* <V>(A) and <phi>(A) of each engine with error bars: per replica the mean over the
  last ``tail`` taps (default: the second half), then mean and standard error over the
  completed replicas;
* relative differences of the means;
* the KS distance between the engines' final-tap ensembles (independent replicas), its
  p-value (``scipy.stats.ks_2samp``: exact for samples up to 10000) and the finite-sample
  99 % critical value eps*(n1, n2) (:func:`analysis.ks.eps_star`, ``method="exact"``); a
  claim of compatibility whose eps* exceeds :data:`analysis.ks.NO_POWER_EPS` (0.5) is
  reported as **no power**, not "holds" (a rejection stands at any n);
* for the replica seeds both files hold (paired replicas: the same prepared beds, e.g. a
  LAMMPS leg run on the first replicas of an EDMD ensemble), the paired difference of the
  per-replica means with its standard error, judged twice: within 2 sigma, and *equivalent*
  within 0.3 % of phi (the contact-time series' equivalence test,
  :func:`validation.contact_series.judge_difference`: |d| + t se <= 0.3 % phi with at least
  10 pairs; "no power", with the replicas that would tell, when it can be neither shown
  equivalent nor beyond). Pairs whose tap-0 volumes differ (a law that also acts in the
  preparation prepares another bed on the same seed) are named "same seeds, different beds"
  and warned about: in substance they are independent samples;
* across amplitudes, the Spearman rank correlation of the two <phi>(A) trends with its
  exact permutation p-value (:func:`analysis.exact.spearman_exact`: all n! orderings for
  n <= 8); "no power" when even a perfect ranking could not reach p <= alpha (n <= 5 at
  1 %: the smallest attainable p is 2/n!), or rho >= 0.8 with p > alpha;

and one verdict per claim: ``claim``, ``status`` ("holds", "fails" or "no power"),
``holds`` (True, False, or None for no power) and ``detail``.

The two stores must hold the same protocol (:func:`scene_differences`: the stored scenes'
tables except the engine-specific ``[lammps]`` and ``[liggghts]``, the outputs ``[snapshots]``, the
``[trajectory]`` compare does not read, the labels and ``[ensemble] seed``; and the stores'
N, box, taps, replicas and amplitudes). Different scenes are refused
(:class:`SceneMismatch`, naming every difference) unless ``allow_different=True``, which
compares them anyway and puts the differences in ``results["warnings"]`` and the report.

:func:`write_comparison` writes JSON, Markdown, HTML and figures (overlaid histograms per
amplitude, <phi>(A) of both engines). :func:`write_comparisons` compares any number of
stores: the first (the reference) against each of the others, each pair's full report in a
folder of its own and one reference-vs-others table (``comparisons.{json,md}``); with two
stores it is :func:`write_comparison`, output unchanged.

With snapshots (``<stem>.snapshots/`` beside each file, or given explicitly), the
structure of the final snapshot frames of the replicas both engines dumped, per amplitude:
g(r) through MDAnalysis ``InterRDF`` and the packing profile phi(z)
(:mod:`validation.structure`), overlaid, with the contact-peak positions and the largest
phi(z) difference; the verdict: the contact peaks agree within two bins.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from analysis.convergence import mean_se, replica_means
from analysis.exact import spearman_exact
from analysis.io import settling_counts, unsettled_warnings
from analysis.ks import NO_POWER_EPS, POWER, eps_star, ks_distance, ks_has_power
from analysis.render import (Cell, flatten, Section, Table, columns_table, figure, format_quantity, format_value,
                             json_safe, kv_table, label, render, scene_view)
from analysis.store import open_results
from edmd.snapshots import snapshot_dir_for

from .contact_series import (RESOLUTION, VERDICT_PAIRS, contact_time_series, judge_difference, plot_series,
                             replicas_for_power, series_markdown)
from .structure import structure as measure_structure

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

__all__ = ["EngineComparison", "write_comparison", "write_comparisons", "comparison_view", "MeasureComparison", "SceneMismatch",
           "scene_differences", "NOT_PROTOCOL"]
MEASURES = ("volume", "bulk_volume")
SIGMA = 2.0  # means agree when |difference| <= SIGMA * combined standard error
_MEASURE_WORD = {"volume": "V", "bulk_volume": "bulk V"}
#: Scene tables and keys that are not the protocol of the ensembles being compared: labels,
#: the engine-specific [lammps] and [liggghts] tables, the outputs [snapshots], the long trajectory (compare
#: reads the ensembles only) and the seed (which beds: pairing is read from the seeds).
NOT_PROTOCOL = ("name", "description", "lammps", "liggghts", "snapshots", "trajectory", "ensemble.seed")
#: The Spearman trend claim holds from this rank correlation on (with p <= alpha).
RHO_SAME_RANKING = 0.8


class SceneMismatch(ValueError):
    """The two stores hold different scenes (the message names every difference)."""


def _parse_scene(text: str):
    try:
        return tomllib.loads(text)
    except Exception:  # noqa: BLE001 - any parse failure: the scene cannot be compared
        return None


def _where(key: str) -> str:
    table, _, name = key.rpartition(".")
    return f"[{table}] {name}" if table else name


def scene_differences(ra, rb) -> tuple[list[str], list[str]]:
    """(differences, notes) between the protocols of two opened stores (analysis.store.Results).

    Compared: every key of the stored scene texts except :data:`NOT_PROTOCOL`, then the
    stores' N, box lengths, taps, replicas and amplitudes (the headers: what a store without
    a TOML scene still says). Engine name and version are not compared: two engines' stores
    differ there by design. A note says when a scene text is not TOML or holds no protocol
    key (then the headers only are compared).
    """
    notes, diffs = [], []

    def kept(key):
        return not any(key == x or key.startswith(x + ".") for x in NOT_PROTOCOL)

    parsed = [_parse_scene(r.scene_text) for r in (ra, rb)]
    flat = [None if sc is None else {k: v for k, v in flatten(sc).items() if kept(k)} for sc in parsed]
    compared = set()
    if not (flat[0] and flat[1]):
        bad = [f"{r.path} ({'not TOML' if f is None else 'no protocol keys'})"
               for r, f in zip((ra, rb), flat) if not f]
        notes.append(f"scene text of {' and '.join(bad)}: compared on the stores' headers only")
    else:
        fa, fb = flat

        def show(f, key):
            return repr(f[key]) if key in f else "(absent)"

        for key in sorted(set(fa) | set(fb)):
            if key in fa and key in fb:
                compared.add(key)
            if key not in fa or key not in fb or fa[key] != fb[key]:
                diffs.append(f"{_where(key)}: {show(fa, key)} vs {show(fb, key)}")
    header = (("system.n_particles", "N", ra.n_particles, rb.n_particles),
              ("tapping.taps", "taps", ra.taps, rb.taps),
              ("ensemble.replicas", "replicas", ra.replicas, rb.replicas),
              ("tapping.amplitudes", "amplitudes", list(ra.amplitudes), list(rb.amplitudes)))
    for key, name, va, vb in header:
        if key not in compared and va != vb:
            diffs.append(f"store {name}: {va!r} vs {vb!r}")
    if not np.allclose(ra.box_lengths, rb.box_lengths):
        diffs.append(f"store box lengths: {tuple(ra.box_lengths)} vs {tuple(rb.box_lengths)}")
    return diffs, notes


@dataclass
class MeasureComparison:
    """One amplitude, one measure."""

    amplitude: float
    measure: str
    n_a: int
    n_b: int
    mean_volume_a: float
    se_volume_a: float
    mean_volume_b: float
    se_volume_b: float
    mean_phi_a: float
    se_phi_a: float
    mean_phi_b: float
    se_phi_b: float
    relative_difference_volume: float   # (<V>_b - <V>_a) / <V>_a
    relative_difference_phi: float
    phi_difference_sigma: float         # |<phi>_b - <phi>_a| / combined se
    ks_distance: float                  # final-tap ensembles
    ks_eps_star: float                  # finite-sample critical distance at alpha (eps_star "exact")
    ks_pvalue: float = math.nan         # scipy.stats.ks_2samp (exact up to 10000 samples)
    ks_has_power: bool = True           # eps* <= NO_POWER_EPS: a pass means something
    ks_detectable: float = math.nan     # true KS distance seen with 80 % power (Massey's bound)
    paired_n: int = 0
    paired_phi_difference: float = math.nan     # mean over replicas of (phi_b - phi_a)
    paired_phi_difference_se: float = math.nan
    paired_phi_difference_median: float = math.nan   # a diagnostic beside the mean: heavy tails
    paired_signed_rank_p: float = math.nan           # Wilcoxon signed-rank, two-sided (scipy)


def robust_paired(diff) -> tuple[float, float]:
    """The median of the finite paired differences and the two-sided Wilcoxon signed-rank p
    (scipy.stats.wilcoxon): a check of the paired mean's verdict that a few beds far out
    cannot carry (a top sphere that settled elsewhere moves V by a tenth of a diameter). NaN
    with fewer than two differences, and p NaN when every difference is zero."""
    x = np.asarray(diff, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return math.nan, math.nan
    if not np.any(x != 0):
        return 0.0, math.nan
    return float(np.median(x)), float(stats.wilcoxon(x).pvalue)


def _same_beds(ra, rb, amps, pair_a, pair_b) -> tuple[int, int]:
    """(pairs whose prepared beds agree, pairs checked): a pair's beds agree when its tap-0 V
    and bulk volume agree to 1e-9 at every amplitude where both are complete (a DEM leg loads
    the EDMD bed; a run whose law also acts in the preparation prepares another bed on the
    same seed)."""
    same = np.ones(len(pair_a), dtype=bool)
    seen = np.zeros(len(pair_a), dtype=bool)
    for a in amps:
        for get in ("volumes", "bulk_volumes"):
            x, y = getattr(ra, get)(a)[pair_a, 0], getattr(rb, get)(a)[pair_b, 0]
            ok = np.isfinite(x) & np.isfinite(y)
            seen |= ok
            same &= ~ok | np.isclose(x, y, rtol=1e-9, atol=0.0)
    return int((same & seen).sum()), int(seen.sum())


def _what_would_tell(n: int, se: float, phi: float) -> str:
    """Why an equivalence test within RESOLUTION of ``phi`` could not pass at ``n`` pairs."""
    m = replicas_for_power(n, se, RESOLUTION * abs(phi))
    return (f"~{m} pairs for 80 % power at a true difference of 0" if m > n else
            "the difference itself lies near the margin: more pairs only narrow it")


def _paired_equivalence(rows) -> tuple[str, str]:
    """Status and detail of "the paired mean phi difference is within RESOLUTION of phi" over
    ``rows`` (one measure, every amplitude): fails when one amplitude lies beyond it
    (|d| - t_B se > tol, t_B Bonferroni over the amplitudes, as the contact-time series judges;
    valid at any number of pairs); holds when every amplitude has VERDICT_PAIRS pairs and passes
    the equivalence test (|d| + t se <= tol); otherwise no power, with the pairs that would
    give the test 80 % power at a true difference of 0 where more pairs would help."""
    beyond, short, need, passed = [], [], [], []
    for r in rows:
        n, d, se = r.paired_n, r.paired_phi_difference, r.paired_phi_difference_se
        if n < 2 or not (math.isfinite(d) and math.isfinite(se)):
            short.append(f"A = {r.amplitude:g} ({n} pairs)")
            continue
        pct = f"A = {r.amplitude:g}: {100 * d / r.mean_phi_a:+.2f} ± {100 * se / r.mean_phi_a:.2f} %"
        t_b = float(stats.t.ppf(1.0 - 0.025 / max(1, len(rows)), n - 1))
        judged = judge_difference(d, se, n, r.mean_phi_a, t_b)
        if judged["beyond"]:
            beyond.append(pct)
        elif n < VERDICT_PAIRS:
            short.append(f"A = {r.amplitude:g} ({n} pairs)")
        elif judged["equivalent"]:
            passed.append(pct)
        else:
            need.append(f"{pct}{' (differs from 0)' if judged['differs'] else ''}, "
                        f"{_what_would_tell(n, se, r.mean_phi_a)}")
    if beyond:
        return "fails", "beyond at " + "; ".join(beyond)
    if not short and not need:
        return "holds", "at every amplitude (" + "; ".join(passed) + ")"
    parts = (["cannot tell at this size: " + "; ".join(need)] if need else []) + (
        [f"fewer than {VERDICT_PAIRS} pairs at " + ", ".join(short)] if short else []) + (
        ["equivalent at " + "; ".join(passed)] if passed else [])
    return "no power", "; ".join(parts)


def _pooled_over_amplitudes(diffs, phis) -> dict | None:
    """The paired phi difference averaged over the amplitudes pair by pair, over the pairs
    complete at every amplitude: a pair's beds are the same bed at every amplitude (one seed),
    so its differences at two amplitudes are correlated and pooling must be per pair, never by
    inverse variance across amplitudes. Also Hotelling's T^2 on each pair's contrasts
    d_A - mean_A d (k - 1 of them), the test of a common offset at every amplitude:
    F = (n - q) / (q (n - 1)) T^2 ~ F(q, n - q), q = k - 1, needing n > q."""
    d, ph = np.vstack(diffs), np.vstack(phis)          # [amplitudes, pairs]
    ok = np.all(np.isfinite(d), axis=0) & np.all(np.isfinite(ph), axis=0)
    n, k = int(ok.sum()), d.shape[0]
    if n < 2:
        return None
    d, ph = d[:, ok], ph[:, ok]
    per_pair = d.mean(axis=0)
    mean, se = float(per_pair.mean()), float(per_pair.std(ddof=1) / math.sqrt(n))
    median, rank_p = robust_paired(per_pair)
    out = {"n": n, "amplitudes": k, "difference": mean, "se": se, "phi": float(ph.mean()),
           "relative": mean / float(ph.mean()), "relative_se": se / float(ph.mean()),
           "median": median, "signed_rank_p": rank_p,
           "dependence_F": math.nan, "dependence_dof": [k - 1, n - k + 1], "dependence_p": math.nan}
    q = k - 1
    if n > q:
        y = (d - per_pair)[:q].T                        # [pairs, q]: the contrasts
        ybar = y.mean(axis=0)
        cov = np.atleast_2d(np.cov(y, rowvar=False))
        try:
            t2 = float(n * ybar @ np.linalg.solve(cov, ybar))
        except np.linalg.LinAlgError:
            return out
        f = (n - q) / (q * (n - 1)) * t2
        out.update(dependence_F=f, dependence_p=float(stats.f.sf(f, q, n - q)))
    return out


def _pooled_verdict(p: dict, alpha: float) -> tuple[str, str]:
    """Status and detail of the pooled equivalence test (one test, t at 97.5 %)."""
    n = p["n"]
    judged = judge_difference(p["difference"], p["se"], n, p["phi"], float(stats.t.ppf(0.975, n - 1)))
    pct = (f"{100 * p['relative']:+.2f} ± {100 * p['relative_se']:.2f} % over {n} pairs complete at all "
           f"{p['amplitudes']} amplitudes")
    dep = ""
    if math.isfinite(p["dependence_p"]):
        dep = (f"; a common offset at every amplitude: Hotelling F = {p['dependence_F']:.2f} "
               f"({p['dependence_dof'][0]}, {p['dependence_dof'][1]}), p = {p['dependence_p']:.2g}"
               + (": the difference depends on A, so the pooled value averages unequal differences"
                  if p["dependence_p"] < alpha else ""))
    if judged["beyond"]:
        return "fails", f"beyond: {pct}{dep}"
    if n < VERDICT_PAIRS:
        return "no power", f"fewer than {VERDICT_PAIRS} pairs: {pct}{dep}"
    if judged["equivalent"]:
        if math.isfinite(p["dependence_p"]) and p["dependence_p"] < alpha:
            # unequal differences can average to nothing: the per-amplitude rows decide then
            return "no power", f"equivalent on average, but the difference depends on A: {pct}{dep}"
        return "holds", f"{pct}{dep}"
    return "no power", (f"cannot tell at this size: {pct}{' (differs from 0)' if judged['differs'] else ''}, "
                        f"{_what_would_tell(n, p['se'], p['phi'])}{dep}")


class EngineComparison:
    """Compare two results files; the constructor stores, :meth:`run` computes."""

    def __init__(self, a, b, *, tail: int | None = None, alpha: float = 0.01,
                 labels: tuple[str, str] | None = None, snapshots="auto", allow_different: bool = False):
        self.a_path, self.b_path = Path(a), Path(b)
        if snapshots == "auto":
            snapshots = tuple(snapshot_dir_for(p) for p in (self.a_path, self.b_path))
        self.snapshots = None if snapshots is None else tuple(Path(d) for d in snapshots)
        self.tail = tail
        self.alpha = alpha
        self.labels = labels
        self.allow_different = bool(allow_different)
        self.results: dict = {}

    def run(self) -> EngineComparison:
        ra, rb = open_results(self.a_path), open_results(self.b_path)
        for path, r in ((self.a_path, ra), (self.b_path, rb)):
            if r.taps < 1 or not any(r.completed(a).any() for a in r.amplitudes):
                what = ("a trajectory-only file" if r.taps < 1 else "no completed replica yet")
                raise ValueError(f"{path} holds no ensemble to compare ({what}); compare needs the "
                                 "finished (or partly finished) ensembles of two `tapsuite run`s")
        diffs, scene_notes = scene_differences(ra, rb)
        warnings = []
        if diffs and not self.allow_different:
            raise SceneMismatch(f"{self.a_path} and {self.b_path} hold different scenes: "
                                + "; ".join(diffs) + " (--allow-different compares them anyway)")
        if diffs:
            warnings.append(f"{self.a_path} and {self.b_path} hold different scenes, compared anyway "
                            f"(--allow-different): " + "; ".join(diffs))
        labels = self.labels or (ra.engine, rb.engine if rb.engine != ra.engine else rb.engine + "-b")
        amps = sorted(set(ra.amplitudes) & set(rb.amplitudes))
        if not amps:
            raise ValueError(f"{self.a_path} and {self.b_path} share no amplitude")
        taps = min(ra.taps, rb.taps)
        tail = self.tail if self.tail is not None else max(1, taps // 2)
        if not 1 <= tail <= taps:
            raise ValueError(f"tail must lie in [1, {taps}], not {tail}")
        first = taps - tail + 1
        common = sorted(set(ra.seeds.tolist()) & set(rb.seeds.tolist()))
        ia = {int(x): i for i, x in enumerate(ra.seeds.tolist())}
        ib = {int(x): i for i, x in enumerate(rb.seeds.tolist())}
        pair_a = np.array([ia[int(x)] for x in common], dtype=np.int64)
        pair_b = np.array([ib[int(x)] for x in common], dtype=np.int64)
        paired = len(common) >= 2
        agree, checked = _same_beds(ra, rb, amps, pair_a, pair_b) if paired else (0, 0)
        same_beds = None if not checked else agree == checked      # None: no pair complete in both yet
        if same_beds is False:
            warnings.append(f"{self.a_path} and {self.b_path} share replica seeds, but the prepared beds of "
                            f"{checked - agree} of the {checked} pairs differ (tap 0's volumes): those pair "
                            "seeds, not beds, and are in substance independent samples")
        nv = ra.n_particles * math.pi / 6.0
        rows: list[MeasureComparison] = []
        hist: dict = {}
        by_pair: dict = {m: ([], []) for m in MEASURES}   # per measure: per amplitude, pair diffs and phi_a
        for a in amps:
            da, db = ra.completed(a), rb.completed(a)
            for m in MEASURES:
                va = (ra.volumes(a) if m == "volume" else ra.bulk_volumes(a))[:, :taps + 1]
                vb = (rb.volumes(a) if m == "volume" else rb.bulk_volumes(a))[:, :taps + 1]
                pa, pb = replica_means(va, first, da), replica_means(vb, first, db)
                qa, qb = replica_means(nv / va, first, da), replica_means(nv / vb, first, db)
                mva, sva, na = mean_se(pa)
                mvb, svb, nb = mean_se(pb)
                mpa, spa, _ = mean_se(qa)
                mpb, spb, _ = mean_se(qb)
                fa = va[da, taps]
                fb = vb[db, taps]
                fa, fb = fa[np.isfinite(fa)], fb[np.isfinite(fb)]
                d = ks_distance(fa, fb) if len(fa) and len(fb) else math.nan
                eps = (float(eps_star(len(fa), len(fb), self.alpha, "exact")) if len(fa) and len(fb)
                       else math.nan)
                ks_p = float(stats.ks_2samp(fa, fb).pvalue) if len(fa) and len(fb) else math.nan
                # the true distance seen with 80 % power (analysis.ks.detectable_distance, at this eps*)
                detect = (eps + float(stats.norm.ppf(POWER)) * 0.5 * math.sqrt(1 / len(fa) + 1 / len(fb))
                          if math.isfinite(eps) else math.nan)
                comb = math.hypot(spa, spb)
                row = MeasureComparison(
                    amplitude=a, measure=m, n_a=na, n_b=nb, mean_volume_a=mva, se_volume_a=sva,
                    mean_volume_b=mvb, se_volume_b=svb, mean_phi_a=mpa, se_phi_a=spa,
                    mean_phi_b=mpb, se_phi_b=spb,
                    relative_difference_volume=(mvb - mva) / mva,
                    relative_difference_phi=(mpb - mpa) / mpa,
                    phi_difference_sigma=abs(mpb - mpa) / comb if comb > 0 else math.nan,
                    ks_distance=float(d), ks_eps_star=eps, ks_pvalue=ks_p,
                    ks_has_power=bool(math.isfinite(eps) and ks_has_power(eps)), ks_detectable=detect)
                if paired:
                    diff = qb[pair_b] - qa[pair_a]
                    md, sd, nd = mean_se(diff)
                    row.paired_n, row.paired_phi_difference, row.paired_phi_difference_se = nd, md, sd
                    row.paired_phi_difference_median, row.paired_signed_rank_p = robust_paired(diff)
                    by_pair[m][0].append(diff)
                    by_pair[m][1].append(qa[pair_a])
                rows.append(row)
                hist[(a, m)] = (fa, fb)
        pooled = ({m: _pooled_over_amplitudes(*by_pair[m]) for m in MEASURES}
                  if paired and len(amps) >= 2 else {})
        verdicts, spearman = self._verdicts(rows, amps, labels, paired, same_beds, pooled)
        structure = self._structure(amps, taps)
        for a, st in structure.items():
            peaks_agree = bool(abs(st["first_peak_a"] - st["first_peak_b"]) <= 2 * st["bin_width"] + 1e-12)
            verdicts.append({
                "claim": f"g(r) contact peaks of {labels[0]} and {labels[1]} coincide within two "
                         f"bins (A = {a:g}, {st['replicas']} replica pairs)",
                "status": "holds" if peaks_agree else "fails", "holds": peaks_agree,
                "detail": f"r = {st['first_peak_a']:.3f} vs {st['first_peak_b']:.3f}; "
                          f"max |φ_{labels[0]}(z) − φ_{labels[1]}(z)| = {st['phi_max_difference']:.3g}",
            })
        warnings += (unsettled_warnings({a: c for a, c in settling_counts(ra).items() if a in amps}, labels[0])
                     + unsettled_warnings({a: c for a, c in settling_counts(rb).items() if a in amps}, labels[1]))
        self.results = {
            "a": {"path": str(self.a_path), "engine": ra.engine, "engine_version": ra.engine_version,
                  "label": labels[0], "replicas": ra.replicas, "taps": ra.taps, "scene_text": ra.scene_text},
            "b": {"path": str(self.b_path), "engine": rb.engine, "engine_version": rb.engine_version,
                  "label": labels[1], "replicas": rb.replicas, "taps": rb.taps, "scene_text": rb.scene_text},
            "n_particles": ra.n_particles, "amplitudes": amps, "tail_taps": tail,
            "scene_differences": diffs, "scene_notes": scene_notes, "warnings": warnings,
            "taps_compared": [first, taps], "paired": paired, "same_beds": same_beds,
            "paired_replicas": len(common), "alpha": self.alpha,
            "rows": [asdict(r) for r in rows], "pooled": pooled, "spearman": spearman, "verdicts": verdicts,
            "structure": {repr(a): {k: v for k, v in st.items() if not k.startswith("_")}
                          for a, st in structure.items()},
        }
        self._structure_data = structure
        self._hist = hist
        return self

    def _verdicts(self, rows, amps, labels, paired, same_beds=True, pooled=None):
        verdicts, spearman = [], {}
        la, lb = labels
        pairs = {True: "paired replicas (same beds)", False: "paired replicas (same seeds, different beds)",
                 None: "paired replicas (same seeds)"}[same_beds]

        def verdict(claim, status, detail):
            return {"claim": claim, "status": status,
                    "holds": None if status == "no power" else status == "holds", "detail": detail}

        for m in MEASURES:
            rs = [r for r in rows if r.measure == m]
            off = [r.amplitude for r in rs if not (r.phi_difference_sigma <= SIGMA)]
            mv = _MEASURE_WORD[m]
            verdicts.append(verdict(
                f"⟨φ⟩(A) of {la} and {lb} agree within {SIGMA:g} σ ({mv})",
                "fails" if off else "holds",
                "at every amplitude" if not off else "not at A = " + ", ".join(f"{a:g}" for a in off)))
            ks_off = [r.amplitude for r in rs if not (r.ks_pvalue > self.alpha)]
            weak = [r for r in rs if not r.ks_has_power]
            claim = (f"final-tap {m} histograms of {la} and {lb} are compatible (KS, "
                     f"{100 * (1 - self.alpha):g} %)")
            if ks_off:
                status, detail = "fails", "not at A = " + ", ".join(f"{a:g}" for a in ks_off)
            elif weak:
                status = "no power"
                groups: dict = {}
                for r in weak:
                    groups.setdefault((r.ks_eps_star, r.n_a, r.n_b), []).append(f"{r.amplitude:g}")
                detail = (f"not rejected, but eps* > {NO_POWER_EPS:g} at A = "
                          + "; ".join(f"{', '.join(a)} (eps* = {e:.2g} with n = {na} and {nb})"
                                      for (e, na, nb), a in groups.items())
                          + ": the test would pass distributions differing by half their probability")
            else:
                status = "holds"
                detail = ("at every amplitude (largest eps* "
                          f"{max(r.ks_eps_star for r in rs):.2g}; distances >= "
                          f"{max(r.ks_detectable for r in rs):.2g} seen with 80 % power)")
            verdicts.append(verdict(claim, status, detail))
            if len(amps) >= 3:
                sp = spearman_exact([r.mean_phi_a for r in rs], [r.mean_phi_b for r in rs])
                rho, p = sp.rho, sp.pvalue
                spearman[m] = {"rho": rho, "p": p, "n": sp.n, "method": sp.method, "min_p": sp.min_pvalue}
                said = f"Spearman rho = {rho:.3g} (exact p = {p:.2g}, {sp.method}, n = {sp.n})"
                if not math.isfinite(rho):
                    status, detail = "no power", f"{said}: rho is undefined (a constant trend)"
                elif sp.min_pvalue > self.alpha:
                    status = "no power"
                    detail = (f"{said}: with {sp.n} amplitudes no ranking reaches p <= {self.alpha:g} "
                              f"(smallest attainable p = {sp.min_pvalue:.2g})")
                elif rho < RHO_SAME_RANKING - 1e-9:
                    status, detail = "fails", said
                elif p > self.alpha:
                    status, detail = "no power", f"{said}: not significant at {self.alpha:g}"
                else:
                    status, detail = "holds", said
                verdicts.append(verdict(
                    f"the ⟨φ⟩(A) trends of {la} and {lb} have the same ranking ({mv})", status, detail))
            else:
                spearman[m] = None
            if paired:
                off = [r.amplitude for r in rs if not (abs(r.paired_phi_difference)
                                                       <= SIGMA * r.paired_phi_difference_se)]
                verdicts.append(verdict(
                    f"{pairs}: no mean φ difference beyond {SIGMA:g} σ ({mv})",
                    "fails" if off else "holds",
                    "at every amplitude" if not off else "not at A = " + ", ".join(f"{a:g}" for a in off)))
                verdicts.append(verdict(
                    f"{pairs}: the mean φ difference is within {100 * RESOLUTION:g} % "
                    f"of φ ({mv}; equivalence test)", *_paired_equivalence(rs)))
                if (pooled or {}).get(m):
                    verdicts.append(verdict(
                        f"{pairs}, pooled over the amplitudes pair by pair: the mean φ difference "
                        f"is within {100 * RESOLUTION:g} % of φ ({mv}; equivalence test)",
                        *_pooled_verdict(pooled[m], self.alpha)))
        return verdicts, spearman

    def _structure(self, amps, tap: int) -> dict:
        """Per amplitude with snapshots of common replicas in both directories, at the
        last snapshot frame at or before ``tap`` (the last compared tap) in each file."""
        out: dict = {}
        if self.snapshots is None or not all(d.is_dir() for d in self.snapshots):
            return out
        da, db = self.snapshots
        for a in amps:
            pat = f"A{float(a)!r}_r*.dump"
            common = sorted({p.name for p in da.glob(pat)} & {p.name for p in db.glob(pat)})
            if not common:
                continue
            sa = measure_structure([da / n for n in common], tap=tap)
            sb = measure_structure([db / n for n in common], tap=tap)
            k = min(len(sa.phi), len(sb.phi))
            out[a] = {
                "replicas": len(common), "bin_width": float(sa.r[1] - sa.r[0]),
                "first_peak_a": sa.first_peak, "first_peak_b": sb.first_peak,
                "phi_max_difference": float(np.max(np.abs(sa.phi[:k] - sb.phi[:k]))),
                "_a": sa, "_b": sb,
            }
        return out

    def plot_structure(self, amplitude: float):
        import matplotlib
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        st = self._structure_data[amplitude]
        la, lb = self.results["a"]["label"], self.results["b"]["label"]
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.0, 3.4))
        for key, lab in (("_a", la), ("_b", lb)):
            ax1.plot(st[key].r, st[key].g, label=lab)
            ax2.plot(st[key].phi, st[key].z, label=lab)
        ax1.set_xlabel("r / a (dimensionless)")
        ax1.set_ylabel("g(r) (dimensionless)")
        ax1.set_title(f"A = {amplitude:g}")
        ax2.set_xlabel(r"$\phi(z)$ (dimensionless)")
        ax2.set_ylabel("z / a (dimensionless)")
        ax1.legend()
        fig.tight_layout()
        return fig

    # ------------------------------------------------------------------ figures
    def plot_histograms(self, measure: str = "volume"):
        import matplotlib
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        amps = self.results["amplitudes"]
        fig, axes = plt.subplots(1, len(amps), figsize=(3.6 * len(amps), 3.2), squeeze=False)
        la, lb = self.results["a"]["label"], self.results["b"]["label"]
        for ax, a in zip(axes[0], amps):
            fa, fb = self._hist[(a, measure)]
            both = np.concatenate([fa, fb])
            bins = np.histogram_bin_edges(both, bins=min(30, max(5, len(both) // 4)))
            ax.hist(fa, bins=bins, alpha=0.55, density=True, label=la)
            ax.hist(fb, bins=bins, alpha=0.55, density=True, label=lb)
            ax.set_title(f"A = {a:g}")
            ax.set_xlabel(("V" if measure == "volume" else "bulk V") + r" ($a^3$)")
        axes[0][0].set_ylabel(r"probability density ($a^{-3}$)")
        axes[0][0].legend()
        fig.tight_layout()
        return fig

    def plot_phi(self, measure: str = "volume"):
        import matplotlib
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        rs = [r for r in self.results["rows"] if r["measure"] == measure]
        fig, ax = plt.subplots(figsize=(5.0, 3.6))
        x = np.array([r["amplitude"] for r in rs])
        for key, lab, dx in (("a", self.results["a"]["label"], -0.03), ("b", self.results["b"]["label"], 0.03)):
            ax.errorbar(x + dx, [r[f"mean_phi_{key}"] for r in rs], yerr=[r[f"se_phi_{key}"] for r in rs],
                        marker="o", capsize=3, label=lab)
        ax.set_xlabel(r"tap amplitude A (dimensionless: tap speed / $\sqrt{g a}$)")
        ax.set_ylabel((r"$\langle\phi\rangle$" if measure == "volume" else r"$\langle\phi\rangle$ (bulk)")
                      + " (dimensionless)")
        ax.legend()
        fig.tight_layout()
        return fig


# ---------------------------------------------------------------------------- the report
TEMPLATES = Path(__file__).with_name("templates")

#: The columns of the per-amplitude tables: (row key, which file or None, heading); the
#: headings name the files by their labels. Keys of a row that no table names are shown too,
#: in a table of their own (humanised), never dropped.
_MEANS = ("replicas", "mean_volume_a", "mean_volume_b", "relative_difference_volume",
          "mean_phi_a", "mean_phi_b", "relative_difference_phi", "phi_difference_sigma")
_DISTRIBUTIONS = ("ks_distance", "ks_eps_star", "paired_n", "paired_phi_difference")
_ERRORS = {"mean_volume_a": "se_volume_a", "mean_volume_b": "se_volume_b", "mean_phi_a": "se_phi_a",
           "mean_phi_b": "se_phi_b", "paired_phi_difference": "paired_phi_difference_se"}

PROSE = {
    "means": ("Per replica the mean over the taps compared, then the mean and its standard error over "
              "the completed replicas of each file. ΔV / V and Δφ / φ are ({lb} − {la}) / {la}; "
              "|Δ⟨φ⟩| / σ is the difference of the means over their combined standard error (they agree "
              "within {sigma:g} σ)."),
    "distributions": ("The KS distance between the two files' final-tap ensembles (independent replicas) "
                      "against the critical value ε*(n₁, n₂) at level α; for the replica seeds both files "
                      "hold (the same prepared beds), the mean of the paired differences φ_{lb} − φ_{la} "
                      "over the pairs (paired Δφ) with its standard error (\"Other quantities\": the pairs' "
                      "median and the two-sided Wilcoxon signed-rank p, a check that a few beds far out "
                      "cannot carry; a diagnostic, not a verdict)."),
    "structure": ("g(r) (MDAnalysis InterRDF) and the packing profile φ(z) of the final snapshot frames "
                  "of the replicas both engines dumped; the verdict: the contact peaks agree within two "
                  "bins."),
}


def _headings(la, lb):
    return {"replicas": f"replicas {la} / {lb}", "n_a": f"replicas {la}", "n_b": f"replicas {lb}",
            "mean_volume_a": f"⟨V⟩ {la}", "mean_volume_b": f"⟨V⟩ {lb}",
            "relative_difference_volume": "ΔV / V",
            "mean_phi_a": f"⟨φ⟩ {la}", "mean_phi_b": f"⟨φ⟩ {lb}",
            "relative_difference_phi": "Δφ / φ",
            "phi_difference_sigma": "|Δ⟨φ⟩| / σ", "ks_distance": "KS D",
            "ks_eps_star": "ε*", "paired_n": "pairs",
            "paired_phi_difference": "paired Δφ",
            "first_peak_a": f"g(r) contact peak r, {la}", "first_peak_b": f"g(r) contact peak r, {lb}",
            "phi_max_difference": f"max |φ_{la}(z) − φ_{lb}(z)|"}


def _row_table(rows, keys, heads, caption, id) -> "Table":
    cols = ["A"] + [heads.get(k, k) for k in keys]
    body = []
    for r in rows:
        cells = [Cell(format_value(r["amplitude"]), "key")]
        for k in keys:
            ek = _ERRORS.get(k)
            v = r.get(k)
            e = r.get(ek) if ek else None
            if k == "replicas":
                cells.append(Cell(f"{r['n_a']} / {r['n_b']}", "num"))
                continue
            if k == "paired_n" and not v:
                cells.append(Cell("—", "num"))
                continue
            if k == "paired_phi_difference" and not r.get("paired_n"):
                cells.append(Cell("no paired beds", "text"))
                continue
            text = format_quantity(k, v, e)
            cls = "num"
            if k == "phi_difference_sigma" and isinstance(v, float) and math.isfinite(v):
                cls = "num ok" if v <= SIGMA else "num bad"
            if k == "ks_distance" and isinstance(v, float) and math.isfinite(v):
                cls = "num ok" if v <= r["ks_eps_star"] else "num bad"
            cells.append(Cell(text, cls))
        body.append(cells)
    return Table(cols, body, caption=caption, id=id, wide=len(cols) > 7)


def comparison_view(res: dict, figs: dict) -> dict:
    """Everything comparison.html / comparison.md show (``res``: the results with "figures";
    ``figs``: {name: PNG path})."""
    la, lb = res["a"]["label"], res["b"]["label"]
    heads = _headings(la, lb)
    shown = set(_MEANS) | set(_DISTRIBUTIONS) | set(_ERRORS.values()) | {"amplitude", "measure", "n_a", "n_b"}
    sections = {"verdicts": Section("verdicts", "Verdicts"),
                "files": Section("files", "The files and the scenes")}
    measures = []
    for m in MEASURES:
        rows = [r for r in res["rows"] if r["measure"] == m]
        if not rows:
            continue
        t0, t1 = res["taps_compared"]
        mid = f"measure-{m.replace('_', '-')}"
        means = _row_table(rows, _MEANS, heads, f"Means over taps {t0}–{t1}", f"{mid}-means")
        dist = _row_table(rows, _DISTRIBUTIONS, heads, "Final-tap histograms and paired beds", f"{mid}-histograms")
        extra = {f"A = {format_value(r['amplitude'])}": {k: v for k, v in r.items() if k not in shown}
                 for r in rows}
        extra_t = (columns_table(extra, context="comparison", caption="Other quantities", id=f"{mid}-other")
                   if any(extra.values()) else None)
        mf = {}
        for kind, cap in (("histograms", f"Final-tap histograms of {label(m, 'measure')} of {la} and {lb} at "
                                         "each amplitude (densities on common bins)."),
                          ("phi", f"⟨φ⟩(A) of {la} and {lb} from {label(m, 'measure')}: the mean over the "
                                  "taps compared, with its standard error over the replicas.")):
            name = f"{kind}_{m}"
            if name in figs:
                mf[kind] = figure(figs[name], cap, f"fig-{kind}-{m.replace('_', '-')}",
                                  scale=0.9 if kind == "phi" else 1.0)
        sec = Section(mid, f"Per amplitude: {label(m, 'measure')}")
        sec.children = [Section(means.id, "means"), Section(dist.id, "histograms and paired beds")]
        measures.append({"section": sec, "means": means, "dist": dist, "extra": extra_t, "measure": m,
                         "trend": [mf["phi"]] if "phi" in mf else [],
                         "hist": [mf["histograms"]] if "histograms" in mf else []})
        sections[mid] = sec
    structure = None
    if res["structure"]:
        recs = {f"A = {format_value(float(a))}": st for a, st in res["structure"].items()}
        sfigs = [figure(figs[f"structure_A{a}"], f"g(r) and φ(z) at A = {format_value(float(a))} "
                                                 f"({st['replicas']} replica pairs): {la} and {lb} overlaid.",
                        f"fig-structure-{i}")
                 for i, (a, st) in enumerate(res["structure"].items()) if f"structure_A{a}" in figs]
        slabels = {k: heads[k] for k in ("first_peak_a", "first_peak_b", "phi_max_difference")}
        slabels["replicas"] = "replica pairs"
        structure = {"table": columns_table(recs, context="structure", labels=slabels, id="structure-results",
                                            corner="quantity"), "figures": sfigs}
        sections["structure"] = Section("structure", "Structure: g(r) and φ(z)")
    for i, s in enumerate(sections.values()):
        s.number = i + 1
    n = 0
    for f in [f for b in measures for f in b["trend"] + b["hist"]] + (structure["figures"] if structure else []):
        n += 1
        f.number = n
    contents = list(sections.values())
    if res.get("warnings"):
        contents.insert(0, Section("warnings", f"Warnings ({len(res['warnings'])})"))
    verdicts = [{"word": _status(v), "cls": {"holds": "ok", "fails": "bad"}.get(_raw_status(v), "unsure"),
                 "claim": v["claim"], "detail": v["detail"]} for v in res["verdicts"]]
    n_fail = sum(_raw_status(v) == "fails" for v in res["verdicts"])
    n_weak = sum(_raw_status(v) == "no power" for v in res["verdicts"])
    files = columns_table({f"{la} (A)": {k: v for k, v in res["a"].items() if k != "scene_text"},
                           f"{lb} (B)": {k: v for k, v in res["b"].items() if k != "scene_text"}},
                          context="comparison", corner="", caption="Results files", id="files-table",
                          order=("label", "engine", "engine_version", "replicas", "taps", "path"))
    beds = {True: "yes", False: "no: the pairs share seeds, not beds",
            None: "no pair complete in both yet" if res["paired"] else "no shared replica seeds: no pairs"}
    settings = kv_table({**{k: res[k] for k in ("n_particles", "amplitudes", "tail_taps", "taps_compared",
                                                "paired", "paired_replicas", "alpha")},
                         "same_beds": beds[res.get("same_beds")]},
                        context="comparison", caption="What is compared", id="settings-table")
    spearman = Table(["measure", label("rho"), label("p")],
                     [[Cell(label(m, "measure"), "key"), Cell(format_value(sp["rho"]), "num"),
                       Cell(format_value(sp["p"], digits=2), "num")]
                      for m, sp in res["spearman"].items() if sp],
                     caption="Spearman rank correlation of the ⟨φ⟩(A) trends", id="spearman-table")
    notes = []
    if not any(res["spearman"].values()):
        notes.append("Fewer than three amplitudes: no verdict on the ⟨φ⟩(A) trend (Spearman).")
    if not res["paired"]:
        notes.append("Fewer than two replica seeds in both files: no paired comparison of the same beds.")
    scene = scene_view({f"{la} (A)": res["a"].get("scene_text"), f"{lb} (B)": res["b"].get("scene_text")})
    return dict(
        title=f"{la} vs {lb}: N = {res['n_particles']}",
        subtitle=(f"A: {Path(res['a']['path']).name} ({res['a']['engine']} {res['a']['engine_version']}) · "
                  f"B: {Path(res['b']['path']).name} ({res['b']['engine']} {res['b']['engine_version']}) · "
                  f"{len(res['amplitudes'])} amplitudes · {n_fail} of {len(verdicts)} verdicts fail, {n_weak} have no power"),
        warnings=res.get("warnings", []), notes=notes, contents=contents, sec=sections, verdicts=verdicts,
        files=files, settings=settings, spearman=spearman if spearman.rows else None, scene=scene,
        measures=measures, structure=structure, prose={k: v.format(sigma=SIGMA, la=la, lb=lb) for k, v in PROSE.items()},
        footer=f"tapsuite engine comparison · {la} vs {lb} · the numbers in full precision are in "
               "comparison.json beside this file")


def _raw_status(v: dict) -> str:
    return v.get("status") or ("holds" if v["holds"] else "fails")


def _status(v: dict) -> str:
    """The verdict's word in the reports: holds, FAILS or NO POWER."""
    st = _raw_status(v)
    return "holds" if st == "holds" else st.upper()


def write_comparison(a, b, outdir, *, tail: int | None = None, alpha: float = 0.01,
                     snapshots="auto", allow_different: bool = False) -> dict:
    """Compare results files ``a`` and ``b``; write comparison.{json,md,html} and figures.

    comparison.html is self-contained (figures embedded); comparison.md links the PNGs
    beside it. Both are rendered by :mod:`analysis.render` from ``validation/templates``.
    Stores of different scenes raise :class:`SceneMismatch` unless ``allow_different``
    (then the differences are warnings in the returned dict and at the top of the reports)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    cmp = EngineComparison(a, b, tail=tail, alpha=alpha, snapshots=snapshots,
                           allow_different=allow_different).run()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {}
    for m in MEASURES:
        for kind, fn in (("histograms", cmp.plot_histograms), ("phi", cmp.plot_phi)):
            fig = fn(m)
            name = f"{kind}_{m}.png"
            fig.savefig(out / name, dpi=100)
            figs[f"{kind}_{m}"] = name
            plt.close(fig)
    for amp in cmp._structure_data:
        fig = cmp.plot_structure(amp)
        name = f"structure_A{amp!r}.png"
        fig.savefig(out / name, dpi=100)
        figs[f"structure_A{amp!r}"] = name
        plt.close(fig)
    res = dict(cmp.results, figures=figs)

    (out / "comparison.json").write_text(json.dumps(json_safe(res), indent=2) + "\n")
    view = comparison_view(res, {k: out / v for k, v in figs.items()})
    (out / "comparison.md").write_text(render("comparison.md.j2", template_dirs=(TEMPLATES,), **view),
                                       encoding="utf-8")
    (out / "comparison.html").write_text(render("comparison.html.j2", template_dirs=(TEMPLATES,), **view),
                                         encoding="utf-8")
    return res


def _paired_lines(pairs, m) -> list[str]:
    """Markdown: per amplitude each file's paired Δφ / φ against the reference (mean ± s.e. over
    the pairs, %), its distance in standard errors and the pairs, then the pooled row (each
    pair's mean over the amplitudes); empty when no file shares seeds with the reference."""
    if not any(r.get("paired_n") for c in pairs for r in c["rows"] if r["measure"] == m):
        return []

    def pct(d, se, phi, n):
        if not n or d is None or se is None or not (math.isfinite(d) and math.isfinite(se)):
            return "—"
        sig = f", {abs(d) / se:.1f}σ" if se > 0 else ""
        return f"{100 * d / phi:+.2f} ± {100 * se / phi:.2f} %{sig} ({n})"

    def beds(c):
        return {True: "same beds", False: "same seeds, other beds", None: "same seeds"}[c.get("same_beds")]
    out = ["", f"Paired Δφ / φ from {_MEASURE_WORD[m]} (mean ± s.e. over the pairs, its σ, the pairs):", "",
           "| A | " + " | ".join(f"{c['label']} ({c['folder']}, {beds(c)})" for c in pairs) + " |",
           "|---|" + "---|" * len(pairs)]
    amps = sorted({r["amplitude"] for c in pairs for r in c["rows"] if r["measure"] == m})
    for a in amps:
        rows = [next((r for r in c["rows"] if r["measure"] == m and r["amplitude"] == a), None) for c in pairs]
        out.append(f"| {format_value(a)} | " + " | ".join(
            pct(r["paired_phi_difference"], r["paired_phi_difference_se"], r["mean_phi_a"], r["paired_n"])
            if r else "—" for r in rows) + " |")
    pooled = [c["pooled"].get(m) for c in pairs]
    if any(pooled):
        out.append("| pooled, pair by pair | " + " | ".join(
            pct(p["difference"], p["se"], p["phi"], p["n"]) if p else "—" for p in pooled) + " |")

    def robust(med, p, phi, n):
        if not n or med is None or not math.isfinite(med):
            return "—"
        return f"{100 * med / phi:+.2f} %, p = {f'{p:.2g}' if p is not None and math.isfinite(p) else '—'}"
    out += ["", f"The same pairs, a check that beds far out cannot carry (a diagnostic, not a verdict): the median "
                f"paired Δφ / φ from {_MEASURE_WORD[m]} and the Wilcoxon signed-rank p (two-sided):", "",
            "| A | " + " | ".join(c["label"] for c in pairs) + " |", "|---|" + "---|" * len(pairs)]
    for a in amps:
        rows = [next((r for r in c["rows"] if r["measure"] == m and r["amplitude"] == a), None) for c in pairs]
        out.append(f"| {format_value(a)} | " + " | ".join(
            robust(r.get("paired_phi_difference_median"), r.get("paired_signed_rank_p"), r["mean_phi_a"],
                   r["paired_n"]) if r else "—" for r in rows) + " |")
    if any(pooled):
        out.append("| pooled, pair by pair | " + " | ".join(
            robust(p.get("median"), p.get("signed_rank_p"), p["phi"], p["n"]) if p else "—" for p in pooled) + " |")
    return out


def write_comparisons(paths, outdir, *, tail: int | None = None, alpha: float = 0.01,
                      allow_different: bool = False) -> dict:
    """Compare the first store of ``paths`` (the reference) with each of the others.

    Two stores: exactly :func:`write_comparison` into ``outdir``. More: each pair's full
    report in ``outdir/<k>-<stem of store k>/`` (k = 1, 2, ...) and, in ``outdir``,
    ``comparisons.json`` and ``comparisons.md``: one row per other store (engine, version,
    the verdicts' counts) and, per measure and amplitude, each store's <phi> against the
    reference's (relative difference and its distance in combined standard errors). When two
    or more of the others are one DEM engine at different contact times, their series is
    extrapolated to t_c -> 0 against the reference (:mod:`validation.contact_series`) and
    drawn (``contact_series_<engine>_<measure>.png``). Returns ``{"reference",
    "comparisons": [...], "warnings": [...]}`` (the warnings of every pair) and, with a
    series, ``"contact_time_series"``.
    """
    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise ValueError(f"compare needs at least two results files, got {len(paths)}")
    if len(paths) == 2:
        return write_comparison(paths[0], paths[1], outdir, tail=tail, alpha=alpha,
                                allow_different=allow_different)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    pairs, warnings = [], []
    for k, p in enumerate(paths[1:], 1):
        folder = f"{k}-{p.stem}"
        res = write_comparison(paths[0], p, out / folder, tail=tail, alpha=alpha, allow_different=allow_different)
        warnings += [f"{folder}: {w}" for w in res.get("warnings", ())]
        counts = {s: sum((v.get("status") or ("holds" if v["holds"] else "fails")) == s for v in res["verdicts"])
                  for s in ("holds", "fails", "no power")}
        pairs.append({"folder": folder, "path": str(p), "engine": res["b"]["engine"],
                      "engine_version": res["b"]["engine_version"], "label": res["b"]["label"],
                      "verdicts": counts, "failed_claims": [v["claim"] for v in res["verdicts"]
                                                            if (v.get("status") or "") == "fails"],
                      "same_beds": res.get("same_beds"), "pooled": res.get("pooled") or {},
                      "rows": [{k2: r.get(k2) for k2 in ("amplitude", "measure", "mean_phi_a", "se_phi_a", "mean_phi_b",
                                                         "se_phi_b", "relative_difference_phi", "phi_difference_sigma",
                                                         "paired_n", "paired_phi_difference",
                                                         "paired_phi_difference_se", "paired_phi_difference_median",
                                                         "paired_signed_rank_p")}
                               for r in res["rows"]]})
    ref = res["a"]
    summary = {"reference": {"path": str(paths[0]), "engine": ref["engine"], "engine_version": ref["engine_version"]},
               "comparisons": pairs, "warnings": warnings}
    (out / "comparisons.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    lines = [f"# {ref['engine']} ({paths[0].name}) against {len(pairs)} other results files", "",
             "Each row links the full two-store report (the reference is A in each).", "",
             "| report | engine | version | holds | fails | no power |", "|---|---|---|---|---|---|"]
    for c in pairs:
        v = c["verdicts"]
        lines.append(f"| [{c['folder']}]({c['folder']}/comparison.md) | {c['engine']} | {c['engine_version']} | "
                     f"{v['holds']} | {v['fails']} | {v['no power']} |")
    for m in MEASURES:
        lines += ["", f"## ⟨φ⟩(A) from {_MEASURE_WORD[m]}: each file against the reference", "",
                  "| A | " + f"{ref['engine']} (reference) | "
                  + " | ".join(f"{c['label']} ({c['folder']}): ⟨φ⟩, Δφ / φ, σ" for c in pairs) + " |",
                  "|---|---|" + "---|" * len(pairs)]
        amps = sorted({r["amplitude"] for c in pairs for r in c["rows"] if r["measure"] == m})
        for a in amps:
            rows = [next((r for r in c["rows"] if r["measure"] == m and r["amplitude"] == a), None) for c in pairs]
            first = next(r for r in rows if r is not None)
            cells = [f"{format_value(r['mean_phi_b'], r['se_phi_b'])}, {format_value(r['relative_difference_phi'])}, "
                     f"{format_value(r['phi_difference_sigma'])}" if r else "—" for r in rows]
            lines.append(f"| {format_value(a)} | {format_value(first['mean_phi_a'], first['se_phi_a'])} | "
                         + " | ".join(cells) + " |")
        lines += _paired_lines(pairs, m)
    series = contact_time_series(paths[0], paths[1:], tail=tail)
    if series:
        import matplotlib.pyplot as plt
        summary["contact_time_series"] = series
        lines += series_markdown(series)
        for s in series:
            for m in MEASURES:
                name = f"contact_series_{s['engine']}_{m}.png"
                fig = plot_series(s, m)
                if fig is None:
                    continue
                fig.savefig(out / name, dpi=100)
                plt.close(fig)
                lines += ["", f"![paired Δφ of {s['engine']} against t_c ({_MEASURE_WORD[m]})]({name})"]
        (out / "comparisons.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    if warnings:
        lines += ["", "## Warnings", ""] + [f"* {w}" for w in warnings]
    (out / "comparisons.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return summary

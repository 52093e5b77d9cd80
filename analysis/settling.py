"""Statistics and the figure of the settling study (docs/settling.md), on plain arrays.

For each amplitude the study has, per bed, the volumes measured by the scene's settling
rule and by a plain (no-shortcut) wait k times as long, started from the same tapped state.
:func:`compare_paired` turns them into the verdict of the acceptance rule: the paired mean
difference must lie within a tolerance (0.3 % of the mean, or a quarter of the ensemble's
standard deviation if that is larger) and the two samples must pass a two-sample KS test;
with too few beds to decide, the verdict is "cannot tell", with the beds that would tell.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from analysis.convergence import mean_se
from analysis.ks import shift_of_distance

#: Relative tolerance on the paired mean difference (the acceptance rule of the study).
RELATIVE_TOLERANCE = 0.003
#: ... or this fraction of the ensemble's standard deviation, if larger.
SD_FRACTION = 0.25
#: KS significance level (reject "same distribution" below it).
KS_ALPHA = 0.01
#: The mean verdict is an equivalence test (two one-sided tests at 2.5 % each, Student t).
EQUIVALENCE_ALPHA = 0.05
#: Power at which "beds that would tell" and the detectable difference are quoted.
POWER = 0.80


@dataclass
class PairedComparison:
    n: int
    mean_rule: float
    mean_reference: float
    difference: float              # mean of rule - reference
    difference_error: float        # its standard error
    relative_difference: float     # difference / mean_reference
    ensemble_sd: float             # sd of the reference values across beds
    tolerance: float               # max(0.3 % of the mean, sd / 4)
    tolerance_kind: str            # which of the two applied
    t_quantile: float              # Student t, 97.5 %, n - 1 degrees of freedom
    detectable: float              # smallest paired difference a two-sided 5 % test sees with 80 % power
    beds_to_tell: int | None       # beds that would decide the mean verdict with 80 % power, if undecided
    mean_verdict: str              # "within tolerance", "beyond tolerance", "cannot tell"
    ks_statistic: float
    ks_pvalue: float
    ks_critical: float             # the KS distance the test needs at 1 % for these n (its power)
    verdict: str                   # "passes", "fails", "cannot tell"
    reason: str
    ks_shape_pvalue: float = math.nan  # KS once the paired median offset is removed: the shapes alone
    ks_shift_seen: float = math.nan    # the normal shift (in sd) whose CDFs differ by ks_critical: ~80 % power

    def to_dict(self) -> dict:
        return asdict(self)


def compare_paired(rule: np.ndarray, reference: np.ndarray) -> PairedComparison:
    """Verdict on one measure at one amplitude.

    Mean: the paired difference d +- t s.e. (Student t, n - 1) against the tolerance:
    within it when |d| + t s.e. < tol (equivalence), beyond it when |d| - t s.e. > tol,
    otherwise cannot tell, with the beds that would tell at 80 % power. Distribution: KS
    at 1 % (an identity test without a tolerance: at small n it misses large shifts, and on
    a nearly degenerate distribution it sees shifts far below the tolerance; both are
    reported). Overall: passes when the mean is within tolerance and KS does not reject;
    fails when the mean is beyond it or KS rejects; otherwise cannot tell (also when KS has
    no power at all: a critical distance above 1, n <= 5).
    """
    rule = np.asarray(rule, dtype=float)
    reference = np.asarray(reference, dtype=float)
    if rule.shape != reference.shape or rule.ndim != 1:
        raise ValueError(f"rule and reference must be 1-d arrays of one length, got {rule.shape} and {reference.shape}")
    n = rule.size
    if n < 2:
        raise ValueError(f"a paired comparison needs at least 2 beds, got {n}")
    d = rule - reference
    diff = float(d.mean())
    err = float(d.std(ddof=1) / math.sqrt(n))
    mean_ref = float(reference.mean())
    sd = float(reference.std(ddof=1))
    rel_tol = RELATIVE_TOLERANCE * abs(mean_ref)
    tol, kind = (rel_tol, "0.3 % of the mean") if rel_tol >= SD_FRACTION * sd else (SD_FRACTION * sd, "sd / 4")
    t = float(stats.t.ppf(1.0 - EQUIVALENCE_ALPHA / 2.0, n - 1))
    z = float(stats.norm.ppf(1.0 - EQUIVALENCE_ALPHA / 2.0) + stats.norm.ppf(POWER))
    detectable = z * err
    if abs(diff) + t * err < tol:
        mean_verdict, beds = "within tolerance", None
    elif abs(diff) - t * err > tol:
        mean_verdict, beds = "beyond tolerance", None
    else:
        mean_verdict = "cannot tell"
        gap = abs(tol - abs(diff))
        beds = math.ceil(n * (z * err / gap) ** 2) if gap > 0 else None
    ks = stats.ks_2samp(rule, reference)
    # a diagnostic beside the verdict, not part of it: whether what KS sees is a common offset
    # (which the mean test bounds) or a difference of shape
    shape = stats.ks_2samp(rule - float(np.median(d)), reference)
    ks_crit = float(math.sqrt(-0.5 * math.log(KS_ALPHA / 2.0)) * math.sqrt(2.0 / n))
    # KS's power in the units of the tolerance: a normal shift this large (in ensemble sd) is
    # rejected ~80 % of the time (simulated: 77-87 % at 8-64 beds; the sample D runs above the
    # true one), much smaller ones seldom; sd / 4 is seen so only at ~540 beds
    seen = float(shift_of_distance(ks_crit))
    said = f"paired difference {diff:+.3g} ± {err:.2g} (s.e.; t = {t:.2f}) against the tolerance {tol:.3g}"
    if mean_verdict == "beyond tolerance" or ks.pvalue < KS_ALPHA:
        verdict = "fails"
        reason = (f"{said}: {mean_verdict}" if mean_verdict == "beyond tolerance"
                  else f"{said}: {mean_verdict}; but KS rejects one distribution (p = {ks.pvalue:.2g}, "
                       f"D = {ks.statistic:.2f}; with the paired median offset {float(np.median(d)):+.3g} "
                       f"removed, p = {shape.pvalue:.2g})")
    elif mean_verdict == "within tolerance" and ks_crit >= 1.0:  # no KS distance can reach it
        verdict = "cannot tell"
        reason = (f"{said}: within it, but KS has no power at n = {n} (critical D {ks_crit:.2f} > 1): "
                  f"it can reject nothing below {math.floor(2.0 * 1.628 ** 2) + 1} beds")
    elif mean_verdict == "within tolerance":
        verdict, reason = "passes", (f"{said}: within it; KS p = {ks.pvalue:.2g} (critical D {ks_crit:.2f} at "
                                     f"n = {n}: it sees only shifts of ~{seen:.2g} sd or more)")
    else:
        verdict = "cannot tell"
        reason = f"{said}: cannot tell" + (f"; about {beds} beds would tell (80 % power)" if beds else "")
    return PairedComparison(n=n, mean_rule=float(rule.mean()), mean_reference=mean_ref, difference=diff,
                            difference_error=err, relative_difference=diff / mean_ref if mean_ref else math.nan,
                            ensemble_sd=sd, tolerance=tol, tolerance_kind=kind, t_quantile=t, detectable=detectable,
                            beds_to_tell=beds, mean_verdict=mean_verdict, ks_statistic=float(ks.statistic),
                            ks_pvalue=float(ks.pvalue), ks_critical=ks_crit, verdict=verdict, reason=reason,
                            ks_shape_pvalue=float(shape.pvalue), ks_shift_seen=seen)


#: Bootstrap resamples (over beds) for the bound on the creep beyond the reference, and its seed.
CREEP_RESAMPLES = 4000
CREEP_SEED = 20261218
#: The one-sided bound quoted on the remaining creep.
CREEP_LEVEL = 0.975


@dataclass
class CreepBeyond:
    """How far the longest plain wait may still lie from the end of the creep.

    With the rule's value at its stop t, and plain waits of ``short`` t and ``long`` t on the
    same beds, the paired drifts d1 = rule - short and d2 = short - long say whether the creep
    slows: a logarithmic creep, which never ends, drifts at one rate per e-fold of time, so
    (d2 / ln(long/short)) / (d1 / ln short) ~ 1; a settling one falls well below it. The
    remaining drift of the long wait is extrapolated by V(t) = V_inf + C t^-alpha through the
    three means (the slowest decay of the usual forms that still converges: an exponential
    would leave less), with a bootstrap bound over beds.
    """
    n: int
    factors: tuple[float, float]     # (short, long), in units of the rule's stop time
    drift_first: float               # mean of rule - short wait
    drift_first_error: float
    drift_second: float              # mean of short - long wait
    drift_second_error: float
    log_rate_ratio: float            # drift per e-fold of time, second interval / first (~1: logarithmic creep)
    exponent: float                  # alpha of the power law through the three means (nan if none)
    remaining: float                 # long wait - V_inf under that law (same units as the volumes)
    remaining_bound: float           # |remaining| at CREEP_LEVEL over the bootstrap (inf: no decay in too many)
    relative_remaining_bound: float  # remaining_bound / mean of the long wait
    verdict: str                     # "slowing", "no creep resolved", "not monotone", "not shown to slow"
    reason: str

    def to_dict(self) -> dict:
        return asdict(self)


def _power_law_remaining(d1, d2, short: float, long: float) -> tuple[np.ndarray, np.ndarray]:
    """alpha and V(long) - V_inf of V = V_inf + C t^-alpha through the drifts d1, d2 (arrays).

    d2 / d1 = (short^-a - long^-a) / (1 - short^-a) falls monotonically from
    ln(long/short) / ln(short) (a -> 0) to 0 (a -> inf); a ratio at or above the first has no
    converging power law (inf), one at or below 0 means the creep has stopped (0).
    """
    d1 = np.asarray(d1, dtype=float)
    d2 = np.asarray(d2, dtype=float)
    a_grid = np.geomspace(1e-4, 60.0, 4000)
    g = (short ** -a_grid - long ** -a_grid) / (1.0 - short ** -a_grid)     # decreasing in a
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d1 != 0.0, d2 / d1, np.nan)
    alpha = np.interp(ratio, g[::-1], a_grid[::-1])
    rem = d2 * long ** -alpha / (short ** -alpha - long ** -alpha)
    rem = np.where(ratio >= g[0], np.inf, np.where(ratio <= 0.0, 0.0, rem))
    alpha = np.where((ratio >= g[0]) | (ratio <= 0.0) | ~np.isfinite(ratio), np.nan, alpha)
    return alpha, np.where(np.isfinite(ratio), rem, np.nan)


def creep_beyond(rule: np.ndarray, short: np.ndarray, long: np.ndarray, factors: tuple[float, float]) -> CreepBeyond:
    """Is the longest plain wait a reference? The creep's slowing and what is left of it.

    ``rule``, ``short``, ``long``: one measure per bed at the rule's stop and after the two
    plain waits (``factors`` x the rule's time). Verdict: *no creep resolved* when neither
    drift is beyond two standard errors (the bound is then the long wait's own resolution,
    |d2| + 2 s.e.); *not monotone* when the second drift is resolved against the first's sign
    (no bound: the law does not apply); *slowing* when the bootstrap bound on the remaining
    creep is finite; otherwise *not shown to slow* (a creep per e-fold of time that may not
    fall: no finite wait is then shown to be a reference).
    """
    rule, short, long = (np.asarray(x, dtype=float) for x in (rule, short, long))
    n = rule.size
    if not (rule.shape == short.shape == long.shape) or rule.ndim != 1 or n < 3:
        raise ValueError(f"rule, short and long must be 1-d arrays of one length >= 3, got "
                         f"{rule.shape}, {short.shape}, {long.shape}")
    fs, fl = (float(f) for f in factors)
    if not 1.0 < fs < fl:
        raise ValueError(f"factors must satisfy 1 < short < long, got {factors!r}")
    e1, e2 = rule - short, short - long
    (d1, s1, _), (d2, s2, _) = mean_se(e1), mean_se(e2)
    per_efold = (d2 / math.log(fl / fs)) / (d1 / math.log(fs)) if d1 else math.nan
    alpha, rem = (float(x[0]) for x in _power_law_remaining(np.array([d1]), np.array([d2]), fs, fl))
    rng = np.random.default_rng(CREEP_SEED)
    pick = rng.integers(0, n, size=(CREEP_RESAMPLES, n))
    _, rems = _power_law_remaining(e1[pick].mean(axis=1), e2[pick].mean(axis=1), fs, fl)
    rems = np.abs(np.where(np.isnan(rems), np.inf, rems))
    bound = float(np.sort(rems)[math.ceil(CREEP_LEVEL * rems.size) - 1])  # an order statistic: inf-safe
    mean_long = float(long.mean())
    if abs(d1) <= 2.0 * s1 and abs(d2) <= 2.0 * s2:
        bound = abs(d2) + 2.0 * s2
        verdict = "no creep resolved"
        reason = (f"rule - {fs:g}x {d1:+.3g} ± {s1:.2g}, {fs:g}x - {fl:g}x {d2:+.3g} ± {s2:.2g}: neither "
                  f"beyond 2 s.e.; the {fl:g}x wait is bounded by its own resolution, {bound:.2g}")
    elif abs(d2) > 2.0 * s2 and d1 * d2 < 0.0:
        bound = math.nan
        verdict = "not monotone"
        reason = (f"the {fl:g}x wait moved back by {d2:+.3g} ± {s2:.2g} against rule - {fs:g}x {d1:+.3g} ± {s1:.2g}: "
                  "not a creep that a decaying law extrapolates (a measurement whose own bias changes as the "
                  f"bed cools would do this); its size is |{fs:g}x - {fl:g}x|")
    elif math.isfinite(bound):
        verdict = "slowing"
        reason = (f"drift per e-fold of time {per_efold:.2f}x from the first interval to the second; "
                  f"t^-{alpha:.2g} through the three means leaves {rem:+.2g} beyond the {fl:g}x wait "
                  f"(|.| <= {bound:.2g} at {100 * CREEP_LEVEL:g} %, {n} beds bootstrapped)")
    else:
        verdict = "not shown to slow"
        reason = (f"rule - {fs:g}x {d1:+.3g} ± {s1:.2g}, {fs:g}x - {fl:g}x {d2:+.3g} ± {s2:.2g}: the creep "
                  f"is not shown to converge (bound {bound:.2g}); a longer wait would tell")
    return CreepBeyond(n=n, factors=(fs, fl), drift_first=d1, drift_first_error=s1, drift_second=d2,
                       drift_second_error=s2, log_rate_ratio=per_efold, exponent=alpha, remaining=rem,
                       remaining_bound=bound, relative_remaining_bound=bound / mean_long if mean_long else math.nan,
                       verdict=verdict, reason=reason)


def plot_settling(path, curves: dict, marks: dict, *, title: str, rule: str) -> None:
    """V and bulk volume relative to the longest plain wait, and kinetic energy, against time.

    ``curves[A]`` = dict(t, volumes, bulk_volumes, kinetic) with arrays [beds, times] of the
    plain wait, ``reference[A]`` implied by its last column; ``marks[A]`` = dict(t, volumes,
    bulk_volumes) of the rule's measurements per bed, drawn at the rule's mean settle time.
    Means over beds with standard errors; the creep of the plain dynamics shows as the
    approach of each curve to 0 %.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.2), constrained_layout=True)
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, max(len(curves), 1)))
    lo, hi = -0.5, 0.5
    for colour, (a, c) in zip(colours, sorted(curves.items())):
        t = np.asarray(c["t"], dtype=float)
        for ax, key in zip(axes[:2], ("volumes", "bulk_volumes")):
            y = np.asarray(c[key], dtype=float)
            ref = np.asarray(c[key + "_reference"], dtype=float)[:, None]
            rel = 100.0 * (y / ref - 1.0)
            n = np.sum(np.isfinite(rel), axis=0)
            keep = (t >= 5.0) & (n >= 2)   # a mean and its error need two beds at that time
            m = np.full(t.shape, np.nan)
            e = np.full(t.shape, np.nan)
            m[keep] = np.nanmean(rel[:, keep], axis=0)
            e[keep] = np.nanstd(rel[:, keep], axis=0, ddof=1) / np.sqrt(n[keep])
            ax.plot(t[keep], m[keep], color=colour, lw=1.5, label=f"A = {a:g}, plain wait")
            ax.fill_between(t[keep], (m - e)[keep], (m + e)[keep], color=colour, alpha=0.25, lw=0)
            mk = marks.get(a)
            if mk is not None and len(mk["t"]) >= 2:
                r = 100.0 * (np.asarray(mk[key], dtype=float) / ref[:, 0] - 1.0)
                ax.errorbar([np.mean(mk["t"])], [np.mean(r)], xerr=[np.std(mk["t"], ddof=1)],
                            yerr=[np.std(r, ddof=1) / math.sqrt(len(r))], fmt="o", color=colour, mec="black",
                            ms=6, capsize=3, label=f"A = {a:g}, {rule} rule")
                lo, hi = min(lo, float(np.mean(r)) - 1.0), max(hi, float(np.mean(r)) + 1.0)
            if keep.any():
                lo = min(lo, float(np.nanmin(m[keep][t[keep] >= 10.0], initial=0.0)) - 0.5)
        k = np.asarray(c["kinetic"], dtype=float)
        axes[2].plot(t, np.nanmean(k, axis=0), color=colour, lw=1.5, label=f"A = {a:g}")
    for ax in axes[:2]:
        ax.axhline(0.0, color="black", lw=0.8)
        ax.axhspan(-100 * RELATIVE_TOLERANCE, 100 * RELATIVE_TOLERANCE, color="grey", alpha=0.15, lw=0,
                   label="±0.3 %")
        ax.set_ylim(max(lo, -5.0), min(hi + 2.0, 10.0))
    axes[0].set_ylabel(r"V / V(longest plain wait) - 1  [%]  (V in $a^3$)")
    axes[1].set_ylabel(r"bulk volume / its longest plain wait - 1  [%]")
    axes[2].set_ylabel(r"kinetic energy per sphere  [$m g a$]")
    axes[2].set_yscale("log")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel(r"time after the tap  [$\sqrt{a/g}$]")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[2].legend(fontsize=7, loc="lower left")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)

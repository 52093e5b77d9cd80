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
        verdict, reason = "passes", f"{said}: within it; KS p = {ks.pvalue:.2g} (critical D {ks_crit:.2f} at n = {n})"
    else:
        verdict = "cannot tell"
        reason = f"{said}: cannot tell" + (f"; about {beds} beds would tell (80 % power)" if beds else "")
    return PairedComparison(n=n, mean_rule=float(rule.mean()), mean_reference=mean_ref, difference=diff,
                            difference_error=err, relative_difference=diff / mean_ref if mean_ref else math.nan,
                            ensemble_sd=sd, tolerance=tol, tolerance_kind=kind, t_quantile=t, detectable=detectable,
                            beds_to_tell=beds, mean_verdict=mean_verdict, ks_statistic=float(ks.statistic),
                            ks_pvalue=float(ks.pvalue), ks_critical=ks_crit, verdict=verdict, reason=reason,
                            ks_shape_pvalue=float(shape.pvalue))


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

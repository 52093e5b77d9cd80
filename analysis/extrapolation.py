"""Extrapolation of a paired series to x -> 0: e.g. soft-sphere volumes against contact time.

A DEM leg run at several contact times t_c on the same prepared beds as a reference engine
gives, per replica r, values y_r(x_k) at x_k = t_c and a reference value e_r. A straight line
in x fitted by least squares has an intercept that is a fixed linear combination of the
y_r(x_k): intercept_r = sum_k w_k y_r(x_k) with w the first row of (X^T X)^-1 X^T. Taking that
combination replica by replica and then the mean and standard error over the replicas keeps
every correlation: between the contact times (the same beds) and with the reference (the
same beds again), which a fit of the per-contact-time means with independent error bars
would ignore. The same holds for the residuals of the fit (a linear combination too), whose
mean over replicas against its error says whether a line describes the series at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from .convergence import mean_se

__all__ = ["PairedExtrapolation", "paired_extrapolation"]



@dataclass(frozen=True)
class PairedExtrapolation:
    """The value at x = 0 of a line through a paired series, and its difference to a reference."""

    x: tuple[float, ...]                  # the series' abscissae (e.g. contact times)
    n: int                                # replicas present at every x (and in the reference)
    value: float                          # intercept of the mean series at x = 0
    value_se: float
    slope: float                          # d<y>/dx
    slope_se: float
    difference: float                     # intercept minus the reference (paired), NaN without one
    difference_se: float
    differences: tuple[float, ...]        # paired mean y(x_k) - reference at each x
    differences_se: tuple[float, ...]
    worst_residual_sigma: float           # largest |mean residual| / its se over the x_k (NaN for 2 points)

    @property
    def line_fits(self) -> bool | None:
        """None with two points (a line always fits), else every residual within the 97.5 %
        Student-t bound (n - 1 degrees of freedom). With three points the residuals are one
        contrast (their three t values are equal): this is then a test of curvature, with
        little power at few replicas; not rejecting it does not show the series straight."""
        if not math.isfinite(self.worst_residual_sigma):
            return None
        return self.worst_residual_sigma <= float(stats.t.ppf(0.975, self.n - 1))


def paired_extrapolation(x, y, reference=None) -> PairedExtrapolation:
    """Fit y = c + s x replica by replica and average: the intercept at x = 0 with its error.

    ``x``: the k >= 2 distinct abscissae; ``y[k, r]``: replica r's value at x_k (NaN when
    missing); ``reference[r]``: the reference engine's value of the same replica (optional).
    Only replicas finite at every x (and in the reference) enter; at least two are needed.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 1 or len(x) < 2:
        raise ValueError(f"an extrapolation needs at least two abscissae, got {x.tolist()}")
    if len(np.unique(x)) != len(x):
        raise ValueError(f"the abscissae must be distinct, got {x.tolist()}")
    if y.ndim != 2 or y.shape[0] != len(x):
        raise ValueError(f"y must be [len(x) = {len(x)}, replicas], got shape {y.shape}")
    ok = np.all(np.isfinite(y), axis=0)
    ref = None
    if reference is not None:
        ref = np.asarray(reference, dtype=np.float64)
        if ref.shape != (y.shape[1],):
            raise ValueError(f"reference must have one value per replica ({y.shape[1]}), got shape {ref.shape}")
        ok &= np.isfinite(ref)
    n = int(ok.sum())
    if n < 2:
        raise ValueError(f"an extrapolation with errors needs at least two replicas complete at every x, got {n}")
    y = y[:, ok]
    design = np.column_stack([np.ones_like(x), x])
    weights = np.linalg.pinv(design)              # rows: intercept and slope as combinations of y
    intercepts = weights[0] @ y
    slopes = weights[1] @ y
    residuals = y - design @ np.vstack([intercepts, slopes])   # [k, r]
    value, value_se, _ = mean_se(intercepts)
    slope, slope_se, _ = mean_se(slopes)
    worst = math.nan
    if len(x) > 2:
        sig = []
        for row in residuals:
            m, s, _ = mean_se(row)
            sig.append(abs(m) / s if s > 0 else (0.0 if m == 0 else math.inf))
        worst = float(max(sig))
    if ref is None:
        diff = diff_se = math.nan
        diffs = diffs_se = tuple(math.nan for _ in x)
    else:
        r = ref[ok]
        diff, diff_se, _ = mean_se(intercepts - r)
        per = [mean_se(row - r) for row in y]
        diffs = tuple(p[0] for p in per)
        diffs_se = tuple(p[1] for p in per)
    return PairedExtrapolation(x=tuple(float(v) for v in x), n=n, value=value, value_se=value_se,
                               slope=slope, slope_se=slope_se, difference=diff, difference_se=diff_se,
                               differences=diffs, differences_se=diffs_se, worst_residual_sigma=worst)

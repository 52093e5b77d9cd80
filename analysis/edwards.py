"""Edwards' canonical assumption by overlapping histograms (Bennett 1976; McNamara et al. 2009).

If rho_A(V) = g(V) exp(-V / X_A) / Z_A (Edwards' canonical ensemble with
compactivity X_A and density of states g), then

    ln(rho_A1(V) / rho_A2(V)) = (1/X_A2 - 1/X_A1) V + const,

linear in V, whatever g is. So the slope of the log ratio is the difference of
inverse compactivities ``1/X_A2 - 1/X_A1``.

Method (:class:`EdwardsTest`):

* both samples are binned on common edges (default ``bins="fd"``: numpy's
  Freedman-Diaconis rule on the pooled samples, at most 400 bins);
* bins with at least ``min_count`` counts in **both** histograms form the
  overlap; y = ln((c1/n1)/(c2/n2)) there with the counting (Poisson) error
  sigma_y = sqrt(1/c1 + 1/c2);
* weighted least squares y = a + b V over the overlap gives the slope b and its
  error; chi2 / dof and its p-value measure the goodness of fit;
* a weighted quadratic fit gives the curvature coefficient, its t statistic and
  the F test of quadratic against linear;
* verdict: **linear** (compatible with Edwards) if the linear fit's chi2
  p-value >= ``alpha`` and the F test p-value >= ``alpha``; otherwise
  **nonlinear** (incompatible);
* tails: the pulls (y - fit)/sigma in the lowest and highest ``tail_fraction``
  of the overlap bins; a tail "fails" if its mean pull times sqrt(bins) exceeds
  3 in magnitude, and the report says whether the ratio lies above the line
  (saturates) or below it (drops);
* the crossover region (the paper's local fit): bins where both densities are
  at least ``crossover_fraction`` of their own peak; a local linear fit there is
  reported beside the global one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from analysis.arrays import checked

#: Upper limit on the number of bins an automatic rule (``bins="fd"`` etc.) may choose.
MAX_AUTO_BINS = 400

__all__ = ["EdwardsTest", "EdwardsResults", "LinearFit", "weighted_polyfit", "log_ratio"]


@dataclass
class LinearFit:
    coef: np.ndarray        # highest power first (np.polyfit order)
    cov: np.ndarray
    chi2: float
    dof: int
    p_value: float          # P(chi2' >= chi2) under the model

    @property
    def slope(self) -> float:
        return float(self.coef[-2])

    @property
    def slope_err(self) -> float:
        return float(np.sqrt(self.cov[-2, -2]))


def weighted_polyfit(x, y, sigma, degree: int) -> LinearFit:
    """Weighted least-squares polynomial with covariance from the stated sigmas (not rescaled)."""
    x, y, s = (np.asarray(a, dtype=np.float64) for a in (x, y, sigma))
    m = x.size
    if m < degree + 1:
        raise ValueError(f"a degree-{degree} fit needs at least {degree + 1} points, got {m}")
    x0 = x.mean()
    A = np.vander(x - x0, degree + 1) / s[:, None]
    coef_c, *_ = np.linalg.lstsq(A, y / s, rcond=None)
    cov_c = np.linalg.inv(A.T @ A)
    resid = (y - np.vander(x - x0, degree + 1) @ coef_c) / s
    chi2 = float(resid @ resid)
    dof = m - degree - 1
    p = float(stats.chi2.sf(chi2, dof)) if dof > 0 else float("nan")
    # back to powers of x (not x - x0): p(x) = sum c_k (x - x0)^k
    P = np.zeros((degree + 1, degree + 1))  # maps centred coefs (high first) to raw coefs
    for i, k in enumerate(range(degree, -1, -1)):
        poly = np.poly1d([1.0, -x0]) ** k
        P[:, i] = np.concatenate([np.zeros(degree + 1 - len(poly.coeffs)), poly.coeffs])
    coef = P @ coef_c
    cov = P @ cov_c @ P.T
    return LinearFit(coef=coef, cov=cov, chi2=chi2, dof=dof, p_value=p)


def log_ratio(v1, v2, *, bins="fd", range=None, min_count: int = 20):
    """Common-bin histograms and ln(rho1/rho2) with counting errors.

    Returns dict: edges, centres, counts1, counts2, mask (overlap bins), y, sigma
    (y and sigma are NaN outside the overlap).
    """
    pooled = np.concatenate([v1, v2])
    edges = np.histogram_bin_edges(pooled, bins=bins, range=range)
    if isinstance(bins, str) and edges.size - 1 > MAX_AUTO_BINS:  # e.g. fd on nearly discrete data
        edges = np.histogram_bin_edges(pooled, bins=MAX_AUTO_BINS, range=range)
    c1 = np.histogram(v1, edges)[0].astype(np.float64)
    c2 = np.histogram(v2, edges)[0].astype(np.float64)
    n1, n2 = c1.sum(), c2.sum()
    mask = (c1 >= min_count) & (c2 >= min_count)
    y = np.full(c1.shape, np.nan)
    sig = np.full(c1.shape, np.nan)
    y[mask] = np.log((c1[mask] / n1) / (c2[mask] / n2))
    sig[mask] = np.sqrt(1.0 / c1[mask] + 1.0 / c2[mask])
    centres = 0.5 * (edges[1:] + edges[:-1])
    return dict(edges=edges, centres=centres, counts1=c1, counts2=c2, n1=int(n1), n2=int(n2),
                mask=mask, y=y, sigma=sig)


@dataclass
class EdwardsResults:
    amplitudes: tuple
    edges: np.ndarray = field(repr=False)
    centres: np.ndarray = field(repr=False)
    counts1: np.ndarray = field(repr=False)
    counts2: np.ndarray = field(repr=False)
    mask: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    sigma: np.ndarray = field(repr=False)
    overlap: tuple            # (V_low, V_high) of the overlap bins
    n_bins: int
    linear: LinearFit
    quadratic: LinearFit
    curvature_t: float
    f_stat: float
    f_p_value: float
    crossover: tuple | None   # (V_low, V_high) of the crossover region
    local: LinearFit | None   # linear fit in the crossover region
    tails: dict
    verdict: str
    criterion: str

    @property
    def slope(self) -> float:
        return self.linear.slope

    @property
    def slope_err(self) -> float:
        return self.linear.slope_err

    def summary(self) -> dict:
        return {
            "amplitudes": list(self.amplitudes), "verdict": self.verdict, "criterion": self.criterion,
            "slope": self.slope, "slope_err": self.slope_err,
            "inverse_compactivity_difference": self.slope,
            "overlap": list(self.overlap), "n_bins": self.n_bins,
            "chi2": self.linear.chi2, "dof": self.linear.dof, "chi2_p_value": self.linear.p_value,
            "curvature": float(self.quadratic.coef[0]), "curvature_t": self.curvature_t,
            "f_stat": self.f_stat, "f_p_value": self.f_p_value,
            "crossover": list(self.crossover) if self.crossover else None,
            "local_slope": self.local.slope if self.local else None,
            "local_slope_err": self.local.slope_err if self.local else None,
            "tails": self.tails,
        }


class EdwardsTest:
    """Overlapping-histogram test of Edwards' assumption for two invariant samples.

    ``v1`` is the sample at amplitude A1, ``v2`` at A2; y = ln(rho_A1 / rho_A2).
    """

    def __init__(self, v1, v2, *, amplitudes=(None, None), bins="fd", range=None, min_count: int = 20,
                 alpha: float = 0.01, tail_fraction: float = 0.25, crossover_fraction: float = 0.1):
        self.v1, self.v2 = v1, v2
        self.amplitudes = tuple(amplitudes)
        self.bins = bins
        self.range = range
        self.min_count = int(min_count)
        self.alpha = float(alpha)
        self.tail_fraction = float(tail_fraction)
        self.crossover_fraction = float(crossover_fraction)
        self.results: EdwardsResults | None = None

    def _sample(self, v, which) -> np.ndarray:
        label = f"sample {which}" + (f" (A={self.amplitudes[which - 1]!r})" if self.amplitudes[which - 1] is not None else "")
        return checked(v, name=f"Edwards test: {label}", ndim=1, what="a non-empty 1-d array", index="index")[0]

    def run(self) -> "EdwardsTest":
        v1, v2 = self._sample(self.v1, 1), self._sample(self.v2, 2)
        h = log_ratio(v1, v2, bins=self.bins, range=self.range, min_count=self.min_count)
        mask = h["mask"]
        m = int(mask.sum())
        if m < 4:
            raise ValueError(
                f"Edwards test {self.amplitudes}: only {m} bins have >= {self.min_count} counts in both "
                f"histograms (need 4; samples n1={v1.size}, n2={v2.size}): too few samples or too little "
                f"overlap")
        x, y, s = h["centres"][mask], h["y"][mask], h["sigma"][mask]
        lin = weighted_polyfit(x, y, s, 1)
        quad = weighted_polyfit(x, y, s, 2)
        curv_t = float(quad.coef[0] / np.sqrt(quad.cov[0, 0]))
        if quad.dof > 0:
            f = (lin.chi2 - quad.chi2) / (quad.chi2 / quad.dof)
            f_p = float(stats.f.sf(f, 1, quad.dof))
        else:
            f, f_p = float("nan"), float("nan")
        pulls = (y - np.polyval(lin.coef, x)) / s
        nt = max(2, int(round(self.tail_fraction * m)))
        tails = {}
        for name, sel in (("low_volume", slice(0, nt)), ("high_volume", slice(m - nt, m))):
            p = pulls[sel]
            z = float(p.mean() * np.sqrt(p.size))
            tails[name] = {
                "range": [float(x[sel][0]), float(x[sel][-1])], "bins": int(p.size),
                "mean_pull": float(p.mean()), "z": z, "fails": bool(abs(z) > 3.0),
                "direction": "above the line" if z > 0 else "below the line",
            }
        # crossover region: both densities >= fraction of their own peak
        d1 = h["counts1"] / h["counts1"].max()
        d2 = h["counts2"] / h["counts2"].max()
        cross = mask & (d1 >= self.crossover_fraction) & (d2 >= self.crossover_fraction)
        local, cross_rng = None, None
        if cross.sum() >= 3:
            idx = np.flatnonzero(cross)
            cross_rng = (float(h["centres"][idx[0]]), float(h["centres"][idx[-1]]))
            local = weighted_polyfit(h["centres"][cross], h["y"][cross], h["sigma"][cross], 1)
        linear_ok = lin.p_value >= self.alpha and (np.isnan(f_p) or f_p >= self.alpha)
        verdict = "linear" if linear_ok else "nonlinear"
        criterion = (f"linear (compatible with Edwards) if the weighted linear fit's chi2 p-value >= "
                     f"{self.alpha} and the F test of a quadratic term has p >= {self.alpha}, over the "
                     f"{m} bins with >= {self.min_count} counts in both histograms; else nonlinear")
        self.results = EdwardsResults(
            amplitudes=self.amplitudes, edges=h["edges"], centres=h["centres"], counts1=h["counts1"],
            counts2=h["counts2"], mask=mask, y=h["y"], sigma=h["sigma"],
            overlap=(float(x[0]), float(x[-1])), n_bins=m, linear=lin, quadratic=quad,
            curvature_t=curv_t, f_stat=float(f), f_p_value=f_p, crossover=cross_rng, local=local,
            tails=tails, verdict=verdict, criterion=criterion,
        )
        return self

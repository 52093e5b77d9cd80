"""Two-sample Kolmogorov-Smirnov tools: distances and critical values.

``D[rho1, rho2] = sup_V |F1(V) - F2(V)|`` (paper Eq. 1) on raw samples (the
default; identical to ``scipy.stats.ks_2samp``'s statistic, ties included) or
on binned histograms, and the critical value (paper Eq. 2)

    eps*(n1, n2, alpha) = c(alpha) * sqrt((n1 + n2) / (n1 n2))

with the paper's tabulated c(0.01) = 1.63 (Smirnov 1948) as the default and the
other determinations of c(alpha) beside it (see :func:`c_alpha`).

Many pairs of large samples (the convergence matrix: 300 taps x 25 lags x 50000
replicas) go through :func:`ks_distances_sorted`, which is exact but touches
only a few of the samples of each pair: a common grid bounds |F1 - F2| in every
grid cell, and the exact step functions are evaluated only in cells whose bound
can beat the best value already found.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats

from analysis.arrays import as_sample

__all__ = [
    "PAPER_C",
    "SMIRNOV_TABLE",
    "NO_POWER_EPS",
    "POWER",
    "c_alpha",
    "detectable_distance",
    "eps_star",
    "ks_has_power",
    "shift_of_distance",
    "ks_distance",
    "ks_distance_sorted",
    "ks_distance_binned",
    "ks_distances_sorted",
    "sorted_samples",
]

#: The paper's coefficient at 99 % confidence (Eq. 2).
PAPER_C = 1.63
#: The classical table of c(alpha) for the two-sample test (Smirnov 1948; Numerical Recipes).
SMIRNOV_TABLE = {0.10: 1.22, 0.05: 1.36, 0.025: 1.48, 0.01: 1.63, 0.005: 1.73, 0.001: 1.95}


def _check_alpha(alpha: float) -> float:
    alpha = float(alpha)
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    return alpha


def c_alpha(alpha: float = 0.01, method: str = "paper") -> float:
    """The coefficient c(alpha) of eps* = c(alpha) sqrt((n1+n2)/(n1 n2)).

    method:
      ``"paper"``       the classical table (1.63 at alpha = 0.01, as in the paper);
                        only the tabulated alphas {0.1, 0.05, 0.025, 0.01, 0.005, 0.001}.
      ``"asymptotic"``  sqrt(-ln(alpha/2) / 2), the leading term of Kolmogorov's
                        limit distribution (1.6276 at alpha = 0.01).
      ``"kolmogorov"``  the exact quantile of Kolmogorov's limit distribution,
                        ``scipy.stats.kstwobign.isf(alpha)`` (1.6276 at 0.01).
    Finite-sample critical values depend on (n1, n2): see :func:`eps_star` with
    ``method="exact"``.
    """
    alpha = _check_alpha(alpha)
    if method == "paper":
        for a, c in SMIRNOV_TABLE.items():
            if math.isclose(a, alpha, rel_tol=1e-9):
                return c
        raise ValueError(
            f"the paper's table has no c(alpha) for alpha={alpha}; tabulated: "
            f"{sorted(SMIRNOV_TABLE)} (use method='asymptotic' or 'kolmogorov')"
        )
    if method == "asymptotic":
        return math.sqrt(-math.log(alpha / 2.0) / 2.0)
    if method == "kolmogorov":
        return float(stats.kstwobign.isf(alpha))
    raise ValueError(f"unknown c(alpha) method {method!r} (paper | asymptotic | kolmogorov | exact)")


def _exact_critical(n1: int, n2: int, alpha: float) -> float | None:
    """Smallest attainable D with exact two-sample P(D' >= D) <= alpha (small samples).

    Uses scipy's exact two-sample distribution (the one ``ks_2samp(method='exact')``
    uses). Returns None when it is not available or the samples are too large, and inf when
    no D <= 1 reaches the level (tiny samples: n1 = n2 = 2 has P(D = 1) = 1/3).
    """
    try:
        from scipy.stats._stats_py import _attempt_exact_2kssamp
    except ImportError:  # private helper moved: fall back to the finite-n formula
        return None
    if n1 * n2 > 4_000_000:
        return None
    g = math.gcd(n1, n2)
    lcm = n1 // g * n2
    ok, _, p_one = _attempt_exact_2kssamp(n1, n2, g, 1.0, "two-sided")
    if not ok:
        return None
    if p_one > alpha:  # not even disjoint samples (D = 1) are significant: the test cannot reject
        return math.inf
    lo, hi = 1, lcm  # D = j / lcm; find the smallest j with p(j) <= alpha
    while lo < hi:
        mid = (lo + hi) // 2
        ok, _, p = _attempt_exact_2kssamp(n1, n2, g, mid / lcm, "two-sided")
        if not ok:
            return None
        if p <= alpha:
            hi = mid
        else:
            lo = mid + 1
    return lo / lcm


def eps_star(n1, n2, alpha: float = 0.01, method: str = "paper"):
    """Critical KS distance eps*(n1, n2, alpha) (paper Eq. 2); arrays broadcast.

    ``method`` as in :func:`c_alpha`, or ``"exact"``: the finite-sample critical
    value — scipy's exact two-sample distribution where n1 n2 <= 4e6, otherwise
    ``scipy.stats.kstwo.isf(alpha, round(n1 n2 / (n1 + n2)))`` (the distribution
    ``ks_2samp`` uses for its p-value at large n). ``"exact"`` is scalar only.
    eps*(45000, 45000) = 0.01087 (the paper's 0.0109); eps*(50000, 50000) = 0.01031.
    ``"exact"`` is inf when no distance reaches the level (e.g. n1 = n2 = 4 at alpha = 0.01:
    P(D = 1) = 2/70).
    """
    if method == "exact":
        a = _check_alpha(alpha)
        n1i, n2i = int(n1), int(n2)
        if n1i < 1 or n2i < 1:
            raise ValueError(f"sample sizes must be >= 1, got n1={n1}, n2={n2}")
        d = _exact_critical(n1i, n2i, a)
        if d is None:
            en = n1i * n2i / (n1i + n2i)
            d = float(stats.kstwo.isf(a, int(round(en))))
        return d
    c = c_alpha(alpha, method)
    n1 = np.asarray(n1, dtype=np.float64)
    n2 = np.asarray(n2, dtype=np.float64)
    if np.any(n1 < 1) or np.any(n2 < 1):
        raise ValueError(f"sample sizes must be >= 1, got n1={n1}, n2={n2}")
    out = c * np.sqrt((n1 + n2) / (n1 * n2))
    return float(out) if out.ndim == 0 else out


#: Power at which detectable distances are quoted (:func:`detectable_distance`).
POWER = 0.80
#: A KS test whose critical distance eps* exceeds this has no power to call two samples
#: compatible (``"no power"``, not ``"holds"``): at D = eps* the test rejects only about half
#: the time, so with eps* > 0.5 it passes, half the time or more, two distributions whose CDFs
#: differ by half the probability (two normals 1.35 sd apart: 2 Phi(1.35/2) - 1 = 0.5).
NO_POWER_EPS = 0.5


def detectable_distance(n1, n2, alpha: float = 0.01, method: str = "paper", power: float = POWER):
    """Smallest true KS distance the two-sample test detects with probability >= ``power``.

    A lower bound of the power that holds for *every* pair of distributions (Massey 1951):
    where the true CDFs differ by delta, at x0, the sample D is at least
    |F1_n(x0) - F2_n(x0)|, whose mean is delta and whose variance is
    p1 (1 - p1) / n1 + p2 (1 - p2) / n2 <= (1/n1 + 1/n2) / 4. In the normal approximation
    P(D > eps*) >= Phi((delta - eps*) / sigma), so the test detects every delta >= ::

        eps*(n1, n2, alpha) + z_power * sqrt(1/n1 + 1/n2) / 2

    with probability >= ``power`` (z_0.8 = 0.8416). It is nearly attained when the two
    distributions differ at one point only (simulated: 80-84 % at this distance for n1 = 14 ..
    100, n2 = 64 .. 10000); against a smooth alternative (a shift) the power at this distance
    is higher (~97 %). Arrays broadcast (``method="exact"``: scalars only, as :func:`eps_star`).
    """
    power = float(power)
    if not 0.5 <= power < 1.0:
        raise ValueError(f"power must be in [0.5, 1), got {power}")
    eps = eps_star(n1, n2, alpha, method)
    z = float(stats.norm.ppf(power))
    out = eps + z * 0.5 * np.sqrt(1.0 / np.asarray(n1, dtype=np.float64) + 1.0 / np.asarray(n2, dtype=np.float64))
    return float(out) if np.ndim(out) == 0 else out


def shift_of_distance(d):
    """The location shift, in standard deviations, of two equal-width normals at KS distance d.

    D = 2 Phi(s/2) - 1, so s = 2 Phi^-1((1 + d) / 2); inf for d >= 1. A reading aid for a
    KS distance (0.383 is a one-sd offset, 0.5 is 1.35 sd).
    """
    d = np.asarray(d, dtype=np.float64)
    out = np.where(d >= 1.0, np.inf, 2.0 * stats.norm.ppf((1.0 + np.minimum(d, 1.0)) / 2.0))
    return float(out) if out.ndim == 0 else out


def ks_has_power(eps: float, limit: float = NO_POWER_EPS) -> bool:
    """False when the critical distance ``eps`` is above ``limit`` (see :data:`NO_POWER_EPS`)."""
    return bool(eps <= limit)


def sorted_samples(x, name: str = "sample") -> np.ndarray:
    """The validated, sorted float64 copy of a 1-d sample."""
    return np.sort(as_sample(x, name))


def ks_distance_sorted(a: np.ndarray, b: np.ndarray) -> float:
    """D between two *sorted* finite samples (no validation)."""
    na, nb = a.shape[0], b.shape[0]
    # F_a - F_b rises at a's points and falls at b's points, so its max is taken at
    # a's points and its min at b's points (right-continuous values; ties included).
    up = np.searchsorted(a, a, side="right") / na - np.searchsorted(b, a, side="right") / nb
    down = np.searchsorted(b, b, side="right") / nb - np.searchsorted(a, b, side="right") / na
    return float(max(up.max(), down.max(), 0.0))


def ks_distance(x, y) -> float:
    """Two-sample KS distance sup |F_x - F_y| on raw samples (= ks_2samp's statistic)."""
    return ks_distance_sorted(sorted_samples(x, "first sample"), sorted_samples(y, "second sample"))


def ks_distance_binned(counts1, counts2) -> float:
    """KS distance between two histograms on the same bins (counts or densities x widths).

    The CDFs are evaluated at the bin edges only, so this is a lower bound of the
    raw-sample D, equal to it when the bins resolve every sample.
    """
    c1 = np.asarray(counts1, dtype=np.float64)
    c2 = np.asarray(counts2, dtype=np.float64)
    if c1.ndim != 1 or c1.shape != c2.shape:
        raise ValueError(f"histograms must be 1-d on the same bins, got shapes {c1.shape} and {c2.shape}")
    for name, c in (("first", c1), ("second", c2)):
        if c.size == 0 or not np.all(np.isfinite(c)) or (c < 0).any() or c.sum() <= 0:
            raise ValueError(f"{name} histogram must be non-empty, finite, non-negative with positive total")
    return float(np.abs(np.cumsum(c1) / c1.sum() - np.cumsum(c2) / c2.sum()).max())


def ks_distances_sorted(samples: Sequence[np.ndarray], pairs, *, grid_size: int = 16384) -> np.ndarray:
    """Exact KS distances D[samples[i], samples[j]] for many (i, j) pairs.

    ``samples`` are sorted, finite 1-d float64 arrays (see :func:`sorted_samples`);
    ``pairs`` an int array [m, 2]. Equal to :func:`ks_distance_sorted` pair by
    pair (same float operations), but with cost ~ grid_size per pair plus the
    samples in the few grid cells where the supremum may lie.

    Method: on a common grid of edges e (quantiles of the pooled samples),
    G_s(e) = #{x in s : x <= e} gives |F_i - F_j| exactly at the edges (a lower
    bound L of D) and, inside each cell (e_b, e_b+1], the bound
    max(G_i(e_b+1)/n_i - G_j(e_b)/n_j, G_j(e_b+1)/n_j - G_i(e_b)/n_i).
    Only cells whose bound exceeds L can hold a larger value; the step functions
    are evaluated exactly at the samples of those cells.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    m = len(samples)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= m):
        raise ValueError(f"pair indices out of range [0, {m})")
    if pairs.shape[0] == 0:
        return np.zeros(0)
    sizes = np.array([s.shape[0] for s in samples], dtype=np.int64)
    if (sizes == 0).any():
        raise ValueError(f"sample {int(np.argmax(sizes == 0))} is empty")
    # Common grid: quantiles of a pooled subsample (equal-mass cells for typical samples).
    # (no finer than the samples: cells then hold ~1 sample each already)
    grid_size = int(max(4, min(grid_size, np.median(sizes))))
    take = max(1, int(np.ceil(grid_size * 8 / max(1, m))))
    pool = np.sort(np.concatenate([s[:: max(1, s.shape[0] // take)] for s in samples]))
    pick = np.round(np.linspace(0, pool.size - 1, grid_size + 1)[1:-1]).astype(np.int64)
    edges = np.unique(pool[pick])
    # G[s, e]: counts <= edge, with sentinels for -inf (0) and +inf (n).
    G = np.empty((m, edges.size + 2), dtype=np.int64)
    G[:, 0] = 0
    for k, s in enumerate(samples):
        G[k, 1:-1] = np.searchsorted(s, edges, side="right")
        G[k, -1] = s.shape[0]
    F = G / sizes[:, None].astype(np.float64)  # exact CDF values at the edges
    out = np.empty(pairs.shape[0])
    block = max(1, (1 << 20) // F.shape[1])  # pairs per vectorised block (~8 MB temporaries)
    for s0 in range(0, pairs.shape[0], block):
        blk = pairs[s0:s0 + block]
        fa, fb = F[blk[:, 0]], F[blk[:, 1]]
        lower = np.abs(fa - fb).max(axis=1)
        bound = np.maximum(fa[:, 1:] - fb[:, :-1], fb[:, 1:] - fa[:, :-1])
        rows, cells = np.nonzero(bound > lower[:, None])
        out[s0:s0 + blk.shape[0]] = lower
        if rows.size == 0:
            continue
        splits = np.flatnonzero(np.diff(rows)) + 1
        for r, cs in zip(rows[np.r_[0, splits]], np.split(cells, splits)):
            i, j = blk[r]
            out[s0 + r] = max(lower[r], _cells_sup(samples[i], samples[j], G[i], G[j], cs))
    return out


def _gather(starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """Concatenated aranges [starts[c], stops[c]) (vectorised)."""
    lengths = stops - starts
    keep = lengths > 0
    starts, lengths = starts[keep], lengths[keep]
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.repeat(starts - np.concatenate(([0], np.cumsum(lengths)[:-1])), lengths)
    return offsets + np.arange(total)


def _cells_sup(a, b, gi, gj, cells) -> float:
    """max |F_a - F_b| over the samples of a and b lying in the given grid cells."""
    na, nb = a.shape[0], b.shape[0]
    best = 0.0
    ia = _gather(gi[cells], gi[cells + 1])
    if ia.size:
        xa = a[ia]
        up = np.searchsorted(a, xa, side="right") / na - np.searchsorted(b, xa, side="right") / nb
        best = max(best, float(up.max()))
    ib = _gather(gj[cells], gj[cells + 1])
    if ib.size:
        xb = b[ib]
        down = np.searchsorted(b, xb, side="right") / nb - np.searchsorted(a, xb, side="right") / na
        best = max(best, float(down.max()))
    return best

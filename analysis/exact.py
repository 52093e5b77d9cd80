"""Exact p-values for statistics of a few points (rank correlations over a handful of amplitudes).

``scipy.stats.spearmanr`` gives the p-value of a t approximation: p = 0 for rho = 1 at any n,
where with 3 points one ordering in 3 agrees by chance (exact two-sided p = 1/3). Here the
null distribution is the permutation distribution of the ranks, enumerated exhaustively for
n <= ``MAX_EXHAUSTIVE`` (8! = 40320 orderings), else sampled (seeded numpy Generator).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

__all__ = ["MAX_EXHAUSTIVE", "SpearmanResult", "spearman_exact"]

#: Largest n whose n! orderings are enumerated (8! = 40320).
MAX_EXHAUSTIVE = 8
#: Orderings sampled for larger n (the p-value's Monte Carlo error is then <= 0.0016).
N_RANDOM = 100_000
SEED = 20120601
_TOL = 1e-12  # rho values are ratios of small integers: equal ones within rounding count as equal


@dataclass
class SpearmanResult:
    rho: float
    pvalue: float           # P(|rho'| >= |rho|) under the permutation null (two-sided)
    n: int
    method: str             # "exact (n! orderings)" or "permutation (N random orderings, seed S)"
    min_pvalue: float       # the smallest p-value any data of this n (and ties) can reach

    def to_dict(self) -> dict:
        return asdict(self)


def _rank_corr(rx: np.ndarray, ry: np.ndarray) -> np.ndarray:
    """Pearson correlation of rx with each row of ry (ranks)."""
    a = rx - rx.mean()
    b = ry - ry.mean(axis=-1, keepdims=True)
    den = math.sqrt(float((a * a).sum())) * np.sqrt((b * b).sum(axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return (b @ a) / den


def spearman_exact(x, y, *, max_exhaustive: int = MAX_EXHAUSTIVE, n_random: int = N_RANDOM,
                   seed: int = SEED) -> SpearmanResult:
    """Spearman's rho with its permutation p-value (two-sided: P(|rho'| >= |rho|)).

    Ties get average ranks (as in ``scipy.stats.spearmanr``) and the null keeps them (the
    permutations are of the tied ranks). Undefined (NaN) rho — a constant series — has
    p = NaN. ``min_pvalue`` says what the test can reach at all: with n = 3 it is 1/3, with
    n = 4 1/12, n = 5 1/60: at alpha = 0.01 no trend of five points or fewer is significant.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"x and y must be 1-d of one length, got {x.shape} and {y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("x and y must be finite")
    n = x.size
    if n < 2:
        raise ValueError(f"a rank correlation needs at least 2 points, got {n}")
    rx, ry = stats.rankdata(x), stats.rankdata(y)
    rho = round(float(_rank_corr(rx, ry[None, :])[0]), 12)  # a ratio of small integers: 1, not 0.9999999999999998
    if n <= max_exhaustive:
        perms = np.array(list(itertools.permutations(range(n))), dtype=np.int64)
        method = f"exact ({perms.shape[0]} orderings)"
        null = _rank_corr(rx, ry[perms])
        extra = 0
    else:
        rng = np.random.default_rng(seed)
        perms = rng.permuted(np.tile(np.arange(n), (int(n_random), 1)), axis=1)
        method = f"permutation ({int(n_random)} random orderings, seed {seed})"
        null = _rank_corr(rx, ry[perms])
        extra = 1  # the observed ordering itself (p >= 1 / (N + 1))
    if not math.isfinite(rho):
        return SpearmanResult(rho=rho, pvalue=math.nan, n=n, method=method, min_pvalue=math.nan)
    a = np.abs(null)
    p = (float(np.count_nonzero(a >= abs(rho) - _TOL)) + extra) / (a.size + extra)
    top = float(np.nanmax(a))
    pmin = (float(np.count_nonzero(a >= top - _TOL)) + extra) / (a.size + extra)
    if n > max_exhaustive:  # the extremes are not sampled reliably: state them exactly
        pmin = 2.0 / math.factorial(n) if len(set(x)) == n and len(set(y)) == n else pmin
    return SpearmanResult(rho=rho, pvalue=min(1.0, p), n=n, method=method, min_pvalue=pmin)

"""Exact small-n p-values (analysis.exact): Spearman's rho over a handful of amplitudes."""

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from analysis.exact import spearman_exact


def _spearman_stat(x, y, axis=-1):
    """Spearman's rho along ``axis`` (vectorised for scipy.stats.permutation_test)."""
    rx, ry = stats.rankdata(x, axis=axis), stats.rankdata(y, axis=axis)
    rx = rx - rx.mean(axis=axis, keepdims=True)
    ry = ry - ry.mean(axis=axis, keepdims=True)
    return (rx * ry).sum(axis=axis) / np.sqrt((rx * rx).sum(axis=axis) * (ry * ry).sum(axis=axis))


@pytest.mark.parametrize("x, y, rho, p", [
    ([1, 2, 3], [4, 5, 6], 1.0, 2 / 6),             # the orderings 123 and 321 reach |rho| = 1
    ([1, 2, 3, 4], [1, 2, 3, 4], 1.0, 2 / 24),
    ([1, 2, 3, 4], [1, 3, 2, 4], 0.8, 8 / 24),      # |rho| >= 0.8: 1 + 3 orderings, and their mirrors
    ([1, 2, 3, 4, 5], [5, 4, 3, 2, 1], -1.0, 2 / 120),
])
def test_hand_enumerated_values(x, y, rho, p):
    r = spearman_exact(x, y)
    assert r.rho == rho and r.pvalue == pytest.approx(p, rel=1e-12)
    assert r.min_pvalue == pytest.approx(2 / math.factorial(len(x)), rel=1e-12)
    assert r.method.startswith("exact") and stats.spearmanr(x, y).pvalue < p  # the t test understates it


def test_equals_scipy_exhaustive_permutation_test_on_untied_data():
    rng = np.random.default_rng(1)
    for n in range(3, 9):
        for _ in range(3):
            x, y = rng.normal(size=n), rng.normal(size=n)
            # permuting x alone spans the n! pairings (permuting both would enumerate n!^2)
            def rho(xs, axis=-1, y=y):
                return _spearman_stat(xs, np.broadcast_to(y, xs.shape), axis)

            ref = stats.permutation_test((x,), rho, permutation_type="pairings", n_resamples=np.inf,
                                         alternative="two-sided", vectorized=True)
            r = spearman_exact(x, y)
            assert r.rho == pytest.approx(ref.statistic, abs=1e-12)
            assert r.pvalue == pytest.approx(ref.pvalue, rel=1e-9), (n, x, y)


def test_ties_keep_their_ranks_under_the_null():
    x, y = [1.0, 2.0, 2.0, 3.0, 4.0, 5.0], [2.0, 1.0, 3.0, 3.0, 5.0, 4.0]
    rx, ry = stats.rankdata(x), stats.rankdata(y)
    obs = abs(stats.pearsonr(rx, ry).statistic)
    null = [abs(stats.pearsonr(rx, ry[list(p)]).statistic) for p in itertools.permutations(range(6))]
    r = spearman_exact(x, y)
    assert r.rho == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-12)
    assert r.pvalue == pytest.approx(np.mean(np.array(null) >= obs - 1e-12), rel=1e-12)


def test_large_n_is_sampled_close_to_the_exact_value():
    rng = np.random.default_rng(2)
    x = np.arange(9.0)
    y = x + rng.normal(0, 4, 9)
    exact = spearman_exact(x, y, max_exhaustive=9)  # 9! = 362880 orderings
    sampled = spearman_exact(x, y)
    assert exact.method.startswith("exact") and sampled.method.startswith("permutation")
    # Monte Carlo error of 100000 orderings: sd sqrt(p (1 - p) / 1e5) <= 0.0016; 4 sd
    assert abs(sampled.pvalue - exact.pvalue) < 4 * math.sqrt(exact.pvalue * (1 - exact.pvalue) / 1e5) + 1e-5
    assert spearman_exact(x, y).pvalue == sampled.pvalue  # seeded


def test_bad_input_and_constant_series():
    with pytest.raises(ValueError, match="one length"):
        spearman_exact([1, 2, 3], [1, 2])
    with pytest.raises(ValueError, match="at least 2"):
        spearman_exact([1], [1])
    r = spearman_exact([1, 2, 3], [5, 5, 5])
    assert math.isnan(r.rho) and math.isnan(r.pvalue)

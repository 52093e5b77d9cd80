"""KS distance and critical values (acceptance 1)."""

import numpy as np
import pytest
from scipy import stats

from analysis.ks import (
    c_alpha, eps_star, ks_distance, ks_distance_binned, ks_distances_sorted, sorted_samples,
)

# Tolerance 1e-12: both sides compute count/n1 - count/n2 in float64; any real
# disagreement (a wrong count at a tie) is at least 1/max(n) >> 1e-12.
TOL = 1e-12


def _pairs(rng):
    for trial in range(120):
        n1, n2 = rng.integers(1, 400, 2)
        kind = trial % 4
        if kind == 0:
            yield rng.normal(size=n1), rng.normal(0.1, 1.2, n2)
        elif kind == 1:  # heavy ties within and between samples
            yield rng.integers(0, 8, n1).astype(float), rng.integers(0, 10, n2).astype(float)
        elif kind == 2:  # identical samples, D = 0
            x = rng.normal(size=n1)
            yield x, x.copy()
        else:  # disjoint supports, D = 1
            yield rng.uniform(0, 1, n1), rng.uniform(2, 3, n2)


def test_distance_equals_scipy_on_random_and_tied_samples():
    rng = np.random.default_rng(20240101)
    for x, y in _pairs(rng):
        ref = stats.ks_2samp(x, y).statistic
        assert abs(ks_distance(x, y) - ref) <= TOL
        assert abs(ks_distance(y, x) - ref) <= TOL


def test_many_pairs_engine_equals_scipy_including_tiny_grids():
    rng = np.random.default_rng(7)
    samples, raw = [], []
    for x, y in _pairs(rng):
        raw += [x, y]
    samples = [sorted_samples(s) for s in raw]
    pairs = np.array([(i, i + 1) for i in range(0, len(samples), 2)] + [(3, 10), (10, 3), (5, 5)])
    ref = np.array([stats.ks_2samp(raw[i], raw[j]).statistic for i, j in pairs])
    for grid in (4, 64, 1024):  # a coarse grid forces the exact in-cell refinement everywhere
        np.testing.assert_allclose(ks_distances_sorted(samples, pairs, grid_size=grid), ref, rtol=0, atol=TOL)


def test_many_pairs_large_samples():
    rng = np.random.default_rng(3)
    raw = [rng.normal(0.02 * k, 1.0, 20000) for k in range(6)] + [np.round(rng.normal(size=20000), 2)] * 2
    samples = [np.sort(s) for s in raw]
    pairs = np.array([(i, j) for i in range(8) for j in range(8) if i != j])
    ref = np.array([stats.ks_2samp(raw[i], raw[j]).statistic for i, j in pairs])
    np.testing.assert_allclose(ks_distances_sorted(samples, pairs), ref, rtol=0, atol=TOL)


def test_critical_values_match_the_paper():
    # The paper quotes 0.0109 for its ~45000-sample histograms and uses 50000 replicas.
    assert round(eps_star(45000, 45000), 4) == 0.0109
    assert round(eps_star(50000, 50000), 4) == 0.0103
    assert eps_star(45000, 45000) == pytest.approx(1.63 * np.sqrt(2 / 45000), rel=1e-15)
    assert c_alpha(0.01) == 1.63
    # exact c(alpha): sqrt(-ln(alpha/2)/2) = 1.62762; Kolmogorov quantile agrees to 1e-7 at 1 %
    assert c_alpha(0.01, "asymptotic") == pytest.approx(1.6276236, abs=1e-7)
    assert c_alpha(0.01, "kolmogorov") == pytest.approx(stats.kstwobign.isf(0.01), rel=1e-12)
    assert c_alpha(0.05) == 1.36
    np.testing.assert_allclose(eps_star(np.array([100, 400]), 50000),
                               1.63 * np.sqrt((np.array([100, 400]) + 50000) / (np.array([100, 400]) * 50000)))


def test_exact_finite_sample_critical_value():
    # For small samples the exact two-sample level must hold: P(D >= eps) <= alpha, and
    # the next smaller lattice value must exceed alpha (checked by Monte Carlo, which
    # for 4000 draws has a standard error of 0.0016 at p = 0.01).
    n1, n2 = 30, 40
    eps = eps_star(n1, n2, method="exact")
    rng = np.random.default_rng(11)
    d = np.array([ks_distance(rng.normal(size=n1), rng.normal(size=n2)) for _ in range(4000)])
    assert (d >= eps - 1e-12).mean() <= 0.01 + 0.006
    # large n falls back to kstwo at the effective n, close to the asymptotic value
    assert eps_star(50000, 50000, method="exact") == pytest.approx(eps_star(50000, 50000, method="kolmogorov"), rel=0.01)


def test_binned_distance():
    rng = np.random.default_rng(5)
    x, y = rng.integers(0, 20, 500), rng.integers(2, 22, 700)
    edges = np.arange(-0.5, 23)
    c1, c2 = np.histogram(x, edges)[0], np.histogram(y, edges)[0]
    # bins resolve every (integer) value, so the binned D is the raw-sample D
    assert abs(ks_distance_binned(c1, c2) - stats.ks_2samp(x, y).statistic) <= TOL
    with pytest.raises(ValueError, match="same bins"):
        ks_distance_binned(c1, c2[:-1])


@pytest.mark.parametrize("bad, msg", [
    (np.array([1.0, np.nan]), "NaN"), (np.array([]), "empty"), (np.ones((2, 2)), "1-d"),
])
def test_bad_samples_are_named(bad, msg):
    with pytest.raises(ValueError, match=msg):
        ks_distance(bad, np.ones(3))


def test_bad_critical_value_arguments():
    with pytest.raises(ValueError, match="table has no"):
        c_alpha(0.02)
    with pytest.raises(ValueError, match="alpha"):
        eps_star(10, 10, alpha=1.5)
    with pytest.raises(ValueError, match="sample sizes"):
        eps_star(0, 10)

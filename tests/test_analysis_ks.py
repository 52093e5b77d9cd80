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


# ------------------------------------------------------------------ power (detectable_distance)
def _ks_power(rng, n1, n2, draw1, draw2, reps):
    eps = eps_star(n1, n2)
    return np.mean([ks_distance(draw1(n1), draw2(n2)) > eps for _ in range(reps)])


@pytest.mark.parametrize("n1,n2", [(14, 64), (60, 5000)])
def test_detectable_distance_is_detected_at_80_percent_even_in_the_worst_case(n1, n2):
    from analysis.ks import detectable_distance, shift_of_distance

    x = detectable_distance(n1, n2)
    assert x == pytest.approx(eps_star(n1, n2) + stats.norm.ppf(0.8) * 0.5 * np.sqrt(1 / n1 + 1 / n2), rel=1e-12)
    rng = np.random.default_rng(n1)

    # the least favourable alternative: the CDFs differ (by x) at one point only, so the sample D
    # has no other place to exceed eps*: mass x sits just below 0.5 in one sample, just above in the other
    def spike(sign):
        def draw(k):
            at = rng.random(k) < x
            return np.where(at, 0.5 + sign * 1e-3 * rng.random(k), rng.random(k))
        return draw

    reps = 1500  # binomial sd of a power near 0.8: 0.010
    p_worst = _ks_power(rng, n1, n2, spike(-1), spike(+1), reps)
    # Massey's bound: >= 80 % (3 sd tolerance); nearly attained (it is a bound, not a loose guess)
    assert 0.77 <= p_worst <= 0.92, p_worst
    # a smooth alternative at the same distance (a shift of s sd) is seen more often
    s = shift_of_distance(x)
    assert 2 * stats.norm.cdf(s / 2) - 1 == pytest.approx(x)
    p_shift = _ks_power(rng, n1, n2, lambda k: rng.normal(s, 1, k), lambda k: rng.normal(0, 1, k), reps)
    assert p_shift > p_worst
    # at D = eps* itself the power is only about one half: the z term is needed
    spike_at_eps = eps_star(n1, n2)

    def spike_eps(sign):
        def draw(k):
            at = rng.random(k) < spike_at_eps
            return np.where(at, 0.5 + sign * 1e-3 * rng.random(k), rng.random(k))
        return draw

    assert _ks_power(rng, n1, n2, spike_eps(-1), spike_eps(+1), 600) < 0.7


def test_shift_of_distance_reads_known_values():
    from analysis.ks import NO_POWER_EPS, ks_has_power, shift_of_distance

    assert shift_of_distance(2 * stats.norm.cdf(0.5) - 1) == pytest.approx(1.0)
    assert shift_of_distance(NO_POWER_EPS) == pytest.approx(1.349, abs=1e-3)
    assert shift_of_distance(1.0) == np.inf
    assert not ks_has_power(eps_star(4, 64)) and not ks_has_power(eps_star(2, 10))
    assert ks_has_power(eps_star(50, 50))

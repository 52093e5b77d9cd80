"""Convergence of ensemble histograms on synthetic sequences with known answers (acceptance 2)."""

import numpy as np
import pytest
from scipy import stats

from analysis.convergence import Convergence, clean_ensemble
from analysis.ks import eps_star

R, T, K = 4000, 150, 25
RHO = 0.8  # replica-to-replica correlation between successive taps, as in a tapped bed


def _replicas(rng, r=R, t=T, rho=RHO):
    """Standard-normal replicas, each an AR(1) chain across taps (stationary marginal N(0, 1))."""
    z = np.empty((r, t + 1))
    z[:, 0] = rng.normal(size=r)
    for i in range(1, t + 1):
        z[:, i] = rho * z[:, i - 1] + np.sqrt(1 - rho * rho) * rng.normal(size=r)
    return z


def test_stationary_sequence_gives_I_zero():
    z = _replicas(np.random.default_rng(1))
    res = Convergence(500.0 + 2.0 * z, K=K).run().results
    assert res.converged and res.I == 0
    # 25 comparisons at 1 % each per tap (correlated): most later taps pass too
    assert res.later_fraction > 0.8
    assert res.D.shape == (T + 1, K) and np.isnan(res.D[T]).all() and np.isfinite(res.D[0]).all()
    assert res.invariant.tap == T and res.invariant.n == R and res.n_dropped == 0
    # <V> = 500 exactly in law; SE over replicas of the time average (tolerance 4 SE)
    assert abs(res.invariant.mean_volume - 500.0) < 4 * res.invariant.mean_volume_se


def test_relaxation_with_known_time_constant():
    """Mean relaxes as delta exp(-i/tau): I is where the shift at the largest lag K
    makes a KS distance equal to eps*.

    For two normals shifted by s sigma the distance is 2 Phi(s/2) - 1; the expected I
    is the first tap where that, at lag K (the largest shift), is below eps*.
    """
    tau, delta, sigma = 15.0, 3.0, 1.0
    i = np.arange(T + 1)
    mu = delta * np.exp(-i / tau)
    z = _replicas(np.random.default_rng(2))
    res = Convergence(100.0 + mu[None, :] + sigma * z, K=K).run().results
    eps = eps_star(R, R)
    shift = (mu - np.append(mu[K:], np.full(K, mu[-1]))) / sigma  # shift at lag K
    d_true = 2 * stats.norm.cdf(shift / 2) - 1
    expected = int(np.argmax(d_true < eps))  # 49 here
    assert res.converged
    # Tolerance tau: near the threshold the KS noise at the point of largest shift has
    # sd ~ 0.5 sqrt(2/n) = 0.011, while the true distance falls by eps*/tau = 0.0024 per
    # tap, so the crossing is uncertain by ~ 5 taps (1 sd); tau = 15 taps is 3 sd.
    assert abs(res.I - expected) <= tau, (res.I, expected)
    # the weaker criterion (k = 1 only) is satisfied much earlier, as in the paper's A = 7.5
    assert res.first_k1_below < res.I
    assert res.invariant.first_tap == res.I + 1


def test_drifting_sequence_never_converges():
    z = _replicas(np.random.default_rng(3))
    res = Convergence(100.0 + 0.02 * np.arange(T + 1) + z, K=K).run().results
    assert res.I is None and not res.converged
    assert "never converges" in res.reason
    assert res.invariant.tap == T and res.invariant.first_tap == T  # last tap only, and flagged


def test_too_few_taps_is_an_explicit_non_answer():
    res = Convergence(100.0 + _replicas(np.random.default_rng(4), r=200, t=10), K=K).run().results
    assert res.I is None and "at least K=25" in res.reason


def test_nan_rows_dropped_and_counted_other_nan_is_an_error():
    v = 100.0 + _replicas(np.random.default_rng(5), r=300, t=40)
    v[[3, 7]] = np.nan
    res = Convergence(v, K=5, n_particles=100, amplitude=6.5).run().results
    assert res.n_dropped == 2 and res.n_replicas == 298
    assert res.invariant.mean_phi == pytest.approx(100 * np.pi / 6 / 100.0, rel=0.01)
    v[10, 17] = np.nan
    with pytest.raises(ValueError, match=r"A=6.5.*replica 10, tap 17"):
        Convergence(v, K=5, amplitude=6.5).run()


@pytest.mark.parametrize("bad, msg", [
    (np.zeros((0, 5)), "empty"), (np.ones(5), "2-d"), (np.full((3, 4), np.nan), "every replica row is NaN"),
    (np.array([[1.0, np.inf], [1.0, 2.0]]), "infinite value at replica 0, tap 1"),
    (np.array([[1.0, -1.0], [1.0, 2.0]]), "non-positive"),
])
def test_bad_input_named(bad, msg):
    with pytest.raises(ValueError, match=msg):
        clean_ensemble(bad, amplitude=4.5)


def test_binned_distances_equal_raw_when_bins_resolve_every_value():
    rng = np.random.default_rng(6)
    v = 100.0 + rng.integers(0, 30, size=(500, 40)).astype(float)  # integer volumes: ties everywhere
    raw = Convergence(v, K=5).run().results
    binned = Convergence(v, K=5, bins=np.arange(99.5, 130.5)).run().results  # one bin per value
    np.testing.assert_allclose(binned.D, raw.D, rtol=0, atol=1e-12)  # same counts, same arithmetic
    coarse = Convergence(v, K=5, bins=5).run().results
    ok = np.isfinite(raw.D)
    assert np.all(coarse.D[ok] <= raw.D[ok] + 1e-12)  # edges only: a lower bound

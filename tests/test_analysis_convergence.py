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


# ------------------------------------------------------------------ the error of I(A): replica bootstrap
def _ramp(seed, n=100, t=40, t0=12, step=1.0, rho=0.5):
    """Relaxation that ends at a known tap: the mean falls by `step` sd per tap until t0, then
    stays. Before t0 every tap differs from its successors by >= `step` sd (KS distance >= 0.38,
    far above eps*(100, 100) = 0.23): the criterion cannot pass there, and from t0 on the
    ensemble is stationary, so the true I is t0 (an ensemble fails t0 only by chance)."""
    z = _replicas(np.random.default_rng(seed), r=n, t=t, rho=rho)
    return 100.0 + step * np.maximum(0, t0 - np.arange(t + 1))[None, :] + z


def test_first_passage_equals_the_convergence_criterion_and_explicit_resamples():
    from analysis.convergence import first_passage

    rng = np.random.default_rng(30)
    for trial in range(12):
        n = int(rng.integers(20, 120))
        v = _ramp(100 + trial, n=n, t=30, t0=int(rng.integers(0, 10)), step=float(rng.uniform(0.1, 1.0)))
        if trial % 3 == 0:
            v = np.round(v * 2) / 2  # ties within and between taps
        K = int(rng.integers(1, 8))
        res = Convergence(v, K=K).run().results
        eps = eps_star(n, n)
        assert first_passage(v, K, eps)[0] == (-1 if res.I is None else res.I)
        # a resample as weights = the ensemble of the drawn rows
        for _ in range(3):
            idx = rng.integers(0, n, n)
            w = np.bincount(idx, minlength=n)[None, :]
            again = Convergence(v[idx], K=K).run().results.I
            assert first_passage(v, K, eps, w)[0] == (-1 if again is None else again)


def test_bootstrap_interval_covers_the_known_I_and_is_reproducible():
    """60 independent ensembles whose true I is t0 = 12: the 95 % interval must cover 12.
    If it covered at exactly 95 %, the count would be Binomial(60, 0.95): 57 +- 1.7; at least
    54 fails with probability 3 % for a calibrated interval, and is met by the conservative
    bootstrap (measured: 60/60). The interval must also exclude t0 - 1 (the criterion cannot
    pass before t0): a vacuous or displaced interval fails."""
    t0, covered, excludes_before, widths = 12, 0, 0, []
    for seed in range(60):
        r = Convergence(_ramp(seed), K=5, bootstrap=200).run().results
        lo, hi = r.I_interval
        assert r.bootstrap.resamples == 200 and lo <= r.I and (hi is None or r.I <= hi)
        covered += lo <= t0 and (hi is None or t0 <= hi)
        excludes_before += lo > t0 - 1
        widths.append((hi if hi is not None else 40) - lo)
    assert covered >= 54, covered
    assert excludes_before >= 54, excludes_before
    assert np.median(widths) <= 6, widths  # an error bar, not the whole run
    v = _ramp(7)
    a = Convergence(v, K=5, bootstrap=100).run().results
    b = Convergence(v, K=5, bootstrap=100).run().results
    c = Convergence(v, K=5, bootstrap=100, seed=1).run().results
    np.testing.assert_array_equal(a.bootstrap.draws, b.bootstrap.draws)  # the fixed default seed
    assert not np.array_equal(a.bootstrap.draws, c.bootstrap.draws)
    s = a.summary()
    assert s["I_resamples"] == 100 and s["I_interval"] == list(a.I_interval) and s["I_se"] == a.I_se
    assert s["I_bootstrap_seed"] == a.bootstrap.seed and "bootstrap over replicas" in s["I_error_method"]


def test_bootstrap_absent_when_off_or_not_converged():
    r = Convergence(_ramp(1), K=5).run().results
    assert r.bootstrap is None and r.I_interval == (None, None) and r.summary()["I_resamples"] == 0
    z = _replicas(np.random.default_rng(3), r=300, t=60)
    never = Convergence(100.0 + 0.05 * np.arange(61) + z, K=10, bootstrap=50).run().results
    assert not never.converged and never.bootstrap is None
    assert "never converges" in never.summary()["I_error_method"]
    big = Convergence(_ramp(1), K=5, bootstrap=50, bootstrap_budget=1e3).run().results
    assert big.bootstrap is None and "over the budget" in big.bootstrap_note


def test_I_differs_between_amplitudes_beyond_the_errors():
    from analysis.convergence import equilibrium_steps_differ

    early = Convergence(_ramp(40, t0=5), K=5, bootstrap=200).run().results
    late = Convergence(_ramp(41, t0=20), K=5, bootstrap=200).run().results
    d = equilibrium_steps_differ(late, early, labels=("A=6", "A=8"))
    assert d["differ"] and d["difference"] == late.I - early.I and d["interval"][0] > 0
    assert "I differs beyond the errors" in d["statement"] and "I(A=6) - I(A=8)" in d["statement"]
    # the same process at both "amplitudes" (independent ensembles): no difference, seed after seed
    same = [equilibrium_steps_differ(Convergence(_ramp(50 + s), K=5, bootstrap=200).run().results,
                                     Convergence(_ramp(80 + s), K=5, bootstrap=200).run().results)["differ"]
            for s in range(10)]
    assert sum(same) <= 1, same
    never = Convergence(_ramp(3, t0=100), K=5, bootstrap=20).run().results  # relaxing to the end
    assert not never.converged
    d = equilibrium_steps_differ(early, never, labels=("A=8", "A=4"))
    assert d["differ"] is None and "no equilibrium step at A=4" in d["statement"]
    with pytest.raises(ValueError, match="no bootstrap"):
        equilibrium_steps_differ(early, Convergence(_ramp(3), K=5).run().results)


@pytest.mark.slow
def test_bootstrap_covers_the_median_I_of_a_gradual_relaxation():
    """Exponential relaxation (no sharp end): the estimand is the median I of independent
    ensembles of the same size (found here from 400 of them: 19); the 95 % interval covers
    it in 57 of 60 seeds (at least 52 asked: 95 % calibrated gives 57 +- 1.7; 3 sd of slack
    for a median estimated from 400 ensembles)."""
    from analysis.convergence import first_passage

    n, t, K = 200, 80, 10

    def ens(seed):
        z = _replicas(np.random.default_rng(seed), r=n, t=t, rho=0.5)
        return 100.0 + 3.0 * np.exp(-np.arange(t + 1) / 10.0)[None, :] + z

    eps = eps_star(n, n)
    median = np.median([first_passage(ens(10_000 + s), K, eps)[0] for s in range(400)])
    covered = 0
    for seed in range(60):
        lo, hi = Convergence(ens(seed), K=K, bootstrap=200).run().results.I_interval
        covered += lo <= median and (hi is None or median <= hi)
    assert covered >= 52, covered

"""Ergodicity on synthetic trajectories (acceptance 3)."""

import numpy as np
import pytest
from scipy import signal, stats

from analysis.ergodicity import MAX_DETECTABLE, Ergodicity, autocorrelation, integrated_time
from analysis.ks import detectable_distance, eps_star

PHI = 0.9  # AR(1) coefficient: tau_int = (1 + phi) / (1 - phi) = 19


def _ar1(rng, n, phi=PHI):
    x = signal.lfilter([1.0], [1.0, -phi], rng.normal(size=n) * np.sqrt(1 - phi * phi))
    x[:] = x + rng.normal() * 0  # starts at 0: the burn-in removes the start-up
    return x


def test_autocorrelation_and_integrated_time_of_ar1():
    x = _ar1(np.random.default_rng(1), 200_000)
    rho = autocorrelation(x)
    assert rho[0] == 1.0
    # rho(t) = phi^t; the estimate's error at 2e5 samples and tau ~ 19 is ~ sqrt(2 tau / N) ~ 0.014
    np.testing.assert_allclose(rho[1:6], PHI ** np.arange(1, 6), atol=0.03)
    tau, window = integrated_time(rho)
    # Sokal windowing (c = 5) truncates the tail phi^M: bias ~ -2 phi^(M+1)/(1-phi) ~ 10 % here
    assert 0.8 * 19 < tau < 1.1 * 19 and window >= 5 * tau


def test_ar1_trajectory_is_ergodic_and_follows_eps_star():
    rng = np.random.default_rng(2)
    ensemble = rng.normal(size=50_000)
    res = Ergodicity(_ar1(rng, 100_000), ensemble, burn_in=200).run().results
    assert res.outcome == "consistent with ergodic" and not res.saturated
    assert res.verdict.startswith("consistent with ergodic (could detect gaps >= ")
    # D(n) is a null KS distance: below eps*(n) at every rung (each at 1 %, 14 rungs)
    assert np.all(res.D < res.eps_star)
    # D ~ n^-1/2: fitted log-log slope over the whole ladder within 0.25 of -1/2
    slope = np.polyfit(np.log(res.n), np.log(res.D), 1)[0]
    assert abs(slope + 0.5) < 0.25, slope
    assert res.gap < 0
    assert res.n[-1] == res.n_uncorrelated and res.stride >= 2 * res.tau_int


def test_trajectory_stuck_in_one_basin_is_nonergodic_with_the_right_gap():
    rng = np.random.default_rng(3)
    # ensemble: two basins N(-2, 1) and N(+2, 1) equally; the trajectory stays in +2
    ensemble = np.concatenate([rng.normal(-2, 1, 25_000), rng.normal(2, 1, 25_000)])
    res = Ergodicity(2.0 + _ar1(rng, 100_000), ensemble, burn_in=200).run().results
    assert res.verdict == "nonergodic" == res.outcome and res.saturated
    d_true = 0.5 * (stats.norm.cdf(2) - stats.norm.cdf(-2))  # sup|Phi(x-2) - mixture| at x = 0
    expected_gap = d_true - res.eps_star[-1]
    # D_sat averages D over n >= ~200 uncorrelated values: its noise is ~ 1/sqrt(n) ~ 0.02
    assert res.gap == pytest.approx(expected_gap, abs=0.03)
    assert res.saturation_value == pytest.approx(d_true, abs=0.03)


def test_bad_trajectory_named():
    with pytest.raises(ValueError, match=r"A=7.5: NaN or infinite value at tap 3"):
        Ergodicity(np.array([1.0, 2, 3, np.nan, 5]), np.ones(10), amplitude=7.5).run()
    with pytest.raises(ValueError, match="burn_in"):
        Ergodicity(np.arange(10.0), np.ones(10), burn_in=50).run()
    with pytest.raises(ValueError, match="invariant ensemble sample"):
        Ergodicity(np.arange(10.0), np.array([]), amplitude=1.0).run()
    with pytest.raises(ValueError, match="constant"):
        Ergodicity(np.ones(100), np.ones(10)).run()


# ------------------------------------------------------------------ power: what the verdict could see
def test_short_ergodic_trajectory_is_inconclusive_long_one_consistent():
    """AR(1) trajectories with exactly the ensemble's stationary law N(0, 1): with 5-25
    uncorrelated values the test could miss a one-sd offset, so it must not vouch for
    ergodicity; with ~500 it can, and says how large a gap it could have seen.

    (200 taps past the burn-in at tau_int = 19 are ~5 independent values; tau_int estimated
    from so short a series is low, so the subsample has 5-23 values, seeds 100-119.)"""
    ensemble = np.random.default_rng(10).normal(size=5000)
    short, long_ = [], []
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        short.append(Ergodicity(_ar1(rng, 400), ensemble, burn_in=200).run().results)
        long_.append(Ergodicity(_ar1(rng, 20_000), ensemble, burn_in=200).run().results)
    # most of them have >= 10 values: the power floor, not the ladder's minimum, decides
    assert sum(r.n_uncorrelated >= 10 for r in short) >= 10
    for r in short:
        assert r.detectable_distance > MAX_DETECTABLE
        assert r.outcome == "inconclusive" and r.verdict.startswith("inconclusive: too few independent samples")
        # what would do: the fewest values meeting the floor with these 5000 replicas
        need = r.n_uncorrelated_needed
        assert detectable_distance(need, 5000) <= MAX_DETECTABLE < detectable_distance(need - 1, 5000)
        assert need == 29 and r.trajectory_taps_needed == need * r.stride
        assert r.n_ensemble_needed == 29 and "about 29 uncorrelated values" in r.verdict
    # a null KS test at 1 %: a rare rejection is allowed, a 'consistent' verdict at most rungs
    assert sum(r.outcome == "consistent with ergodic" for r in long_) >= 18
    for r in long_:
        n, m = r.n_uncorrelated, r.n_ensemble
        assert n > 300 and r.detectable_distance == pytest.approx(detectable_distance(n, m))
        assert r.detectable_gap == pytest.approx(r.detectable_distance - eps_star(n, m))
        if r.outcome == "consistent with ergodic":
            assert f"could detect gaps >= {r.detectable_gap:.3g}" in r.verdict
    s = long_[0].summary()
    assert s["detectable_distance"] == long_[0].detectable_distance and s["power"] == 0.8
    assert s["outcome"] == long_[0].outcome


def test_a_small_ensemble_is_inconclusive_whatever_the_trajectory():
    rng = np.random.default_rng(11)
    r = Ergodicity(_ar1(rng, 50_000), rng.normal(size=24), burn_in=200).run().results
    assert r.n_uncorrelated > 1000 and r.outcome == "inconclusive"
    assert r.n_uncorrelated_needed is None and "24 replicas is too small" in r.verdict


def test_two_basin_trajectory_is_nonergodic_when_long_and_never_consistent():
    """Stuck in one of two basins (the ensemble visits both equally): D_true = 0.477."""
    rng = np.random.default_rng(12)
    ensemble = np.concatenate([rng.normal(-2, 1, 2500), rng.normal(2, 1, 2500)])
    for taps in (300, 1000, 3000, 30_000):
        for seed in range(5):
            r = Ergodicity(2.0 + _ar1(np.random.default_rng(seed), taps), ensemble, burn_in=200).run().results
            assert r.outcome != "consistent with ergodic", (taps, seed, r.verdict)
            if taps == 30_000:
                assert r.verdict == "nonergodic"

"""Ergodicity on synthetic trajectories (acceptance 3)."""

import numpy as np
import pytest
from scipy import signal, stats

from analysis.ergodicity import Ergodicity, autocorrelation, integrated_time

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
    assert res.verdict == "ergodic" and not res.saturated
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
    assert res.verdict == "nonergodic" and res.saturated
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

"""The replica-ergodicity test (batch-means ANOVA): its F against scipy, its false-alarm
rate on ergodic series, its power against the detectable spread it reports, and its refusals."""
import numpy as np
import pytest
from scipy import stats

from analysis.replica_ergodicity import BATCH_TAUS, replica_ergodicity
from tiny_scene import ar1

PHI = 0.8            # AR(1): tau_int = (1 + phi) / (1 - phi) = 9 taps
TAU = (1 + PHI) / (1 - PHI)


def _replicas(seed, r=32, taps=1500, offsets=0.0):
    rng = np.random.default_rng(seed)
    x = ar1(rng, (r, taps), PHI) + offsets * rng.normal(size=(r, 1))
    return 100.0 + x


def test_f_statistic_is_scipys_one_way_anova_on_the_batch_means():
    v = _replicas(1, offsets=0.3)
    res = replica_ergodicity(v, burn_in=100)
    x = v[:, 100:]
    m, b = res.batch_taps, res.batches
    means = x[:, x.shape[1] - b * m:].reshape(x.shape[0], b, m).mean(axis=2)
    ref = stats.f_oneway(*means)
    assert res.f_statistic == pytest.approx(ref.statistic, rel=1e-10)
    assert res.p_value == pytest.approx(ref.pvalue, rel=1e-8, abs=1e-300)
    assert res.batch_taps >= BATCH_TAUS * res.tau_int
    assert res.tau_int == pytest.approx(TAU, rel=0.25)   # pooled over 32 x 1400 taps


def test_ergodic_replicas_alarm_at_about_the_level():
    # 300 ergodic ensembles at alpha = 0.01: 3 false alarms expected of each check; >= 10
    # has probability < 1e-3 under the binomial, so a miscalibrated test (correlated batch
    # means would inflate F) fails here.
    res = [replica_ergodicity(_replicas(s), burn_in=0) for s in range(300)]
    assert sum(r.p_value < 0.01 for r in res) < 10
    assert sum(r.drift_p_value < 0.01 for r in res) < 10
    assert sum(r.verdict.startswith("consistent") for r in res) > 280


def _relaxing(seed, r=32, taps=1500, left=np.exp(-1.0), tau=300.0):
    """Each replica relaxing from its own start (an offset of 1 sd, e^-1 of it left at the
    burn-in, decaying over tau taps): ergodic, but not yet stationary."""
    rng = np.random.default_rng(seed)
    t = np.arange(taps)
    return _replicas(seed, r, taps) + left * rng.normal(size=(r, 1)) * np.exp(-t / tau)


def test_replicas_still_relaxing_are_not_called_either_way():
    res = [replica_ergodicity(_relaxing(s), burn_in=0) for s in range(40)]
    flagged = sum(r.verdict.startswith("cannot tell: the replicas still drift") for r in res)
    wrong = sum(r.verdict.startswith("replica averages disagree") for r in res)
    # measured: 31 of 40 flagged as drifting, 5 called "disagree" (the transient's remnant does
    # spread the averages over this window), 4 "consistent"
    assert flagged >= 26 and wrong <= 8, (flagged, wrong)


def test_power_at_the_reported_detectable_spread():
    # The detectable fraction is the spread seen with 80 % probability; replicas spread by
    # it must be caught in about 80 % of ensembles (60 seeds: 0.6-0.95 holds with > 99 %).
    d = replica_ergodicity(_replicas(0), burn_in=0).detectable_fraction
    assert 0.05 < d < 0.5
    caught = [replica_ergodicity(_replicas(1000 + s, offsets=d), burn_in=0).p_value < 0.01 for s in range(60)]
    assert 0.6 <= np.mean(caught) <= 0.95


def test_replicas_with_their_own_averages_are_named_with_their_spread():
    res = replica_ergodicity(_replicas(7, offsets=1.0), burn_in=0)
    assert res.verdict.startswith("replica averages disagree"), res.verdict
    assert res.drift_p_value > 0.01          # a stationary offset is not a drift
    assert res.between_fraction == pytest.approx(1.0 / np.sqrt(2.0), rel=0.35)  # sd 1 offsets, sd sqrt(2) total


def test_too_short_a_series_cannot_tell_and_says_how_long():
    res = replica_ergodicity(_replicas(3, taps=200), burn_in=50)
    assert res.verdict.startswith("cannot tell")
    assert "taps" in res.verdict and np.isnan(res.p_value)


def test_bad_input_is_named():
    v = _replicas(4)
    v[3, 500] = np.nan
    with pytest.raises(ValueError, match="replica 3, tap 500"):
        replica_ergodicity(v, burn_in=10, amplitude=6.0)
    with pytest.raises(ValueError, match="burn_in"):
        replica_ergodicity(_replicas(4), burn_in=5000)
    with pytest.raises(ValueError, match="replicas x taps"):
        replica_ergodicity(np.ones(10), burn_in=0)


def test_spread_interval_covers_the_true_spread_at_its_level():
    # Replicas offset by sd 0.5 (the true spread 0.5 / the ensemble sd): the 95 % interval must
    # cover it in about 95 % of 200 ensembles (binomial sd 1.5 %; 0.91-0.99 is +-2.6 sd).
    # Measured: 0.965; at no spread, 0.975 (the lower end clipped at 0: exactly 1 - 0.025).
    hits = []
    for s in range(200):
        res = replica_ergodicity(_replicas(5000 + s, offsets=0.5), burn_in=0)
        assert res.between_low <= res.between_fraction <= res.between_high
        hits.append(res.between_low <= 0.5 / res.ensemble_sd <= res.between_high)
    assert 0.91 <= np.mean(hits) <= 0.99


def test_spread_interval_is_the_exact_random_effects_interval():
    res = replica_ergodicity(_replicas(11, offsets=0.4), burn_in=0)
    r, b = 32, res.batches
    d1, d2 = r - 1, r * (b - 1)
    x = _replicas(11, offsets=0.4)
    means = x[:, x.shape[1] - b * res.batch_taps:].reshape(r, b, res.batch_taps).mean(axis=2)
    msw = np.sum((means - means.mean(axis=1, keepdims=True)) ** 2) / d2
    theta_lo = (res.f_statistic / stats.f.ppf(0.975, d1, d2) - 1) / b
    assert res.between_low == pytest.approx(np.sqrt(max(0.0, theta_lo) * msw) / res.ensemble_sd, rel=1e-10)

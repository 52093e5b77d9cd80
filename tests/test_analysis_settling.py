"""The settling study's verdicts (analysis.settling.compare_paired) on synthetic data with
known answers: within, beyond, undecided, and KS against a nearly degenerate distribution."""
import numpy as np
import pytest
from scipy import stats

from analysis.settling import compare_paired, creep_beyond


def pair(rng, n, shift, noise, base=1000.0, spread=10.0):
    ref = base + spread * rng.normal(size=n)
    return ref + shift + noise * rng.normal(size=n), ref


def test_a_rule_measuring_the_reference_passes():
    rng = np.random.default_rng(1)
    rule, ref = pair(rng, 32, shift=0.0, noise=0.1, spread=20.0)  # tolerance: sd/4 ~ 5 > 0.3 % = 3
    c = compare_paired(rule, ref)
    assert c.mean_verdict == "within tolerance" and c.verdict == "passes"
    assert c.tolerance_kind == "sd / 4" and c.tolerance == pytest.approx(ref.std(ddof=1) / 4)
    assert c.t_quantile == pytest.approx(stats.t.ppf(0.975, 31))


def test_a_shift_of_twice_the_tolerance_fails():
    rng = np.random.default_rng(2)
    rule, ref = pair(rng, 16, shift=6.0, noise=0.5, spread=1.0)  # tolerance 0.3 % of 1000 = 3
    c = compare_paired(rule, ref)
    assert c.tolerance_kind == "0.3 % of the mean" and c.tolerance == pytest.approx(3.0, rel=1e-3)
    assert c.mean_verdict == "beyond tolerance" and c.verdict == "fails"


def test_too_few_noisy_beds_cannot_tell_and_say_how_many_would():
    rng = np.random.default_rng(3)
    rule, ref = pair(rng, 4, shift=0.0, noise=8.0, spread=20.0)
    c = compare_paired(rule, ref)
    assert c.verdict == "cannot tell" and c.mean_verdict == "cannot tell"
    assert c.beds_to_tell is not None and c.beds_to_tell > 4
    # with twice that many beds (same noise, no shift) the verdict is reached
    rule, ref = pair(np.random.default_rng(4), c.beds_to_tell * 2, shift=0.0, noise=8.0, spread=20.0)
    assert compare_paired(rule, ref).verdict == "passes"


def test_a_shift_just_past_the_tolerance_is_undecided_not_failed_while_its_error_covers_it():
    # |d| slightly above tol but within t s.e.: beyond the estimate, not beyond doubt
    ref = np.full(8, 1000.0) + np.arange(8) * 0.01
    rule = ref + 3.3 + np.array([3, -3, 3, -3, 3, -3, 3, -3], float)  # d = 3.3 +- ~1.1, tol 3
    c = compare_paired(rule, ref)
    assert c.mean_verdict == "cannot tell"


def test_ks_sees_a_tiny_shift_of_a_nearly_degenerate_distribution_and_the_report_says_so():
    # the thin crystalline demo beds: most settled V equal to 121.68, the rule a hair above
    ref = np.full(32, 121.68)
    ref[:3] = (120.95, 121.49, 121.60)
    rule = ref + 0.03
    c = compare_paired(rule, ref)
    assert c.mean_verdict == "within tolerance"  # +0.03 against 0.37
    assert c.ks_pvalue < 0.01 and c.verdict == "fails" and "KS rejects" in c.reason
    # what KS sees is the common offset: taken off, the shapes agree (a diagnostic, the verdict stays)
    assert c.ks_shape_pvalue > 0.5 and "offset +0.03 removed" in c.reason
    # a difference of shape is not removed with the offset
    rng = np.random.default_rng(3)
    wide = rng.normal(100.0, 1.0, 64)
    c = compare_paired(100.0 + 3.0 * (wide - 100.0), wide)
    assert c.ks_shape_pvalue < 0.01


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="at least 2 beds"):
        compare_paired(np.array([1.0]), np.array([1.0]))
    with pytest.raises(ValueError, match="one length"):
        compare_paired(np.ones(3), np.ones(4))


def test_with_too_few_beds_for_ks_the_verdict_is_cannot_tell_even_with_the_mean_inside():
    rng = np.random.default_rng(5)
    rule, ref = pair(rng, 4, shift=0.0, noise=0.01, spread=20.0)
    c = compare_paired(rule, ref)
    assert c.mean_verdict == "within tolerance" and c.ks_critical > 1.0
    assert c.verdict == "cannot tell" and "no power" in c.reason


@pytest.mark.parametrize("n", [8, 24])
def test_the_shift_ks_is_said_to_see_is_one_scipy_rejects_about_80_percent_of_the_time(n):
    # the reported power against scipy's own two-sample KS on normal samples (2000 trials, seeded:
    # the binomial s.e. is 0.009, so 0.70-0.90 is ~10 s.e. wide; simulated 0.82 at 8 and 0.77 at 24)
    rng = np.random.default_rng(11)
    ref = rng.normal(size=n)
    c = compare_paired(ref + 1e-3, ref)
    seen = c.ks_shift_seen
    assert f"~{seen:.2g} sd" in c.reason
    rejected = np.mean([stats.ks_2samp(rng.normal(size=n) + seen, rng.normal(size=n)).pvalue < 0.01
                        for _ in range(2000)])
    assert 0.70 < rejected < 0.90
    # and a quarter of it, the order of the tolerance, is seldom seen
    rarely = np.mean([stats.ks_2samp(rng.normal(size=n) + seen / 4, rng.normal(size=n)).pvalue < 0.01
                      for _ in range(500)])
    assert rarely < 0.1


def _creep(law, n=64, noise=0.002, seed=1):
    """Rule, 2x and 5x values of n beds whose volume follows law(t), each bed stopped at its own time."""
    rng = np.random.default_rng(seed)
    t_rule = rng.uniform(40.0, 80.0, n)
    return [law(f * t_rule) + rng.normal(0.0, noise, n) for f in (1.0, 2.0, 5.0)], t_rule


def test_a_power_law_creep_is_extrapolated_to_its_end():
    # V = 100 + 5e3 t^-2: alpha = 2 and what is left beyond the 5x wait, 5e3 (5 t)^-2 per bed,
    # are recovered; the noise (0.002 per bed, 64 beds) sets the tolerance
    (rule, short, long), t_rule = _creep(lambda t: 100.0 + 5e3 * t ** -2.0)
    c = creep_beyond(rule, short, long, (2.0, 5.0))
    left = float(np.mean(5e3 * (5.0 * t_rule) ** -2.0))
    assert c.verdict == "slowing"
    assert c.exponent == pytest.approx(2.0, abs=0.05)
    assert c.remaining == pytest.approx(left, rel=0.05)
    assert left <= c.remaining_bound < 1.5 * left
    assert c.log_rate_ratio == pytest.approx((0.25 - 0.04) / np.log(2.5) / (0.75 / np.log(2.0)), rel=0.05)


def test_a_logarithmic_creep_is_not_shown_to_slow():
    # V = 100 - 0.5 ln t drifts by the same amount per e-fold of time for ever: no finite wait is
    # a reference, and the bound says so
    (rule, short, long), _ = _creep(lambda t: 100.0 - 0.5 * np.log(t))
    c = creep_beyond(rule, short, long, (2.0, 5.0))
    assert c.log_rate_ratio == pytest.approx(1.0, abs=0.02)
    assert c.verdict == "not shown to slow" and c.remaining_bound == np.inf


def test_no_creep_is_bounded_by_the_waits_own_resolution():
    (rule, short, long), _ = _creep(lambda t: 100.0 + 0.0 * t)
    c = creep_beyond(rule, short, long, (2.0, 5.0))
    assert c.verdict == "no creep resolved"
    assert c.remaining_bound == pytest.approx(abs(c.drift_second) + 2.0 * c.drift_second_error)
    assert c.remaining_bound < 0.002


def test_creep_bad_input_is_named():
    x = np.ones(4)
    with pytest.raises(ValueError, match="one length >= 3"):
        creep_beyond(x, x, np.ones(3), (2.0, 5.0))
    with pytest.raises(ValueError, match="1 < short < long"):
        creep_beyond(x, x, x, (5.0, 2.0))


def test_a_long_wait_that_moves_back_is_not_extrapolated():
    # the rule 0.005 above the 2x wait, the 5x wait 0.02 above it again: no decaying creep does that
    rng = np.random.default_rng(3)
    short = 100.0 + rng.normal(0.0, 0.5, 32)
    rule = short + 0.005 + rng.normal(0.0, 0.001, 32)
    c = creep_beyond(rule, short, short + 0.02 + rng.normal(0.0, 0.001, 32), (2.0, 5.0))
    assert c.verdict == "not monotone" and np.isnan(c.remaining_bound)
    assert c.drift_second == pytest.approx(-0.02, abs=0.001)

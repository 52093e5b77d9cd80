"""The settling study's verdicts (analysis.settling.compare_paired) on synthetic data with
known answers: within, beyond, undecided, and KS against a nearly degenerate distribution."""
import numpy as np
import pytest
from scipy import stats

from analysis.settling import compare_paired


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

"""Edwards' overlapping-histogram test on synthetic distributions (acceptance 4)."""

import numpy as np
import pytest

from analysis.edwards import EdwardsTest, weighted_polyfit


def test_exponential_reweightings_pass_with_the_true_slope():
    # g(V) = N(mu, s^2); rho_A ~ g(V) exp(-V/X_A) is N(mu - s^2/X_A, s^2).
    # ln(rho_1/rho_2) = (1/X_2 - 1/X_1) V + c exactly.
    # Calibration (measured over 40 seeds): the linear fit's chi2 p-value is below 0.01 for
    # 5 % of exact reweightings (weights from observed counts make chi2 slightly heavy
    # tailed), and the slope pull has sd 1.1. This seed is one of the 95 %.
    rng = np.random.default_rng(2)
    mu, s, b1, b2 = 1800.0, 6.0, 0.05, 0.08  # b = 1/X
    v1 = rng.normal(mu - b1 * s * s, s, 200_000)
    v2 = rng.normal(mu - b2 * s * s, s, 200_000)
    res = EdwardsTest(v1, v2, amplitudes=(7.5, 8.0)).run().results
    assert res.verdict == "linear"
    # true slope inside 3 standard errors (a 99.7 % interval)
    assert abs(res.slope - (b2 - b1)) < 3 * res.slope_err
    assert not res.tails["low_volume"]["fails"] and not res.tails["high_volume"]["fails"]
    assert res.local is not None and res.crossover[0] >= res.overlap[0]


def test_gaussians_of_different_widths_fail_linearity():
    rng = np.random.default_rng(2)
    res = EdwardsTest(rng.normal(1800, 5, 200_000), rng.normal(1803, 7, 200_000)).run().results
    assert res.verdict == "nonlinear"
    assert res.f_p_value < 1e-6 and abs(res.curvature_t) > 5
    # ln ratio = -(V-m1)^2/2s1^2 + (V-m2)^2/2s2^2 is concave (s1 < s2): both tails drop below the line
    assert res.tails["low_volume"]["fails"] and res.tails["high_volume"]["fails"]
    assert res.tails["low_volume"]["direction"] == res.tails["high_volume"]["direction"] == "below the line"


def test_weighted_fit_recovers_a_line_exactly():
    x = np.linspace(0, 10, 11)
    fit = weighted_polyfit(x, 3.0 - 2.0 * x, np.full(11, 0.1), 1)
    np.testing.assert_allclose(fit.coef, [-2.0, 3.0], atol=1e-12)
    assert fit.chi2 < 1e-20 and fit.dof == 9
    # sigma of the slope for equal weights: s / sqrt(sum (x - xbar)^2)
    assert fit.slope_err == pytest.approx(0.1 / np.sqrt(((x - x.mean()) ** 2).sum()), rel=1e-12)


def test_bad_input_named():
    with pytest.raises(ValueError, match=r"sample 2 \(A=8.0\): NaN or infinite value at index 1"):
        EdwardsTest(np.ones(10), np.array([1.0, np.nan]), amplitudes=(7.5, 8.0)).run()
    with pytest.raises(ValueError, match="too few samples or too little overlap"):
        EdwardsTest(np.random.default_rng(0).normal(0, 1, 1000),
                    np.random.default_rng(1).normal(50, 1, 1000)).run()
    with pytest.raises(ValueError, match="non-empty"):
        EdwardsTest(np.array([]), np.ones(3)).run()

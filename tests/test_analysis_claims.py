"""The paper's claims judged from a summary: each verdict reached when the numbers say so,
the sizes that would decide, the amplitude map, and the real summary's keys."""
import copy
import math
import re

import numpy as np
import pytest

from analysis.claims import FAILS, HOLDS, NOT_RUN, UNDECIDED, claims_markdown, judge
from analysis.io import VolumeData
from analysis.report import analyze
from tiny_scene import ar1

PAPER = [4.5, 6.0, 6.5, 7.5, 7.9, 8.0]
I = {4.5: 40, 6.0: 50, 6.5: 70, 7.5: 164, 7.9: 120, 8.0: 80}


def _summary(factor=1.0, i_se=5.0, rep_spread=(0.5, 0.4, 0.3), edwards="nonlinear", volume_slope=1.0,
             spread_halfwidth=0.03):
    amps = [factor * a for a in PAPER]
    conv = {repr(float(factor * a)): {
        "converged": True, "verdict": "converged", "I": I[a], "I_se": i_se, "first_k1_below": 3,
        "invariant_tap": 240, "n_replicas": 200, "eps_star": 0.05, "mean_volume": 800 + volume_slope * a, "mean_volume_se": 0.1}
        for a in PAPER}
    rep = {}
    for a, s in zip((4.5, 6.5, 7.5), rep_spread):
        rep[repr(float(factor * a))] = {"verdict": f"replica averages disagree (F = 9, p = 1e-9): their spread "
                                                   f"is {s} ensemble sd over 200 taps", "between_fraction": s,
                                        "detectable_fraction": 0.08, "replicas": 200, "batches": 10,
                                        "taps": 200, "f_statistic": 9.0, "within_fraction": 0.3,
                                        "between_low": s - spread_halfwidth, "between_high": s + spread_halfwidth}
    for a in (6.0, 7.9, 8.0):
        rep[repr(float(factor * a))] = {"verdict": "consistent with ergodic (p = 0.4): could detect replica "
                                                   "averages spread by >= 0.08 ensemble sd", "between_fraction": 0.01,
                                        "detectable_fraction": 0.08, "replicas": 200, "batches": 10,
                                        "taps": 200, "f_statistic": 1.0, "within_fraction": 0.2}
    edw = [{"amplitudes": [factor * 6.0, factor * 6.5], "verdict": edwards,
            "f_p_value": 1e-6 if edwards == "nonlinear" else 0.4,
            "tails": {"high_volume": {"fails": edwards == "nonlinear", "direction": "above the line", "z": 4.0}}},
           {"amplitudes": [factor * 6.5, factor * 7.5], "verdict": "linear", "f_p_value": 0.3, "tails": {}}]
    return {"amplitudes": amps, "convergence": conv, "replica_ergodicity": rep, "ergodicity": {},
            "edwards": edw, "edwards_skipped": [], "settings": {"alpha": 0.01}}


def _ensembles(factor=1.0, narrow=True, seed=0, r=200, volume_slope=1.0):
    """Replicas x 251 taps, <V> = 800 + volume_slope A, the prepared beds (tap 0) wide or not."""
    rng = np.random.default_rng(seed)
    out = {}
    for a in PAPER:
        e = 800 + volume_slope * a + rng.normal(size=(r, 251))
        e[:, 0] = 800 + volume_slope * a + (2.0 if narrow else 0.7) * rng.normal(size=r)
        out[factor * a] = e
    return out


def _verdicts(claims):
    return {c.id: c.verdict for c in claims}


def test_the_paper_s_numbers_make_every_claim_hold():
    v = _verdicts(judge(_summary(), _ensembles()))
    assert v == {"1": HOLDS, "2": HOLDS, "3a": HOLDS, "3b": HOLDS, "4a": HOLDS, "4b": HOLDS, "4c": HOLDS,
                 "5": HOLDS}


def test_the_opposite_numbers_make_them_fail():
    s = _summary(volume_slope=-1.0, rep_spread=(0.3, 0.4, 0.5))
    s["convergence"][repr(8.0)]["I"] = 300                   # I keeps rising from 7.5 to 8
    s["replica_ergodicity"][repr(7.9)].update(verdict="replica averages disagree (F = 5, p = 1e-5): ...",
                                              between_fraction=0.3, between_low=0.2, between_high=0.4)
    s["replica_ergodicity"][repr(4.5)].update(verdict="consistent with ergodic (p = 0.3): could detect ...",
                                              f_statistic=1.0, within_fraction=0.2)   # bounded below 0.04 sd
    for a in PAPER:                                          # I right after the k = 1 pass
        s["convergence"][repr(a)].update(I=5, I_se=0.5)
    s["convergence"][repr(8.0)].update(I=9, I_se=0.5)
    v = _verdicts(judge(s, _ensembles(narrow=False, volume_slope=-1.0)))
    assert v["1"] == FAILS and v["2"] == FAILS and v["3a"] == FAILS and v["3b"] == FAILS
    assert v["4a"] == FAILS and v["4b"] == FAILS and v["4c"] == FAILS


def test_gap_growth_within_the_intervals_cannot_be_decided_and_says_what_would():
    # spreads 0.5 > 0.4 > 0.3, each +-0.06: neighbouring intervals overlap (room 0.12 for a
    # difference of 0.1), so ~200 (0.12 / 0.1)^2 = 288 replicas would separate them
    c = {c.id: c for c in judge(_summary(spread_halfwidth=0.06), _ensembles())}["4b"]
    assert c.verdict == UNDECIDED and "0.5 [0.44, 0.56]" in c.ours
    assert c.to_decide.count("~288 replicas") == 2, c.to_decide
    # a reversal inside the intervals is not a failure, and no size is promised for it
    c = {c.id: c for c in judge(_summary(rep_spread=(0.4, 0.45, 0.3), spread_halfwidth=0.06), _ensembles())}["4b"]
    assert c.verdict == UNDECIDED and "not ordered so as measured (0.4 against 0.45 sd)" in c.to_decide


def test_consistent_without_power_is_not_ergodic():
    s = _summary()
    for a in (7.9, 8.0):     # noisy batches: F = 1 allows spreads up to ~0.46 sd, above the 0.04 sd bar
        s["replica_ergodicity"][repr(a)]["within_fraction"] = 3.0
    cl = {c.id: c for c in judge(s, _ensembles())}
    assert cl["4c"].verdict == UNDECIDED and "power" in cl["4c"].to_decide
    s["replica_ergodicity"][repr(4.5)].update(verdict="consistent with ergodic (p = 0.3): ...", f_statistic=1.0,
                                              within_fraction=3.0)     # a weak non-rejection
    c4a = {c.id: c for c in judge(s, _ensembles())}["4a"]
    assert c4a.verdict == UNDECIDED and "a gap up to" in c4a.to_decide
    assert re.search(r"~\d+ (replicas at these taps|taps per replica)", c4a.to_decide), c4a.to_decide
    assert re.search(r"~\d+ (replicas at these taps|taps per replica)", cl["4c"].to_decide), cl["4c"].to_decide
    # the same non-rejection with quiet batches bounds the gap where the paper's test would
    # reject 5 % of the time: fails
    s["replica_ergodicity"][repr(4.5)]["within_fraction"] = 0.2
    assert {c.id: c.verdict for c in judge(s, _ensembles())}["4a"] == FAILS


def test_an_early_equilibrium_step_at_a_coarse_resolution_cannot_fail_claim_2():
    s = _summary()
    for a in PAPER:                                          # I right after the k = 1 pass
        s["convergence"][repr(a)].update(I=5, I_se=0.0, eps_star=0.3)
    c = {c.id: c for c in judge(s, _ensembles())}
    assert c["2"].verdict == UNDECIDED and "cannot see the paper's slow relaxation" in c["2"].to_decide
    assert c["3b"].verdict == UNDECIDED and "eps* <=" in c["3b"].to_decide
    for a in PAPER:
        s["convergence"][repr(a)]["eps_star"] = 0.05
    assert {c.id: c.verdict for c in judge(s, _ensembles())}["2"] == FAILS


def test_unequal_replica_counts_leave_claim_3b_undecided():
    s = _summary()
    s["convergence"][repr(8.0)]["n_replicas"] = 150
    c = {c.id: c for c in judge(s, _ensembles())}["3b"]
    assert c.verdict == UNDECIDED and "same replica count" in c.to_decide


def test_claim_3a_is_the_weighted_slope_of_the_replicas_averages_over_one_window():
    # <V> = 800 + 0.004 A; each replica's average over the common window (from I(7.5) + 1 = 165,
    # the latest equilibrium step) has sd 1 / sqrt(86), so <V>'s error is ~0.0076 from 200 replicas
    ens = _ensembles(volume_slope=0.004, seed=5)
    c = {c.id: c for c in judge(_summary(volume_slope=0.004), ens)}["3a"]
    x = np.array(PAPER)
    avg = [ens[a][:, 165:].mean(axis=1) for a in PAPER]
    y = np.array([v.mean() for v in avg])
    se = np.array([v.std(ddof=1) / np.sqrt(len(v)) for v in avg])
    (slope, _), cov = np.polyfit(x, y, 1, w=1 / se, cov="unscaled")     # numpy's weighted fit
    got = re.search(r"d<V>/dA = (-?[\d.]+) ± ([\d.]+)", c.ours)
    assert got and abs(float(got[1]) - slope) < 5e-4, (c.ours, slope)
    chi2 = np.sum(((y - np.polyval(np.polyfit(x, y, 1, w=1 / se), x)) / se) ** 2) / (len(x) - 2)
    slope_se = np.sqrt(cov[0, 0]) * np.sqrt(max(1.0, chi2))
    assert abs(float(got[2]) - slope_se) < 5e-4 and "taps 165-250" in c.ours
    assert c.verdict == (HOLDS if slope > 2.78 * slope_se else UNDECIDED)
    # a slope within its errors: undecided, with the replicas at the verdict's own quantile
    flat = {a: e - 0.004 * a for a, e in ens.items()}
    c = {c.id: c for c in judge(_summary(volume_slope=0.0), flat)}["3a"]
    assert c.verdict == UNDECIDED and "replicas per amplitude" in c.to_decide


def test_the_projected_size_bounds_the_spread_at_the_median_of_the_test_itself():
    # an ergodic ensemble of 40 replicas x 10 batches with F = 1 (theta = 0): the projection says
    # how many replicas bring the bound (at 1 - 0.05 / 3) below 0.04 sd; at that size the bound of
    # the test's own statistic on simulated batch means falls below 0.04 about half the time
    from analysis.claims import _to_bound
    from analysis.replica_ergodicity import spread_bound
    e = {"f_statistic": 1.0, "within_fraction": 0.25, "replicas": 40, "batches": 10, "taps": 120}
    got = re.search(r"~(\d+) replicas at these taps", _to_bound(e, 0.04, 0.05 / 3))
    assert got, _to_bound(e, 0.04, 0.05 / 3)
    r = int(got[1])
    rng = np.random.default_rng(7)
    below = []
    for _ in range(300):
        means = rng.normal(size=(r, 10))            # batch means, sigma_batch = 1
        msb = 10 * np.var(means.mean(axis=1), ddof=1)
        msw = np.sum((means - means.mean(axis=1, keepdims=True)) ** 2) / (r * 9)
        below.append(spread_bound(msb / msw, r, 10, 0.25 * np.sqrt(msw), 0.05 / 3) < 0.04)
    assert 0.4 <= np.mean(below) <= 0.65, (r, np.mean(below))   # 300 draws: binomial sd 0.03
    # the same for more taps at these 40 replicas: batches grow to 20 and lengthen, so each batch
    # mean's sd falls as 1 / sqrt(its length); the ensemble sd (4 batch sd's here) stays
    got = re.search(r"~(\d+) taps per replica", _to_bound(e, 0.04, 0.05 / 3))
    t = int(got[1])
    b2 = min(20, int(10 * t / 120))
    sd_batch = 1 / np.sqrt((t / b2) / 12)
    below = []
    for _ in range(300):
        means = rng.normal(scale=sd_batch, size=(40, b2))
        msb = b2 * np.var(means.mean(axis=1), ddof=1)
        msw = np.sum((means - means.mean(axis=1, keepdims=True)) ** 2) / (40 * (b2 - 1))
        below.append(spread_bound(msb / msw, 40, b2, np.sqrt(msw) / 4, 0.05 / 3) < 0.04)
    assert 0.4 <= np.mean(below) <= 0.65, (t, np.mean(below))
    # and the old 1 / sqrt(R) rule's size (R (b / 0.04)^2) would not have bounded it
    b = spread_bound(1.0, 40, 10, 0.25, 0.05 / 3)
    assert math.ceil(40 * (b / 0.04) ** 2) < 0.6 * r
    # a spread measured above the target cannot be bounded below it by any size
    assert "itself above" in _to_bound({**e, "f_statistic": 3.0}, 0.04, 0.05 / 3)


def test_wide_errors_cannot_decide_and_say_what_would():
    s = _summary(i_se=80.0, edwards="linear")
    cl = {c.id: c for c in judge(s, _ensembles())}
    assert cl["3b"].verdict == UNDECIDED and "replicas" in cl["3b"].to_decide
    assert cl["2"].verdict == UNDECIDED                     # 164 - 3 is within 1.96 x 80
    assert cl["5"].verdict == UNDECIDED and "5000-10000" in cl["5"].to_decide
    # at the size where the paper's curvature is detectable, no rejection fails claim 5
    big = _summary(edwards="linear")
    for c in big["convergence"].values():
        c["n_replicas"] = 10000
    assert {c.id: c.verdict for c in judge(big, _ensembles())}["5"] == FAILS
    # narrowing hidden by too few replicas: the sd ratio's error straddles 1
    few = {a: e[:6] for a, e in _ensembles(seed=3).items()}
    c1 = judge(_summary(), few)[0]
    assert c1.verdict in (UNDECIDED, HOLDS)
    if c1.verdict == UNDECIDED:
        assert "replicas" in c1.to_decide


def test_the_amplitude_map_and_missing_amplitudes():
    v = _verdicts(judge(_summary(factor=0.8), _ensembles(factor=0.8), amplitude_factor=0.8))
    assert set(v.values()) == {HOLDS}
    s = _summary(factor=0.8)
    v = _verdicts(judge(s, _ensembles(factor=0.8), amplitude_factor=1.0))   # forgot the map:
    assert v["4a"] == NOT_RUN and v["4c"] == NOT_RUN      # 4.5, 6.5, 7.5, 7.9, 8 are not in 3.6 ... 6.4


def test_a_real_summary_is_judged_and_tabulated():
    rng = np.random.default_rng(1)
    ens = {a: 50 + 0.1 * a + ar1(rng, (60, 40), 0.5) for a in (4.5, 6.0, 8.0)}
    d = VolumeData(source="x", measure="volume", amplitudes=list(ens), ensembles=ens)
    summary, _ = analyze(d, K=10, bootstrap=20)
    claims = judge(copy.deepcopy(summary), ens)
    assert [c.id for c in claims] == ["1", "2", "3a", "3b", "4a", "4b", "4c", "5"]
    assert all(c.verdict in (HOLDS, FAILS, UNDECIDED, NOT_RUN) for c in claims)
    md = claims_markdown(claims)
    assert md.count("\n") == len(claims) + 1 and "**" in md


def test_an_invariant_shape_seen_only_coarsely_does_not_make_claim_1_hold():
    s = _summary()
    s["convergence"][repr(6.0)]["eps_star"] = 0.3
    c = judge(s, _ensembles())[0]
    assert c.verdict == UNDECIDED and "seen only at eps* = 0.3" in c.to_decide


def test_the_gap_bar_is_where_the_paper_s_own_test_rejects_five_percent_of_the_time():
    # the paper's Fig. 4 test: KS at 99 % between 1000 trajectory values whose mean sits
    # mu ~ N(0, sigma_r) off the ensemble's and 2000 ensemble values; at PAPER_GAP_BAR_SD it
    # must reject ~5 % of the time (400 ensembles: binomial sd 1.1 %; 0.02-0.09 is -2.7/+3.6 sd)
    from analysis.claims import PAPER_GAP_BAR_SD
    from analysis.ks import eps_star, ks_distance
    rng = np.random.default_rng(20120601)
    eps = float(eps_star(1000, 2000, 0.01, "paper"))
    hits = [ks_distance(rng.normal(rng.normal(0, PAPER_GAP_BAR_SD), 1, 1000), rng.normal(0, 1, 2000)) > eps
            for _ in range(400)]
    assert 0.02 <= np.mean(hits) <= 0.09


def test_missing_or_nan_fields_leave_claims_undecided_without_crashing():
    s = _summary()
    for a in PAPER:
        s["convergence"][repr(a)]["eps_star"] = float("nan")
    for e in s["replica_ergodicity"].values():
        e.pop("within_fraction")
    s["replica_ergodicity"][repr(4.5)]["verdict"] = "consistent with ergodic (p = 0.3): ..."
    c = {c.id: c for c in judge(s, _ensembles())}
    assert c["1"].verdict == UNDECIDED and c["2"].verdict in (UNDECIDED, HOLDS) and c["3b"].verdict == UNDECIDED
    assert c["4a"].verdict == UNDECIDED and "n/a" in c["4a"].to_decide and c["4c"].verdict == UNDECIDED


def test_claim_4b_is_not_judged_from_a_replica_test_that_could_not_tell():
    s = _summary()
    s["replica_ergodicity"][repr(6.5)]["verdict"] = "cannot tell: the replicas still drift within the 200 taps"
    c = {c.id: c for c in judge(s, _ensembles())}["4b"]
    assert c.verdict == UNDECIDED and "cannot tell" in c.to_decide


def test_the_finite_size_table_puts_the_verdicts_side_by_side_and_names_every_setup_difference():
    from analysis.claims import Claim, finite_size_markdown

    a = [Claim("1", "narrows", "Fig. 1", "", HOLDS), Claim("3a", "<V> grows", "Fig. 3", "", FAILS)]
    b = [Claim("1", "narrows", "Fig. 1", "", NOT_RUN), Claim("3a", "<V> grows", "Fig. 3", "", HOLDS)]
    setups = {"N = 250": {"system": {"n_particles": 250}, "tapping": {"taps": 250}, "amplitude factor": 0.8,
                          "name": "x"},
              "N = 1000": {"system": {"n_particles": 1000}, "tapping": {"taps": 80}, "amplitude factor": 1.0,
                           "name": "y"}}
    md = finite_size_markdown({"N = 250": a, "N = 1000": b}, setups)
    assert "| 3a | <V> grows | **fails** | **holds** |" in md and "| 1 | narrows | **holds** | **not run** |" in md
    assert "- tapping.taps: N = 250 250, N = 1000 80" in md and "- amplitude factor:" in md and "name" not in md
    same = finite_size_markdown({"a": a, "b": a}, {"a": {"k": 1}, "b": {"k": 1}})
    assert "share every setting" in same


def test_no_invariant_shape_within_the_run_is_a_finite_window_not_a_failure():
    s = _summary()
    s["convergence"][repr(6.0)].update(converged=False, verdict="never converges", taps=250)
    c = judge(s, _ensembles())[0]
    assert c.verdict == UNDECIDED and "within the run's 250 taps: a longer run" in c.to_decide
    # a histogram that widens is the opposite, whatever the convergence test says
    assert judge(s, _ensembles(narrow=False))[0].verdict == FAILS


def test_much_later_needs_taps_as_well_as_a_factor():
    s = _summary()
    for a in PAPER:                       # the k = 1 pass at tap 0, I = 6 +- 0.5: 6 > 3 x 1, yet only 6 taps on
        s["convergence"][repr(a)].update(first_k1_below=0, I=6, I_se=0.5)
    c = {c.id: c for c in judge(s, _ensembles())}["2"]
    assert c.verdict == FAILS and "10 taps after it" in c.claim
    for a in PAPER:
        s["convergence"][repr(a)].update(I=40)
    assert {c.id: c.verdict for c in judge(s, _ensembles())}["2"] == HOLDS


def test_a_resolved_spread_below_the_bar_does_not_fail_claim_4c():
    s = _summary()
    s["replica_ergodicity"][repr(8.0)].update(verdict="replica averages disagree (F = 2, p = 1e-3): their spread "
                                              "is 0.03 ensemble sd over 200 taps", between_fraction=0.03,
                                              between_low=0.01, between_high=0.05)
    c = {c.id: c for c in judge(s, _ensembles())}["4c"]
    assert c.verdict == UNDECIDED and "not bounded above 0.04 sd" in c.to_decide
    s["replica_ergodicity"][repr(8.0)].update(between_fraction=0.1, between_low=0.06, between_high=0.14)
    assert {c.id: c.verdict for c in judge(s, _ensembles())}["4c"] == FAILS


def test_a_run_of_two_of_the_paper_s_amplitudes_shows_its_replica_tests_under_a_claim_not_run():
    s = _summary()
    keep = [repr(4.5), repr(8.0)]
    s["amplitudes"] = [4.5, 8.0]
    s["convergence"] = {k: v for k, v in s["convergence"].items() if k in keep}
    s["replica_ergodicity"] = {k: v for k, v in s["replica_ergodicity"].items() if k in keep}
    ens = {a: e for a, e in _ensembles().items() if a in (4.5, 8.0)}
    c = {c.id: c for c in judge(s, ens)}
    assert c["4a"].verdict == NOT_RUN and c["4a"].paper == "Fig. 4 (tested across the replicas)"
    assert "A = 4.5: replica averages disagree" in c["4a"].ours and "A = 6.5: not run" in c["4a"].ours
    assert c["3a"].verdict == HOLDS                         # two amplitudes: the slope's sign

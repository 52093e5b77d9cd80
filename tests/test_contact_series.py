"""The contact-time series and its extrapolation to t_c -> 0 (analysis.extrapolation,
validation.contact_series, and the t_c section of ``tapsuite compare``)."""

import json
import math

import numpy as np
import pytest
from scipy import stats

from analysis.extrapolation import paired_extrapolation
from analysis.store import ResultsStore
from validation.compare import write_comparisons
from validation.contact_series import contact_time_series, series_markdown

TCS = (1e-2, 3e-3, 1e-3)


def test_intercept_is_the_least_squares_line_of_the_means():
    # unweighted least squares is linear in the data: the mean of per-replica intercepts is
    # the intercept of the line through the per-t_c means (scipy.stats.linregress)
    rng = np.random.default_rng(11)
    y = 0.60 + 2.0 * np.array(TCS)[:, None] + rng.normal(0, 0.01, (3, 25))
    ref = rng.normal(0.59, 0.01, 25)
    fit = paired_extrapolation(TCS, y, ref)
    lr = stats.linregress(TCS, y.mean(axis=1))
    assert fit.value == pytest.approx(lr.intercept, rel=1e-12)
    assert fit.slope == pytest.approx(lr.slope, rel=1e-10)
    assert fit.difference == pytest.approx(lr.intercept - ref.mean(), rel=1e-10)
    assert fit.n == 25 and len(fit.differences) == 3


def test_error_covers_the_truth_at_the_stated_rate():
    # shared per-replica noise (the same bed in every engine and at every t_c) makes the
    # paired error smaller than independent error bars would say; its coverage must still be
    # right: over 2000 synthetic studies the 2 sigma interval holds the true difference
    # (0.004) in 95 % +- 1.5 % (2000 trials: binomial sd 0.5 %, and the t-distribution of
    # 20 replicas widens 2 sigma's 95.4 % to ~94 %)
    rng = np.random.default_rng(5)
    x = np.array(TCS)
    hits, ses, indep = 0, [], []
    for _ in range(2000):
        bed = rng.normal(0.0, 0.02, 20)                      # the replica's own packing
        y = 0.604 + 1.5 * x[:, None] + bed + rng.normal(0, 0.003, (3, 20))
        ref = 0.600 + bed + rng.normal(0, 0.003, 20)
        f = paired_extrapolation(x, y, ref)
        hits += abs(f.difference - 0.004) <= 2 * f.difference_se
        ses.append(f.difference_se)
        indep.append(math.hypot(f.value_se, ref.std(ddof=1) / math.sqrt(20)))
    assert 0.925 <= hits / 2000 <= 0.965
    assert np.median(ses) < 0.5 * np.median(indep)        # pairing is what buys the precision


def test_line_check_sees_a_bent_series_and_passes_a_straight_one():
    rng = np.random.default_rng(2)
    x = np.array(TCS)
    noise = rng.normal(0, 1e-4, (3, 30))
    straight = paired_extrapolation(x, 0.6 + 3.0 * x[:, None] + noise)
    bent = paired_extrapolation(x, 0.6 + 3e4 * x[:, None] ** 2 + noise)   # 3e4 x^2: 3 at x = 1e-2
    assert straight.line_fits is True and bent.line_fits is False
    assert math.isnan(straight.difference)                                 # no reference given
    two = paired_extrapolation(x[:2], 0.6 + noise[:2])
    assert two.line_fits is None


@pytest.mark.parametrize("x, y, ref, match", [
    ([1e-2], np.ones((1, 5)), None, "at least two abscissae"),
    ([1e-2, 1e-2], np.ones((2, 5)), None, "distinct"),
    ([1e-2, 1e-3], np.ones((3, 5)), None, "shape"),
    ([1e-2, 1e-3], np.ones((2, 5)), np.ones(4), "one value per replica"),
    ([1e-2, 1e-3], np.array([[1.0, np.nan], [1.0, 1.0]]), None, "at least two replicas"),
])
def test_bad_series_is_named(x, y, ref, match):
    with pytest.raises(ValueError, match=match):
        paired_extrapolation(x, y, ref)


def _store(path, engine, tc, volumes, seeds, done=None, **table):
    amps = sorted(volumes)
    reps, taps1 = volumes[amps[0]].shape
    meta = None if tc is None else {engine: {"contact_time": tc, "stiffness": 1.0 / tc ** 2.5, "restitution": 0.5,
                                             **table}}
    with ResultsStore.create(path, scene_text="# test\n", engine=engine, engine_version="0", amplitudes=amps,
                             replicas=reps, taps=taps1 - 1, seeds=seeds, n_particles=30,
                             box_lengths=(4.0, 4.0), metadata=meta) as st:
        for a in amps:
            k = done.get(a, reps) if isinstance(done, dict) else (reps if done is None else done)
            for r in range(k):
                st.write_replica(a, r, volumes=volumes[a][r], bulk_volumes=0.9 * volumes[a][r],
                                 kinetic_energy=np.zeros(taps1), events=np.zeros(taps1, np.int64))
    return path


def _linear_series(tmp_path, seed, *, offset=0.0, noise=1e-4):
    """EDMD and a LAMMPS series on 12 shared seeds at A = 4.5, 6, 8 whose phi lies 1.5 t_c
    below the reference's (0.015 at t_c = 1e-2), plus ``offset``, plus noise."""
    rng = np.random.default_rng(seed)
    seeds = np.arange(12, dtype=np.uint64)
    nv = 30 * math.pi / 6
    base = {a: 40.0 + a + rng.normal(0, 0.5, (12, 5)) for a in (4.5, 6.0, 8.0)}
    ref = _store(tmp_path / "edmd.h5", "edmd", None, base, seeds)
    dem = [_store(tmp_path / f"lammps-{tc:g}.h5", "lammps", tc,
                  {a: nv / (nv / v - 1.5 * tc + offset + rng.normal(0, noise, v.shape)) for a, v in base.items()},
                  seeds) for tc in TCS]
    return ref, dem


def test_compare_reports_the_series_and_its_limit(tmp_path):
    # DEM packings that approach the reference's linearly in t_c: the extrapolated paired
    # difference must come out ~0 within its error, far closer than the softest t_c's, with a
    # straight line and the verdict holding
    ref, dem = _linear_series(tmp_path, 8)
    series = contact_time_series(ref, dem, tail=2)
    assert len(series) == 1
    s = series[0]
    assert s["contact_times"] == list(TCS) and s["paired_seeds"] == 12
    assert s["differing_settings"] == {}                   # the stiffness follows from t_c
    for r in s["rows"]:
        assert abs(r["extrapolated"]) <= 3 * r["extrapolated_se"]
        assert r["extrapolated_se"] < 0.2 * abs(r["differences"][0])
        assert r["line_fits"] is True and r["state"] == "consistent"
        # the straight data reject the other two models' curvature: only p = 1 is admitted
        assert r["models"]["1"]["admitted"] and r["models"]["1"]["equivalent"]
        assert not r["models"]["0.5"]["admitted"] and not r["models"]["1.667"]["admitted"]
        assert r["dropped"] == 0
    assert all(v["status"] == "holds" for v in s["verdicts"])

    summary = write_comparisons([ref] + dem, tmp_path / "cmp", tail=2)
    assert summary["contact_time_series"][0]["engine"] == "lammps"
    md = (tmp_path / "cmp" / "comparisons.md").read_text()
    assert "contact-time series against edmd" in md and "t_c -> 0, p = 1" in md and "agrees" in md
    assert (tmp_path / "cmp" / "contact_series_lammps_volume.png").stat().st_size > 1000
    on_disk = json.loads((tmp_path / "cmp" / "comparisons.json").read_text())
    assert on_disk["contact_time_series"][0]["rows"][0]["n"] == 12


def test_a_dem_leg_that_does_not_converge_fails(tmp_path):
    # soft spheres that stay 1 % looser whatever the stiffness: neither the stiffest t_c nor
    # the extrapolation reaches the reference, and the verdict says so
    rng = np.random.default_rng(9)
    seeds = np.arange(10, dtype=np.uint64)
    base = {6.0: 45.0 + rng.normal(0, 0.3, (10, 4))}
    ref = _store(tmp_path / "edmd.h5", "edmd", None, base, seeds)
    dem = [_store(tmp_path / f"l{k}.h5", "lammps", tc, {6.0: 1.01 * base[6.0] + rng.normal(0, 0.01, (10, 4))}, seeds)
           for k, tc in enumerate(TCS[:2])]
    (s,) = contact_time_series(ref, dem)
    assert all(v["status"] == "fails" for v in s["verdicts"])
    assert all(r["state"] == "beyond" for r in s["rows"])


def test_noise_wider_than_the_resolution_is_cannot_tell_with_the_replicas_that_would_tell(tmp_path):
    # the engines' measured spread (per-replica phi sd ~0.004, uncorrelated between engines
    # after the first tap) at 10 replicas: a true 0.3 % offset is neither confirmed nor
    # excluded, and the verdict must say so, with the size that would decide
    rng = np.random.default_rng(21)
    seeds = np.arange(10, dtype=np.uint64)
    nv = 30 * math.pi / 6
    phi = 0.5
    ref = _store(tmp_path / "edmd.h5", "edmd", None, {6.0: nv / (phi + rng.normal(0, 0.004, (10, 4)))}, seeds)
    dem = [_store(tmp_path / f"l{k}.h5", "lammps", tc, {6.0: nv / (phi * 1.003 + rng.normal(0, 0.004, (10, 4)))},
                  seeds) for k, tc in enumerate(TCS)]
    (s,) = contact_time_series(ref, dem, tail=2)
    r = next(x for x in s["rows"] if x["measure"] == "volume")
    assert r["state"] == "unresolved" and r["replicas_to_resolve"] > 20
    v = next(x for x in s["verdicts"] if "(V)" in x["claim"])
    assert v["status"] == "cannot tell" and v["holds"] is None and "replicas for 80 % power" in v["detail"]


def test_the_window_is_the_series_common_taps(tmp_path):
    # a 6-tap reference against 3-tap DEM stores: every store is averaged over taps 2-3; the
    # reference's taps 4-6 (here far off) must not enter
    seeds = np.arange(6, dtype=np.uint64)
    ref_v = np.full((6, 7), 45.0)
    ref_v[:, 4:] = 60.0
    ref = _store(tmp_path / "edmd.h5", "edmd", None, {6.0: ref_v}, seeds)
    dem = [_store(tmp_path / f"l{k}.h5", "lammps", tc, {6.0: np.full((6, 4), 45.0) + 1e-3 * np.arange(6)[:, None]},
                  seeds) for k, tc in enumerate(TCS[:2])]
    (s,) = contact_time_series(ref, dem, tail=2)
    r = next(x for x in s["rows"] if x["measure"] == "volume")
    nv = 30 * math.pi / 6
    assert r["phi_reference"] == pytest.approx(nv / 45.0, rel=1e-12)


def test_one_contact_time_is_no_series(tmp_path):
    seeds = np.arange(4, dtype=np.uint64)
    base = {6.0: np.full((4, 3), 45.0)}
    ref = _store(tmp_path / "edmd.h5", "edmd", None, base, seeds)
    one = _store(tmp_path / "l.h5", "lammps", 1e-2, base, seeds)
    assert contact_time_series(ref, [one]) == []
    twin = _store(tmp_path / "l2.h5", "lammps", 1e-2, base, seeds)
    with pytest.raises(ValueError, match="share a contact time"):
        contact_time_series(ref, [one, twin, _store(tmp_path / "l3.h5", "lammps", 1e-3, base, seeds)])


def test_a_series_still_running_reports_what_it_waits_for(tmp_path):
    # the stiffest store has finished 2 of 6 replicas: no fit (MIN_PAIRS = 3), no verdict, no
    # empty figure, but a pending row per measure with every store's count
    seeds = np.arange(6, dtype=np.uint64)
    base = {6.0: 45.0 + np.arange(6)[:, None] * 0.1 + np.zeros((6, 4))}
    ref = _store(tmp_path / "edmd.h5", "edmd", None, base, seeds)
    dem = [_store(tmp_path / "l0.h5", "lammps", 1e-2, base, seeds),
           _store(tmp_path / "l1.h5", "lammps", 3e-3, base, seeds, done=2)]
    (s,) = contact_time_series(ref, dem, tail=2)
    assert s["rows"] == [] and s["verdicts"] == []
    assert [p["complete"] for p in s["pending"]] == [[6, 6, 2], [6, 6, 2]]
    write_comparisons([ref] + dem, tmp_path / "cmp", tail=2)
    md = (tmp_path / "cmp" / "comparisons.md").read_text()
    assert "pending: complete replicas 6, 6, 2" in md and "no verdict" in md
    assert not list((tmp_path / "cmp").glob("contact_series_*.png"))


def test_a_measurement_setting_is_listed_apart_from_the_contact(tmp_path):
    # overlap sampling changes no trajectory: a series whose stores differ in it (and in a
    # real contact setting) lists the two apart
    seeds = np.arange(4, dtype=np.uint64)
    base = {6.0: 45.0 + np.arange(4)[:, None] * 0.1 + np.zeros((4, 3))}
    ref = _store(tmp_path / "edmd.h5", "edmd", None, base, seeds)
    dem = [_store(tmp_path / "l0.h5", "lammps", 1e-2, base, seeds, overlap_check_every=1, neighbor_skin=0.3),
           _store(tmp_path / "l1.h5", "lammps", 3e-3, base, seeds, overlap_check_every=2, neighbor_skin=0.4)]
    (s,) = contact_time_series(ref, dem, tail=2)
    assert s["differing_settings"] == {"neighbor_skin": [0.3, 0.4]}
    assert s["differing_diagnostics"] == {"overlap_check_every": [1, 2]}


def _constant_offsets(tmp_path, name, z_over_se, amps, n=10):
    """Stores whose paired phi differences are the same at both t_c, with mean / se = z."""
    seeds = np.arange(n, dtype=np.uint64)
    nv = 30 * math.pi / 6
    noise = np.linspace(-1.0, 1.0, n)
    noise -= noise.mean()
    se = noise.std(ddof=1) / math.sqrt(n)
    d = (z_over_se * se + noise) * 1e-2     # phi differences ~5e-3, beyond the 0.3 % (1.5e-3) of phi = 0.5
    phi = {a: np.full((n, 4), 0.5) for a in amps}
    ref = _store(tmp_path / f"{name}-edmd.h5", "edmd", None, {a: nv / v for a, v in phi.items()}, seeds)
    dem = [_store(tmp_path / f"{name}-l{k}.h5", "lammps", tc, {a: nv / (v + d[:, None]) for a, v in phi.items()},
                  seeds) for k, tc in enumerate(TCS[:2])]
    return ref, dem


def test_a_difference_at_one_of_several_amplitudes_must_pass_the_bonferroni_bound(tmp_path):
    # d / se = 2.5 lies above the one-test t (2.26 at 9 degrees of freedom) but below the
    # Bonferroni bound over three amplitudes (2.93): three amplitudes say "unresolved", one
    # amplitude alone detects the difference; d = 5e-3 against a tolerance of 1.5e-3 is not
    # shown beyond it at that error (|d| - t se = 0.5e-3), so the claim cannot be told
    ref, dem = _constant_offsets(tmp_path, "three", 2.5, (4.5, 6.0, 8.0))
    (s,) = contact_time_series(ref, dem, tail=2)
    assert all(r["state"] == "unresolved" for r in s["rows"])
    assert all(r["t_bonferroni"] == pytest.approx(stats.t.ppf(1 - 0.025 / 3, 9)) for r in s["rows"])
    ref, dem = _constant_offsets(tmp_path, "one", 2.5, (6.0,))
    (s,) = contact_time_series(ref, dem, tail=2)
    assert all(r["state"] == "differs" and r["replicas_to_resolve"] > 10 for r in s["rows"])
    assert all(v["status"] == "cannot tell" and "difference detected" in v["detail"] for v in s["verdicts"])
    # eight standard errors (d = 1.6e-2): beyond the tolerance even after the correction
    ref, dem = _constant_offsets(tmp_path, "far", 8.0, (4.5, 6.0, 8.0))
    (s,) = contact_time_series(ref, dem, tail=2)
    assert all(r["state"] == "beyond" for r in s["rows"])
    assert all(v["status"] == "fails" and "beyond 0.3 %" in v["detail"] for v in s["verdicts"])


def test_the_replicas_to_tell_give_the_equivalence_test_its_power():
    # with a true difference of 0 and the returned n, |d| + t se <= tol must hold in ~80 % of
    # samples (normal d, se shrinking as 1/sqrt(n)); a mistaken n (t se / tol)^2 gives ~0 %
    from validation.contact_series import replicas_for_power
    rng = np.random.default_rng(4)
    n0, se0, tol = 10, 0.004, 0.0015
    n = replicas_for_power(n0, se0, tol)
    assert n > n0 * (stats.t.ppf(0.975, n0 - 1) * se0 / tol) ** 2      # more than "t se = tol" needs
    se = se0 * math.sqrt(n0 / n)
    d = rng.normal(0.0, se, 20000)
    power = np.mean(np.abs(d) + stats.t.ppf(0.975, n - 1) * se <= tol)
    assert 0.78 <= power <= 0.86


def test_a_measure_cannot_hold_while_an_amplitude_is_pending(tmp_path):
    # every finished amplitude agrees, but A = 8 has 2 replicas at the stiffest contact
    seeds = np.arange(10, dtype=np.uint64)
    base = {a: 45.0 + np.zeros((10, 4)) + np.arange(10)[:, None] * 0.01 for a in (6.0, 8.0)}
    ref = _store(tmp_path / "edmd.h5", "edmd", None, base, seeds)
    dem = [_store(tmp_path / "l0.h5", "lammps", 1e-2, base, seeds),
           _store(tmp_path / "l1.h5", "lammps", 3e-3, base, seeds, done={8.0: 2})]
    (s,) = contact_time_series(ref, dem, tail=2)
    assert [r["state"] for r in s["rows"]] == ["consistent", "consistent"]
    assert all(v["status"] == "cannot tell" and "pending" in v["detail"] for v in s["verdicts"])


def test_fewer_than_ten_pairs_give_a_provisional_row_and_no_verdict(tmp_path):
    ref, dem = _constant_offsets(tmp_path, "few", 8.0, (6.0,), n=6)
    (s,) = contact_time_series(ref, dem, tail=2)
    assert all(r["state"] == "provisional" for r in s["rows"])
    assert all(v["status"] == "cannot tell" and "provisional" in v["detail"] for v in s["verdicts"])


def test_the_pooled_series_is_the_per_pair_mean_over_the_amplitudes(tmp_path):
    # pooling is linear: the per-pair mean over A extrapolated must equal the mean over A of
    # each amplitude's extrapolation (same pairs), and its error comes from the per-pair spread
    ref, dem = _linear_series(tmp_path, 9, offset=0.002, noise=1e-3)
    s = contact_time_series(ref, dem, tail=2)[0]
    for meas in ("volume", "bulk_volume"):
        p, rows = s["pooled"][meas], [r for r in s["rows"] if r["measure"] == meas]
        assert p["n"] == 12 and p["amplitudes"] == 3
        assert p["extrapolated"] == pytest.approx(np.mean([r["extrapolated"] for r in rows]), rel=1e-9)
        assert p["stiffest"] == pytest.approx(np.mean([r["differences"][-1] for r in rows]), rel=1e-9)
        assert p["extrapolated"] == pytest.approx(0.002, abs=4 * p["extrapolated_se"])
    md = "\n".join(series_markdown([s]))
    assert "pooled over the 3 amplitudes, pair by pair (V, 12 pairs)" in md

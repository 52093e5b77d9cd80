"""Sleeping spheres and the settled state (edmd/settling.py, edmd/src/sleep.cpp).

References are independent of the engine's code paths: a dense-sampling root search for
the static-contact quartic, numpy.roots for a drop onto a sleeper, scipy's non-negative
least squares for the mechanical support of every sleeper, and a k-d tree for overlaps.
"""
import math

import numpy as np
import pytest
from scipy.optimize import nnls
from scipy.spatial import cKDTree

from edmd import Restitution, Simulation, SleepRule, _core
from edmd.protocol import prepare_bed, run_taps
from edmd.settling import Converged, FixedInterval, Sleeping

POWER = Restitution("power", e0=0.5, u0=1.0, p=2.0)


def first_entry(d, w, h, tau0, horizon=30.0, samples=240_001):
    """First tau >= tau0 where |d + w tau - h tau^2 z| drops to 1, by dense sampling + bisection."""
    d, w = np.asarray(d, float), np.asarray(w, float)

    def f(t):
        t = np.asarray(t, float)
        r = d[:, None] + w[:, None] * t - np.array([0, 0, h])[:, None] * t ** 2
        return np.sum(r * r, axis=0) - 1.0

    t = np.linspace(tau0, tau0 + horizon, samples)
    v = f(t)
    if v[0] <= 0 and f(tau0 + 1e-9)[()] < v[0]:
        return tau0
    hit = np.nonzero((v[:-1] > 0) & (v[1:] <= 0))[0]
    if hit.size == 0:
        return math.inf
    a, b = t[hit[0]], t[hit[0] + 1]
    for _ in range(80):
        m = 0.5 * (a + b)
        a, b = (m, b) if f(m) > 0 else (a, m)
    return a


def test_static_contact_matches_a_brute_force_root_search():
    # Random approaches of a moving sphere to a static one under gravity, including grazes,
    # ones that never meet and ones that rise first and meet on the way down. Tolerance
    # 1e-7: the reference brackets its root on a 1.25e-4 grid and bisects to ~1e-12, but a
    # graze (double root) is only determined to ~sqrt(rounding) by either method.
    rng = np.random.default_rng(7)
    checked = hits = 0
    for _ in range(200):
        d = rng.uniform(-2.0, 2.0, 3)
        if np.linalg.norm(d) < 1.0:
            continue
        w = rng.normal(0, 1.0, 3) - 0.5 * d  # mostly towards the static sphere, some away
        h = 0.5
        got = _core.static_contact(d.tolist(), w.tolist(), h, 0.0)
        want = first_entry(d, w, h, 0.0)
        if math.isinf(want):
            assert math.isinf(got) or got > 30.0, (d, w, got)
        else:
            assert got == pytest.approx(want, abs=1e-7), (d, w, got, want)
            hits += 1
        checked += 1
    assert checked > 120 and hits > 40


def test_static_contact_collides_now_only_when_overlapping_and_approaching():
    # at contact, at rest, the static sphere below: gravity pulls it in -> contact now
    assert _core.static_contact([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.5, 0.0) == 0.0
    # at contact, moving away upwards: the next contact is on the way back, at tau = 2 v / g
    assert _core.static_contact([0.0, 0.0, 1.0], [0.0, 0.0, 0.3], 0.5, 0.0) == pytest.approx(0.6, rel=1e-12)
    # level with it, at rest, side by side: gravity slides it past, never in
    assert math.isinf(_core.static_contact([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.5, 0.0))


def drop_on_a_sleeper(offset_x: float, height: float):
    """Sphere 0 asleep on the wall; sphere 1 released at rest above it, offset sideways."""
    pos = np.array([[2.0, 2.0, 0.5], [2.0 + offset_x, 2.0, 0.5 + height]])
    sim = Simulation(pos, np.zeros((2, 3)), (6.0, 6.0, None), wall=True, gravity=1.0, restitution=POWER,
                     sleep=SleepRule(speed=0.05, wake=1e3, gap=0.01), asleep=np.array([1, 0], np.uint8))
    return sim


def test_a_drop_onto_a_sleeper_hits_at_the_analytic_time_and_bounces_off_a_fixed_sphere():
    x, hgt = 0.6, 2.0
    sim = drop_on_a_sleeper(x, hgt)
    sim.record_events(4)
    sim.advance(2.5)
    t, kij = sim.event_log()
    assert kij[0].tolist() == [1, 1, 0]  # a pair event of 1 against the sleeper 0
    # contact when x^2 + (hgt - t^2/2)^2 = 1 on the way down: t = sqrt(2 (hgt - sqrt(1 - x^2)))
    want = math.sqrt(2.0 * (hgt - math.sqrt(1.0 - x * x)))
    assert t[0] == pytest.approx(want, rel=1e-12)
    # the sleeper did not move (infinite mass for gentle hits, wake speed 1e3)
    assert np.array_equal(sim.positions[0], [2.0, 2.0, 0.5])
    assert np.array_equal(sim.velocities[0], [0.0, 0.0, 0.0])


def test_a_hard_hit_wakes_the_sleeper_and_everything_resting_on_it():
    # a column of two sleepers on the wall; a third sphere strikes the bottom one sideways
    pos = np.array([[3.0, 3.0, 0.5], [3.0, 3.0, 1.5], [1.5, 3.0, 0.5]])
    vel = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    sim = Simulation(pos, vel, (8.0, 8.0, None), wall=True, gravity=1.0, restitution=POWER,
                     sleep=SleepRule(), asleep=np.array([1, 1, 0], np.uint8))
    sim.advance(0.3)
    counts = sim.event_counts
    assert counts["wake"] == 2  # the struck sphere and the one on top of it
    assert sim.velocities[0][0] > 0.5  # the struck sphere moves off
    assert sim.positions[1][2] < 1.5  # its load falls instead of floating


def support_residual(pos, lx, ly, i, gap):
    """How far gravity is from the cone of contact normals of sphere i (0 = held): NNLS."""
    d = pos[i] - pos
    d[:, 0] -= lx * np.round(d[:, 0] / lx)
    d[:, 1] -= ly * np.round(d[:, 1] / ly)
    r = np.linalg.norm(d, axis=1)
    r[i] = np.inf
    near = r <= 1.0 + gap
    if not near.any():
        return 1.0
    normals = (d[near] / r[near, None]).T
    _, res = nnls(normals, np.array([0.0, 0.0, 1.0]))
    return res


@pytest.fixture(scope="module")
def settled_bed():
    rule = Sleeping(SleepRule())
    bed = prepare_bed(250, 0.2, restitution=POWER, settle_time=80.0, seed=3, settling=rule)
    series = run_taps(bed, 6.0, taps=2, interval=80.0, settling=rule)
    return bed, series


def test_a_settled_bed_is_static_overlap_free_and_every_sphere_is_held(settled_bed):
    bed, series = settled_bed
    assert bed.awake == 0 and np.all(series.settled == 1)
    assert bed.kinetic_energy == 0.0 and np.all(series.kinetic_energy == 0.0)
    assert np.all(series.settle_times[1:] < 80.0)
    pos = np.array(bed.positions)
    lx, ly, _ = bed.box
    # no overlaps beyond rounding (k-d tree over the periodic images)
    tree = cKDTree(np.column_stack([np.mod(pos[:, 0], lx), np.mod(pos[:, 1], ly), pos[:, 2]]),
                   boxsize=[lx, ly, 1e6])
    assert len(tree.query_pairs(1.0 - 1e-9)) == 0
    assert pos[:, 2].min() >= 0.5 - 1e-12
    # every sphere off the wall is held by its contacts within the gap (residual ~ 0), except
    # the jammed ones the chatter rule froze, which are few
    gap = SleepRule().gap
    free = [i for i in range(len(pos)) if pos[i, 2] - 0.5 > gap and support_residual(pos, lx, ly, i, gap) > 1e-6]
    assert len(free) <= 0.02 * len(pos), free
    # a static bed stays put: advancing it changes nothing
    v = bed.volume
    assert bed.advance(10.0) == 0 and bed.volume == v


def test_the_converged_rule_measures_what_a_five_times_longer_plain_wait_measures():
    """The default rule against the no-shortcut reference on three small beds (N = 120, A = 2):
    the plain engine run in the rule's own steps is the rule's trajectory, bitwise, up to its
    stop; waited 5x as long, the same bed's V and bulk volume have moved by less than the
    0.3 % tolerance of docs/settling.md (whose study measures it on ensembles)."""
    rule = Converged()
    for seed in (1, 2, 3):
        bed = prepare_bed(120, 0.2, restitution=POWER, settle_time=150.0, seed=seed, settling=rule)
        bed.tap(2.0, 1.0)
        plain = Simulation.from_state(bed.state(), box=bed.box, wall=True, gravity=1.0, restitution=POWER)
        seen = rule.settle(bed, 150.0)
        assert seen.settled and seen.elapsed >= rule.window
        steps = int(round(seen.elapsed / rule.check_every))
        for _ in range(steps):
            plain.advance(rule.check_every)
        assert (plain.volume, plain.bulk_volume) == (bed.volume, bed.bulk_volume)  # the same trajectory
        for _ in range(4 * steps):
            plain.advance(rule.check_every)
        assert bed.bulk_volume == pytest.approx(plain.bulk_volume, rel=3e-3)
        assert bed.volume == pytest.approx(plain.volume, rel=3e-3)


def test_the_converged_rule_reports_a_bed_that_never_settles_within_the_cap():
    bed = prepare_bed(120, 0.2, restitution=POWER, settle_time=5.0, seed=4)
    bed.tap(4.5, 1.0)
    seen = Converged(check_every=1.0, window=2.0, tolerance=1e-9).settle(bed, 6.0)
    assert not seen.settled and seen.elapsed == 6.0
    with pytest.raises(ValueError, match="longer than the interval cap"):
        Converged(window=20.0).settle(bed, 10.0)


def test_a_sphere_pinched_between_two_sleepers_neither_loops_nor_overlaps():
    # two sleepers 1.99999 apart on the wall and a sphere squeezed between them, moving
    # across the gap: zero-time reflections must end (elastic billiard or the jam rule)
    lx = 8.0
    # the gap between them is 0.99999 wide: the third sphere, just outside both, heads into it
    pos = np.array([[2.0, 4.0, 0.5], [2.0 + 1.99999, 4.0, 0.5], [2.0 + 0.999995, 4.0 - 0.0035, 0.5]])
    assert np.all(np.linalg.norm(pos[2] - pos[:2], axis=1) > 1.0)
    vel = np.array([[0, 0, 0], [0, 0, 0], [0.0, 0.3, 0.0]], float)
    sim = Simulation(pos, vel, (lx, lx, None), wall=True, gravity=1.0, restitution=POWER,
                     sleep=SleepRule(wake=1e3), asleep=np.array([1, 1, 0], np.uint8))
    sim.record_events(10_000)
    sim.advance(20.0)  # no CollapseError (zero-time loop) on the way
    t, kij = sim.event_log()
    assert np.sum(kij[:, 0] == 1) >= 2  # it met the pinch
    assert sim.time == 20.0 and sim.max_overlap < 1e-9
    assert np.linalg.norm(sim.velocities[2]) <= 0.3 + 1e-12  # and gained no energy


def test_state_round_trips_the_sleepers_and_a_restored_bed_continues_bitwise():
    bed = prepare_bed(120, 0.2, restitution=POWER, settle_time=60.0, seed=5, settling=Sleeping(SleepRule()))
    bed.tap(2.0, 1.0)
    bed.advance(16.0)  # mid-settling: some asleep, some not (all sleep by ~23)
    state = bed.state()
    assert 0 < int(state["asleep"].sum()) < 120
    a = Simulation.from_state(state, box=bed.box, wall=True, gravity=1.0, restitution=POWER, sleep=SleepRule())
    b = Simulation.from_state(state, box=bed.box, wall=True, gravity=1.0, restitution=POWER, sleep=SleepRule())
    assert a.awake == b.awake == 120 - int(state["asleep"].sum())
    a.advance(30.0, until_asleep=True)
    b.advance(30.0, until_asleep=True)
    assert a.time == b.time and np.array_equal(a.positions, b.positions)


def test_without_a_rule_the_engine_is_the_plain_one_bitwise():
    """A sleep rule constructed and removed leaves no trace: the plain bed's final state hash
    is the same whether or not the sleeping machinery was compiled in (set_sleep(0))."""
    bed = prepare_bed(120, 0.2, restitution=POWER, settle_time=5.0, seed=9)
    state = bed.state()
    plain = Simulation.from_state(state, box=bed.box, wall=True, gravity=1.0, restitution=POWER)
    other = Simulation.from_state(state, box=bed.box, wall=True, gravity=1.0, restitution=POWER)
    other._core.set_sleep(speed=0.0, wake=0.0, gap=0.0, hop=0.0)
    plain.tap(4.0, 1.0), other.tap(4.0, 1.0)
    plain.advance(10.0), other.advance(10.0)
    assert np.array_equal(plain.positions, other.positions)


@pytest.mark.parametrize("kwargs, match", [
    (dict(speed=0.0), "speed must be > 0"),
    (dict(speed=0.1, wake=0.05), "must be >= speed"),
    (dict(gap=0.5), r"gap must be in \(0, 0.1\]"),
    (dict(gap=float("nan")), "finite"),
])
def test_bad_sleep_rules_are_named_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SleepRule(**kwargs)


def test_sleeping_needs_a_bed_under_gravity():
    with pytest.raises(ValueError, match="need a bed"):
        Simulation(np.array([[0.5, 0.5, 0.5]]), np.zeros((1, 3)), (3.0, 3.0, 3.0), sleep=SleepRule())
    with pytest.raises(ValueError, match="needs a sleep rule"):
        Simulation(np.array([[0.5, 0.5, 0.5]]), np.zeros((1, 3)), (3.0, 3.0, None), wall=True, gravity=1.0)\
            .advance(1.0, until_asleep=True)


def test_a_run_with_unsettled_taps_says_so_in_its_summary_and_report(tmp_path, capsys):
    """A rule that can never be met (tolerance 1e-12) on a tiny bed: every measurement hits the
    cap, and the run, the report and the analyze command all say so."""
    from analysis.store import open_results
    from edmd.ensemble import run_ensemble
    from edmd.scene import Scene
    from tapsuite.cli import main

    text = """
[system]
n_particles = 20
phi_initial = 0.2
[restitution]
law = "tc"
e = 0.5
t_c = 0.001
[preparation]
equilibration_collisions_per_particle = 10
settle_time = 4.0
[settling]
rule = "converged"
check_every = 1.0
window = 2.0
tolerance = 1e-12
[tapping]
amplitudes = [2.0]
interval = 4.0
taps = 8
[ensemble]
replicas = 3
seed = 1
"""
    scene = Scene.loads(text, source="never.toml")
    summary = run_ensemble(scene, tmp_path / "n.h5", quiet=True, log=lambda m: None)
    assert summary.unsettled == summary.measured == 3 * 9
    assert np.all(open_results(tmp_path / "n.h5").extra(2.0, "settled") == 0)
    # the command line says it even when asked to be quiet, and its store is the same run
    (tmp_path / "never.toml").write_text(text, encoding="utf-8")
    assert main(["run", "edmd", str(tmp_path / "never.toml"), "-o", str(tmp_path / "cli.h5"), "-q"]) == 0
    err = capsys.readouterr().err
    assert "WARNING: 27 of 27 measurements in this run reached the interval cap ([tapping] interval = 4)" in err
    assert main(["analyze", str(tmp_path / "n.h5"), "-o", str(tmp_path / "rep")]) == 0
    err = capsys.readouterr().err
    assert "WARNING: A=2: 27 of 27 measurements reached the interval cap" in err
    # a comparison of either store warns for it, by its label
    assert main(["compare", str(tmp_path / "n.h5"), str(tmp_path / "cli.h5"), "-o", str(tmp_path / "cmp"), "-q"]) == 0
    err = capsys.readouterr().err
    assert err.count("27 of 27 measurements") == 2, err
    html = (tmp_path / "rep" / "report.html").read_text(encoding="utf-8")
    md = (tmp_path / "rep" / "report.md").read_text(encoding="utf-8")
    assert 'class="alert warnings" role="alert"' in html and "A=2: 27 of 27 measurements" in html
    assert html.index("27 of 27") < html.index('<nav class="contents"')  # at the top
    assert "> **Warnings**" in md and md.index("27 of 27") < md.index("**Contents**")


def test_a_run_under_the_fixed_rule_says_no_tap_was_checked(tmp_path, capsys):
    """The fixed rule records every tap settled without looking: the run says so before it
    starts (with -q only the final line, as for every command), and a converged-rule run of the
    same bed says nothing of the kind."""
    from tapsuite.cli import main
    from tiny_scene import cli_scene

    fixed = cli_scene("fixed")  # the runner tests' tiny scene, on the fixed rule (interval 5)
    converged = fixed.replace('rule = "fixed"', 'rule = "converged"\ncheck_every = 1.0\nwindow = 2.0')
    said = '[settling] rule = "fixed": every tap is measured at the end of 5 time units without checking'
    for name, text in (("fixed", fixed), ("converged", converged)):
        (tmp_path / f"{name}.toml").write_text(text, encoding="utf-8")
        args = ["run", "edmd", str(tmp_path / f"{name}.toml"), "-o", str(tmp_path / f"{name}.h5"),
                "--replicas", "1", "--amplitudes", "2"]
        assert main(args) == 0
        err = capsys.readouterr().err
        assert (said in err) == (name == "fixed"), err
        assert name == "converged" or err.index(said) < err.index("tapsuite: wrote ")  # before the run
        assert main(args[:-4] + ["-q", "--force", "--replicas", "1", "--amplitudes", "2"]) == 0
        assert said not in capsys.readouterr().err


#: A small converged-rule scene for the settling-study tests (20 spheres, 3 beds).
STUDY_SCENE = """
[system]
n_particles = 20
phi_initial = 0.2
[restitution]
law = "power"
e0 = 0.5
u0 = 1.0
p = 2.0
[preparation]
equilibration_collisions_per_particle = 10
settle_time = 6.0
[settling]
rule = "converged"
check_every = 1.0
window = 2.0
tolerance = 0.01
kinetic_energy = 1.0
[tapping]
amplitudes = [2.0]
interval = 6.0
taps = 1
[ensemble]
replicas = 3
seed = 4
"""


def _physics(line: str) -> dict:
    """A study record less its CPU timings: what must be the same however it was computed."""
    import json

    r = json.loads(line)
    r.pop("rule_cpu")
    for x in r["plain"] + list(r["reference"].values()):
        x.pop("cpu")
    return r


def test_the_settling_study_records_resumes_and_refuses_another_scene(tmp_path):
    from edmd.scene import Scene
    from edmd.settle_study import run_study, summarise

    text = STUDY_SCENE
    scene = Scene.loads(text, source="study.toml")
    out = tmp_path / "study"
    kw = dict(beds=3, warmup=0, factors=(2.0,), quiet=True, log=lambda m: None)
    records = run_study(scene, out, **kw)
    lines = records.read_text().splitlines()
    assert len(lines) == 3
    records.write_text("\n".join(lines[:2]) + "\n")  # as if killed after two records
    run_study(scene, out, **kw)
    again = records.read_text().splitlines()
    physics = _physics
    assert len(again) == 3 and again[:2] == lines[:2]
    assert physics(again[2]) == physics(lines[2])  # the same record, recomputed bitwise
    import json

    recs = [json.loads(x) for x in again]
    # the converged rule runs the plain engine in steps of check_every, so the plain wait is the
    # rule's own trajectory continued: at the rule's stop it has the rule's volumes, bitwise
    assert all(r["design"] == "continued" and r["same_realisation"] for r in recs)
    result = summarise(out, scene)
    c = result["amplitudes"]["2"]["comparisons"]["2x"]
    assert set(c) == {"volumes", "bulk_volumes"} and all(v["n"] == 3 for v in c.values())
    assert (out / "settling.png").is_file() and "| 2 |" in (out / "settling.md").read_text()
    other = Scene.loads(text.replace("tolerance = 0.01", "tolerance = 0.02"), source="other.toml")
    with pytest.raises(ValueError, match="another scene .*settling"):
        run_study(other, out, **kw)
    # tuning replays other rules on these records; the scene's own rule replayed is the study
    from edmd.settle_study import tune

    tuned = tune(out, scene, windows=(1.0, 2.0, 3.0), tolerances=(0.01, 0.05))
    own = next(r for r in tuned["candidates"] if r["scene_rule"])
    assert own["amplitudes"]["2"]["comparisons"] == c and own["cpu_ratio"] == 1.0
    assert len(tuned["candidates"]) == 6 and (out / "tuning.md").is_file()
    with pytest.raises(ValueError, match="another scene .*settling"):
        tune(out, other)


def test_a_settling_study_on_a_process_pool_writes_the_serial_records(tmp_path):
    """Two workers write the same records as one process (less CPU timings), in whatever order
    they finish, and the summary reads them in (amplitude, bed) order, so it is the same."""
    import json

    from edmd.executors import PoolExecutor
    from edmd.scene import Scene
    from edmd.settle_study import run_study, summarise

    text = STUDY_SCENE.replace("amplitudes = [2.0]", "amplitudes = [2.0, 3.0]")
    scene = Scene.loads(text, source="pool.toml")
    kw = dict(beds=3, warmup=0, factors=(2.0,), quiet=True, log=lambda m: None)
    serial = run_study(scene, tmp_path / "serial", **kw)
    with PoolExecutor(2) as ex:
        pooled = run_study(scene, tmp_path / "pool", executor=ex, **kw)

    physics = _physics
    key = lambda r: (r["amplitude"], r["bed"])  # noqa: E731
    a = sorted((physics(x) for x in serial.read_text().splitlines()), key=key)
    b = sorted((physics(x) for x in pooled.read_text().splitlines()), key=key)
    assert len(a) == 6 and a == b
    # the summary does not depend on the order the records finished in
    shuffled = pooled.read_text().splitlines()[::-1]
    pooled.write_text("\n".join(shuffled) + "\n")
    sa, sb = summarise(tmp_path / "serial", scene), summarise(tmp_path / "pool", scene)
    assert sa["amplitudes"].keys() == sb["amplitudes"].keys()
    for amp in sa["amplitudes"]:
        assert sa["amplitudes"][amp]["comparisons"] == sb["amplitudes"][amp]["comparisons"]


def test_a_replayed_rule_stops_where_the_live_rule_stops_on_the_same_tapped_bed():
    # tune() judges other converged rules by replaying them on a study's recorded plain wait;
    # that is exact only if the replay stops at the sample, and with the volumes, of the live rule
    from edmd.settle_study import _measure, replay
    from edmd.settling import Converged

    sim = prepare_bed(60, 0.2, restitution=POWER, settle_time=40.0, seed=8, settling=Converged())
    sim.tap(3.0, 1.0)
    state, common = sim.state(), dict(box=sim.box, wall=True, gravity=sim.gravity, restitution=sim.restitution)
    plain = Simulation.from_state(state, **common)
    samples = []
    for k in range(1, 41):
        plain.advance(1.0)
        samples.append({"t": float(k), "events": 0, "cpu": 0.0, **_measure(plain)})
    rec = {"plain": samples}
    stops = set()
    for window, tol in ((2.0, 0.02), (4.0, 0.005), (6.0, 0.002)):
        rule = Converged(check_every=1.0, window=window, tolerance=tol, kinetic_energy=1.0)
        live = Simulation.from_state(state, **common)
        seen = rule.settle(live, 40.0)
        got = replay(rule, rec, 40.0)
        assert got is not None and got["settled"] == seen.settled
        assert got["t"] == seen.elapsed
        assert (got["volumes"], got["bulk_volumes"]) == (live.volume, live.bulk_volume)  # bitwise
        stops.add(seen.elapsed)
    assert len(stops) == 3  # the three rules stop at different times: the test can tell them apart
    # advancing in steps of 2 is another trajectory (the event sequence is cut elsewhere), so a
    # rule of another check_every is refused rather than replayed inexactly
    with pytest.raises(ValueError, match="not the record's step"):
        replay(Converged(check_every=2.0, window=4.0), rec, 40.0)


# ------------------------------------------------------------------ the rest window
def test_an_observed_advance_is_the_plain_advance_read_on_the_way():
    """advance_observed(dt, k) runs advance(dt k)'s event loop, bitwise (the same events, the same
    end state), and reads the spheres at every step without stopping: its first sample is what a
    copy stopped after one step reads, bitwise (the same free flight from the same state); later
    ones differ from k stopped steps only by the rounding each stop adds (chaos, not a bias)."""
    bed = prepare_bed(60, 0.2, restitution=POWER, settle_time=20.0, seed=8)
    run_taps(bed, 2.0, taps=1, interval=10.0)          # a bed still moving: every sample differs
    plain, observed, stopped = bed.copy(), bed.copy(), bed.copy()
    start = bed.positions[:, 2]
    events = plain.advance(0.01 * 50)
    ev, lowest, samples = observed.advance_observed(0.01, 50)
    assert ev == events > 0 and samples.shape == (50, 3) and lowest.shape == (60,)
    assert np.ptp(samples[:, 2]) > 0 and np.ptp(samples[:, 1]) > 0   # it moved between the samples
    for key, x in plain.state().items():
        assert np.array_equal(x, observed.state()[key]), key
    stopped.advance(0.01)
    z = stopped.positions[:, 2]
    assert samples[0].tolist() == [float(z.max()), stopped._core.mean_z, stopped.kinetic_energy]
    assert np.all(lowest <= np.minimum(start, z)) and np.all(lowest <= start)
    zs = [z]
    for _ in range(49):
        stopped.advance(0.01)
        zs.append(stopped.positions[:, 2])
    assert np.allclose(lowest, np.minimum(start, np.min(zs, axis=0)), atol=1e-6)
    assert np.allclose(samples[:, 0], [float(x.max()) for x in zs], atol=1e-6)
    # in a periodic box the heights read are wrapped into it, as a stop stores them
    box = Simulation([[1.0, 1.0, 2.5]], [[0.0, 0.0, 3.0]], (4.0, 4.0, 4.0), gravity=0.0,
                     restitution=Restitution("constant", e=1.0))
    _, low, samp = box.advance_observed(0.1, 10)                 # z = 2.5 + 0.3 s: wraps past 4 at s = 5
    assert np.all((0.0 <= samp[:, 0]) & (samp[:, 0] < 4.0)) and 0.0 <= low[0] <= 0.3 + 1e-9
    with pytest.raises(ValueError, match="dt > 0"):
        bed.advance_observed(0.0, 3)
    with pytest.raises(ValueError, match="k >= 1"):
        bed.advance_observed(0.01, 0)


def test_the_rest_window_finds_a_bouncing_sphere_at_the_bottom_of_its_bounce():
    """One elastic sphere bouncing on the wall, h above contact: V at an instant is
    Lx Ly (z + 1/2); its smallest value over a window longer than the bounce period
    2 sqrt(2 h / g) is Lx Ly (1/2 + 1/2) to within the sampling step's flight, v dt with
    v = sqrt(2 g h), and the kinetic energy there is the bounce's, m g h."""
    from edmd.settling import REST_STEP, rest_measure

    h = 3e-3
    sim = Simulation([[1.5, 1.5, 0.5 + h]], [[0.0, 0.0, 0.0]], (3.0, 3.0, None), wall=True, gravity=1.0,
                     restitution=Restitution("constant", e=1.0))
    area, v = 9.0, math.sqrt(2 * h)
    assert sim.volume == pytest.approx(area * (1.0 + h))
    (vol, bulk, ke), events = rest_measure(sim, 1.0)          # ~6 bounce periods of 0.155
    assert 0 <= vol - area * 1.0 <= area * v * REST_STEP
    assert bulk == pytest.approx(2 * vol - area, abs=1e-12)   # one sphere: 2 <z> = 2 z = 2 V / A - 1
    assert ke == pytest.approx(h, abs=v * REST_STEP)          # m g h, all kinetic at the bottom
    assert events >= 6                                        # it bounced on the copy ...
    assert sim.time == 0.0 and sim.volume == pytest.approx(area * (1.0 + h))   # ... not on the original


def test_the_rest_window_takes_every_sphere_at_the_bottom_of_its_own_bounce():
    """Two elastic spheres bouncing h high on the wall in antiphase (one at its apex, one at
    contact moving up at sqrt(2 g h)): the bed's top is never at rest, its lowest instant is
    where the two parabolas cross, 3/4 h above contact (the bulk volume and kinetic energy
    are read there: 2 <z> = 1 + 3/2 h, each sphere m g h / 4), but each sphere's own lowest
    point is contact, so V = Lx Ly (1/2 + 1/2) to within the sampling step's flight v dt.
    The smallest V over the window would be 3/4 h too high."""
    from edmd.settling import REST_STEP, rest_measure

    h = 3e-3
    v = math.sqrt(2 * h)
    sim = Simulation([[1.5, 1.5, 0.5 + h], [4.5, 4.5, 0.5]], [[0.0, 0.0, 0.0], [0.0, 0.0, v]], (6.0, 6.0, None),
                     wall=True, gravity=1.0, restitution=Restitution("constant", e=1.0))
    area = 36.0
    (vol, bulk, ke), _ = rest_measure(sim, 1.0)
    assert 0 <= vol - area <= area * v * REST_STEP
    # the crossing is stationary in 2 <z> (both spheres at 3/4 h), so the sample misses it by
    # ~A (dt / 2)^2, far inside 0.1 A h; at the stop 2 <z> is 1 + h, 0.5 A h away
    assert bulk == pytest.approx(area * (1 + 1.5 * h), abs=0.1 * area * h)
    assert abs(sim.bulk_volume - area * (1 + 1.5 * h)) > 0.4 * area * h
    assert ke == pytest.approx(2 * h / 4, abs=2 * v * v * REST_STEP)
    copy, tops = sim.copy(), []                                 # what the smallest V would read
    for _ in range(100):
        copy.advance(REST_STEP)
        tops.append(copy.volume)
    assert min(tops) - area == pytest.approx(area * 0.75 * h, abs=area * v * REST_STEP)


def test_the_rest_window_takes_the_highest_of_the_spheres_lowest_points():
    """One sphere bouncing 1e-4 a on the wall, one dropped from rest 2 a above contact: over a
    1-unit window the falling sphere's lowest point is its last, 2 - 1/2 g t^2 = 1.5 a above
    contact, so V = Lx Ly (0.5 + 1.5 + 1/2); a measure taking the lowest sphere's lowest point
    would read the bouncing one, Lx Ly (1/2 + 1/2)."""
    from edmd.settling import rest_measure

    sim = Simulation([[1.5, 1.5, 0.5 + 1e-4], [4.5, 4.5, 2.5]], np.zeros((2, 3)), (6.0, 6.0, None), wall=True,
                     gravity=1.0, restitution=Restitution("constant", e=1.0))
    (vol, _, _), _ = rest_measure(sim, 1.0)
    assert vol == pytest.approx(36.0 * 2.5, abs=1e-9)


def test_the_rest_window_measures_on_a_copy_and_leaves_the_run_bitwise_alone():
    """A converged rule with a rest window taps the same trajectory as the rule without one
    (the window runs on a copy), stops at the same time, and measures V no higher than at its
    stop (the window's first sample is the stop), every tap of a run_taps series."""
    plain_rule, windowed = Converged(), Converged(volume_window=1.0)
    bed = prepare_bed(120, 0.2, restitution=POWER, settle_time=150.0, seed=2, settling=plain_rule)
    twin = Simulation.from_state(bed.state(), box=bed.box, wall=True, gravity=1.0, restitution=POWER)
    twin.preparation = bed.preparation
    a = run_taps(bed, 2.0, taps=2, interval=150.0, settling=plain_rule)
    b = run_taps(twin, 2.0, taps=2, interval=150.0, settling=windowed)
    for k, x in bed.state().items():
        assert np.array_equal(x, twin.state()[k]), k                   # the same run, bitwise
    assert np.array_equal(a.settle_times, b.settle_times) and np.array_equal(a.settled, b.settled)
    assert np.all(b.volumes[1:] <= a.volumes[1:]) and np.any(b.volumes[1:] < a.volumes[1:])
    assert np.all(b.events[1:] > a.events[1:])                          # the window's events are counted
    assert b.volumes[0] == a.volumes[0]                                 # tap 0: this preparation had no window


def test_a_bad_rest_window_is_a_named_scene_error_and_old_scenes_keep_their_text():
    from edmd.scene import Scene, SceneError

    scene = Scene.loads(STUDY_SCENE, source="s.toml")
    assert "volume_window" not in scene.to_toml()                      # stores from before resume
    assert scene.varied({"settling": {"volume_window": 0.5}}).make_settling().volume_window == 0.5
    for value, match in ((-1.0, "volume_window"), (0.0, "volume_window")):
        with pytest.raises(SceneError, match=match):
            Scene.loads(STUDY_SCENE.replace("kinetic_energy = 1.0", f"kinetic_energy = 1.0\nvolume_window = {value}"),
                        source="s.toml")
    sleep = STUDY_SCENE.replace('rule = "converged"\ncheck_every = 1.0\nwindow = 2.0\ntolerance = 0.01\n'
                                'kinetic_energy = 1.0', 'rule = "sleep"\nvolume_window = 1.0')
    with pytest.raises(SceneError, match="volume_window"):
        Scene.loads(sleep, source="s.toml")
    with pytest.raises(ValueError, match="volume_window"):
        Converged(volume_window=float("nan"))


def test_a_settling_study_of_a_windowed_rule_measures_the_reference_over_the_same_window(tmp_path):
    import json

    from edmd.scene import Scene
    from edmd.settle_study import run_study

    text = STUDY_SCENE.replace("kinetic_energy = 1.0", "kinetic_energy = 1.0\nvolume_window = 0.5")
    scene = Scene.loads(text, source="study.toml")
    records = run_study(scene, tmp_path / "w", beds=2, warmup=0, factors=(2.0,), quiet=True, log=lambda m: None)
    for r in (json.loads(x) for x in records.read_text().splitlines()):
        assert r["volume_window"] == 0.5 and r["same_realisation"]       # the plain wait is still the rule's run
        assert r["volumes"] <= r["rule_instant"]["volumes"]
        ref, at = r["reference"]["2x"], next(x for x in r["plain"] if x["t"] == r["reference"]["2x"]["t"])
        assert ref["volumes"] <= at["volumes"] and "rest" not in at      # the reference over its own window
    from edmd.settle_study import tune
    tune(tmp_path / "w", scene, windows=(1.0, 2.0), tolerances=(0.01,))   # replays say what they cannot see
    assert "rest window of 0.5" in (tmp_path / "w" / "tuning.md").read_text()

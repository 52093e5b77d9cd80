"""The paper's protocol on one system: preparation, taps, stability at the extremes."""
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from edmd import CollapseError, Restitution, Simulation
from edmd.protocol import INSERTION_LIMIT, bulk_fluid, prepare_bed, run_taps

LAW = Restitution("power", e0=0.5, u0=1.0, p=3.0)


def assert_sound(sim: Simulation):
    """No NaN, no pair closer than 1 - 1e-9, no centre below 1/2 - 1e-9."""
    pos = sim.positions
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(sim.velocities))
    assert pos[:, 2].min() >= 0.5 - 1e-9
    lx, ly, _ = sim.box
    top = pos[:, 2].max() + 2.0
    tree = cKDTree(np.column_stack([np.mod(pos[:, 0], lx), np.mod(pos[:, 1], ly), pos[:, 2]]),
                   boxsize=[lx, ly, 2 * top])
    assert len(tree.query_pairs(1.0 - 1e-9)) == 0


def taps_without_energy_rise(sim, amplitude, taps, interval, substeps=5):
    """Tap and advance in sub-steps; between taps the energy must never rise."""
    worst = -np.inf
    for _ in range(taps):
        sim.tap(amplitude, 1.0)
        e_prev = sim.energy
        for _ in range(substeps):
            sim.advance(interval / substeps)
            e = sim.energy
            worst = max(worst, (e - e_prev) / abs(e_prev))
            e_prev = e
        assert_sound(sim)
    return worst


@pytest.mark.parametrize("amplitude", [1.0, 6.0, 20.0])
def test_taps_keep_the_bed_sound_and_dissipative(amplitude):
    sim = prepare_bed(250, 0.2, restitution=LAW, seed=21, settle_time=20.0)
    assert_sound(sim)
    worst = taps_without_energy_rise(sim, amplitude, taps=15, interval=10.0)
    # dissipation only removes energy; 1e-12 allows rounding in E = K + g sum z over 250 spheres
    assert worst <= 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("amplitude", [1.0, 6.0, 20.0])
def test_two_hundred_taps_at_full_size(amplitude):
    sim = prepare_bed(1000, 0.2, restitution=LAW, seed=22, settle_time=20.0)
    assert_sound(sim)
    assert taps_without_energy_rise(sim, amplitude, taps=200, interval=10.0, substeps=2) <= 1e-12


def test_prepared_bed_is_deterministic_in_the_seed():
    kw = dict(restitution=LAW, settle_time=10.0)
    a = run_taps(prepare_bed(120, 0.2, seed=5, **kw), 6.0, taps=4, interval=5.0)
    b = run_taps(prepare_bed(120, 0.2, seed=5, **kw), 6.0, taps=4, interval=5.0)
    c = run_taps(prepare_bed(120, 0.2, seed=6, **kw), 6.0, taps=4, interval=5.0)
    assert np.array_equal(a.volumes, b.volumes) and np.array_equal(a.events, b.events)
    assert not np.array_equal(a.volumes, c.volumes)


def test_progress_is_called_after_every_tap_with_its_events():
    seen = []
    s = run_taps(prepare_bed(120, 0.2, restitution=LAW, seed=5, settle_time=10.0), 6.0, taps=3, interval=5.0,
                 progress=lambda k, events: seen.append((k, events)))
    assert seen == [(k, int(s.events[k])) for k in (1, 2, 3)] and all(e > 0 for _, e in seen)


def test_zero_amplitude_tap_is_a_no_op():
    sim = prepare_bed(120, 0.2, restitution=LAW, seed=8, settle_time=20.0)
    twin = Simulation.from_state(sim.state(), box=sim.box, wall=True, gravity=1.0, restitution=LAW)
    v_before = sim.velocities.copy()
    assert sim.tap(0.0) > 0
    assert np.array_equal(sim.velocities, v_before)
    tapped = run_taps(sim, 0.0, taps=3, interval=5.0)
    untapped = [twin.advance(5.0) and twin.volume for _ in range(3)]
    # bitwise: a tap of 0 changes nothing, so the bed evolves exactly as if left alone
    assert np.array_equal(tapped.volumes[1:], untapped)
    # the bed never freezes (e -> 1 as u -> 0): its top spheres rattle, and V = Lx Ly (max z + 1/2)
    # moves by ~1 % with them, but nothing compacts or dilates beyond that band
    np.testing.assert_allclose(tapped.volumes, tapped.volumes[0], rtol=2e-2)


def test_violent_tap_a30_works():
    sim = prepare_bed(120, 0.2, restitution=LAW, seed=9, settle_time=10.0)
    s = run_taps(sim, 30.0, taps=2, interval=60.0)
    assert np.all(np.isfinite(s.volumes)) and s.volumes.max() < 1e4
    assert_sound(sim)


@pytest.mark.timeout(120)
def test_strongly_inelastic_constant_law_settles_or_reports_collapse():
    sim = prepare_bed(120, 0.2, restitution=Restitution("constant", e=0.95), seed=10, settle_time=5.0)
    bed = Simulation.from_state(sim.state(), box=sim.box, wall=True, gravity=1.0,
                                restitution=Restitution("constant", e=0.05), event_cap=2_000_000)
    bed.tap(6.0)
    try:
        bed.advance(30.0)
    except CollapseError as err:
        msg = str(err)
        assert "constant (e=0.05)" in msg and "Spheres most involved" in msg
    else:
        assert_sound(bed)


@pytest.mark.parametrize("n", [1, 2])
def test_tiny_systems(n):
    sim = prepare_bed(n, 0.2, restitution=LAW, seed=3, settle_time=5.0)
    s = run_taps(sim, 2.0, taps=3, interval=5.0)
    assert np.all(np.isfinite(s.volumes)) and sim.positions[:, 2].min() >= 0.5 - 1e-9


def test_insertion_limit_is_a_named_error():
    with pytest.raises(ValueError, match=rf"phi_initial = 0.35 .*\(0, {INSERTION_LIMIT}\] \(the insertion limit\)"):
        prepare_bed(100, 0.35, restitution=LAW, seed=1)
    # the lattice route reaches the dense fluid
    sim = bulk_fluid(200, 0.45, seed=1, method="lattice", equilibration_collisions_per_particle=5)
    assert math.isclose(sim.packing_fraction, 0.45)


@pytest.mark.parametrize("kwargs,match", [
    (dict(n_particles=0), "n_particles must be >= 1"),
    (dict(gravity=-1.0), "gravity must be >= 0"),
    (dict(phi_initial=-0.1), "phi_initial = -0.1"),
    (dict(method="foam"), "method 'foam' is unknown"),
])
def test_bad_preparation_arguments(kwargs, match):
    args = dict(n_particles=50, phi_initial=0.2, restitution=LAW, seed=1) | kwargs
    with pytest.raises(ValueError, match=match):
        prepare_bed(**args)


def test_bad_simulation_input_names_the_problem():
    pos = np.array([[1.0, 1.0, 1.0], [1.5, 1.2, 1.1], [3.0, 3.0, 3.0]])
    with pytest.raises(ValueError, match="spheres 0 and 1 overlap"):
        Simulation(pos, np.zeros((3, 3)), (5.0, 5.0, 5.0))
    with pytest.raises(ValueError, match="below the wall"):
        Simulation(pos[[0, 2]] - [0, 0, 0.7], np.zeros((2, 3)), (5.0, 5.0, None), wall=True)
    with pytest.raises(ValueError, match=r"velocities must have shape \(N, 3\) with N = 3"):
        Simulation(pos[[0, 2, 2]] + [[0, 0, 0], [0, 0, 0], [0, 0, 1.5]], np.zeros((2, 3)), (5.0, 5.0, 5.0))
    with pytest.raises(ValueError, match="tap amplitude A must be >= 0"):
        Simulation(pos[[0, 2]], np.zeros((2, 3)), (5.0, 5.0, None), wall=True, gravity=1.0).tap(-1.0)
    with pytest.raises(ValueError, match="gravity needs the wall"):
        Simulation(pos[[0, 2]], np.zeros((2, 3)), (5.0, 5.0, 5.0), gravity=1.0)
    with pytest.raises(ValueError, match="non-finite value at index"):
        Simulation(pos * np.nan, np.zeros((3, 3)), (5.0, 5.0, 5.0))


@pytest.mark.parametrize("table,match", [
    ({"law": "constant", "e": 1.5}, r"'e' = 1.5 is out of range \(0.0, 1.0\]"),
    ({"law": "power", "e0": 0.5, "u0": -1, "p": 2}, "'u0' = -1.0 is out of range"),
    ({"law": "power", "e0": 0.5, "u0": 1}, "needs parameter 'p'"),
    ({"law": "constant", "e": 0.5, "q": 1}, "has no parameter 'q'"),
    ({"law": "sticky"}, "law 'sticky' is unknown"),
    ({"e": 0.5}, "needs the key 'law'"),
])
def test_bad_restitution_is_named(table, match):
    with pytest.raises(ValueError, match=match):
        Restitution.from_mapping(table)


@pytest.mark.parametrize("gravity", [1.0, 4.0, 0.25])
def test_tap_adds_a_sqrt_g_at_every_gravity(gravity):
    """docs/scenes.md: each tap adds A sqrt(g a) to v_z (a = 1); at g = 4, tap(2) adds 4."""
    pos = np.array([[1.0, 1.0, 0.5], [3.0, 3.0, 4.0]])
    sim = Simulation(pos, np.zeros((2, 3)), (6.0, 6.0, None), wall=True, gravity=gravity)
    assert sim.tap(2.0, 1.0) == 1
    np.testing.assert_array_equal(sim.velocities[:, 2], [2.0 * math.sqrt(gravity), 0.0])
    if gravity == 4.0:
        assert sim.velocities[0, 2] == 4.0


def test_tap_at_zero_gravity_is_an_error_not_a_silent_no_op():
    pos = np.array([[1.0, 1.0, 0.5]])
    sim = Simulation(pos, np.zeros((1, 3)), (6.0, 6.0, None), wall=True, gravity=0.0)
    with pytest.raises(ValueError, match="gravity 0"):
        sim.tap(2.0)
    assert sim.tap(0.0) == 1


def test_run_taps_at_g4_rises_as_a_tap_of_2a():
    """The protocol uses the same rule: one sphere tapped at A = 1, g = 4 rises (2)^2 / (2 * 4)."""
    sim = Simulation(np.array([[1.0, 1.0, 0.5]]), np.zeros((1, 3)), (6.0, 6.0, None), wall=True,
                     gravity=4.0, restitution=LAW)
    sim.tap(1.0)
    sim.advance(0.5)  # apex at t = v / g = 0.5
    assert sim.positions[0, 2] == pytest.approx(0.5 + 2.0 ** 2 / (2 * 4.0), rel=1e-12)


@pytest.mark.parametrize("change, match", [
    (dict(positions=np.array([[1.0, 1.0, 0.5], [1.2, 1.0, 0.5]])), "overlap"),
    (dict(time=np.array(np.nan)), "time must be finite"),
    (dict(time=np.array(np.inf)), "time must be finite"),
    (dict(positions=np.array([[1.0, 1.0, np.nan], [3.0, 1.0, 0.5]])), "non-finite"),
    (dict(velocities=np.array([[0.0, 0.0, np.inf], [0.0, 0.0, 0.0]])), "non-finite"),
    (dict(positions=np.array([[1.0, 1.0, 0.2], [3.0, 1.0, 0.5]])), "below the wall"),
])
def test_from_state_validates_what_the_constructor_validates(change, match):
    state = {"positions": np.array([[1.0, 1.0, 0.5], [3.0, 1.0, 0.5]]), "velocities": np.zeros((2, 3)),
             "time": np.array(1.0), "last_collision": np.full(2, -np.inf)}
    Simulation.from_state(state, box=(6.0, 6.0, None), wall=True, gravity=1.0, restitution=LAW)
    with pytest.raises(ValueError, match=match):
        Simulation.from_state({**state, **change}, box=(6.0, 6.0, None), wall=True, gravity=1.0,
                              restitution=LAW)

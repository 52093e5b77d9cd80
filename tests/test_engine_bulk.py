"""The engine against equations of state, conservation laws and a brute-force reference."""
import math

import numpy as np
import pytest

from edmd import Restitution, Simulation
from edmd.protocol import bulk_fluid, open_bed


def carnahan_starling(phi: float) -> float:
    return (1 + phi + phi**2 - phi**3) / (1 - phi) ** 3


@pytest.mark.parametrize("phi", [0.1, 0.2, 0.3, 0.45])
def test_pressure_matches_carnahan_starling(phi):
    n = 1000
    method = "insertion" if phi <= 0.3 else "lattice"
    sim = bulk_fluid(n, phi, seed=11, method=method, equilibration_collisions_per_particle=100)
    z = []
    for _ in range(10):  # 10 blocks of 20 collisions per sphere
        sim.reset_virial()
        sim.advance_collisions(10 * n)
        z.append(sim.pressure() * sim.volume / (2.0 * sim.kinetic_energy / 3.0))
    z = np.array(z)
    mean, sem = z.mean(), z.std(ddof=1) / math.sqrt(len(z))
    cs = carnahan_starling(phi)
    # CS is within 0.3 % of simulation data up to freezing (Kolafa et al. 2004), below the 1 %
    # tolerance; finite-N corrections at N = 1000 are O(1/N).
    assert abs(mean - cs) < max(0.01 * cs, 3 * sem), (phi, mean, sem, cs)


def small_bed(n: int, seed: int, restitution: Restitution, all_pairs: bool, skin=None) -> Simulation:
    fluid = bulk_fluid(n, 0.2, seed=seed, equilibration_collisions_per_particle=20)
    pos = np.array(fluid.positions)
    pos[:, 2] += 0.5
    lx, ly, _ = fluid.box
    # keep the fluid's velocities so the bed starts with flights, bounces and collisions
    return Simulation(pos, fluid.velocities, (lx, ly, None), wall=True, gravity=1.0,
                      restitution=restitution, all_pairs=all_pairs, neighbour_skin=skin)


@pytest.mark.parametrize("skin", [0.0, 0.25], ids=["cells", "neighbour-lists"])
@pytest.mark.parametrize("n,law", [(64, Restitution("power", e0=0.6, u0=1.0, p=2.0)),
                                   (50, Restitution.elastic()),
                                   (20, Restitution("power", e0=0.6, u0=1.0, p=2.0))],
                         ids=["64-power", "50-elastic", "20-three-cells"])
def test_cell_list_matches_all_pairs_reference(n, law, skin):
    logs = []
    for all_pairs in (False, True):
        sim = small_bed(n, 5, law, all_pairs, skin=skin)
        # a box under 3 (1 + skin) wide gains nothing from lists: N = 20 falls back to cells
        assert sim.neighbour_skin == (0.0 if all_pairs or n == 20 else skin)
        sim.record_events(10_000)
        while len(sim.event_log()[0]) < 10_000:
            sim.advance(5.0)
        logs.append(sim.event_log())
    (t1, e1), (t2, e2) = logs
    ij1 = np.sort(e1[:, 1:], axis=1)
    ij2 = np.sort(e2[:, 1:], axis=1)
    assert np.array_equal(e1[:, 0], e2[:, 0]), "event kinds differ"
    assert np.array_equal(ij1, ij2), "event partners differ"
    # predicted times depend only on the two spheres' states, so the match is in fact exact
    np.testing.assert_allclose(t1, t2, rtol=0, atol=1e-9)
    assert set(np.unique(e1[:, 0])) == {1, 2}, "both pair and wall events were exercised"


def test_three_cells_per_axis_still_see_the_colliding_image():
    """With 3 cells of 1.1 along x, spheres at x = 0.05 and 2.15 are nearer through the
    periodic image (1.2 apart) than directly (2.1), but it is the direct pair that closes in:
    they touch at t = 1 without either leaving its cell. A one-image kernel would miss it and
    let them overlap; the all-pairs reference collides them at t = 1."""
    pos = np.array([[0.05, 1.0, 1.0], [2.15, 1.0, 1.0]])
    vel = np.array([[0.1, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    for all_pairs in (False, True):
        sim = Simulation(pos, vel, (3.3, 3.3, 3.3), all_pairs=all_pairs)
        sim.record_events(10)
        sim.advance(1.02)
        times, _ = sim.event_log()
        assert sim.event_counts["pair"] == 1, all_pairs
        assert times[0] == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(sim.velocities[:, 0], [-1.0, 0.1], atol=1e-14)  # swapped


def test_elastic_bed_conserves_energy_over_a_million_collisions():
    sim = small_bed(250, 3, Restitution.elastic(), all_pairs=False)
    e0 = sim.energy
    worst = 0.0
    while sim.event_counts["pair"] < 1_000_000:
        sim.advance(20.0)
        worst = max(worst, abs(sim.energy - e0) / e0)
    # 1e-9: each collision and re-basing rounds at 1e-16; 1e6 of them random-walk to ~1e-13
    assert worst < 1e-9


def test_resume_from_state_is_bitwise_identical():
    law = Restitution("power", e0=0.5, u0=1.0, p=3.0)
    a = small_bed(120, 9, law, all_pairs=False)
    a.advance(3.0)
    state = a.state()
    b = Simulation.from_state(state, box=a.box, wall=True, gravity=1.0, restitution=law)
    for sim in (a, b):
        sim.tap(4.0, 1.0)
        sim.advance(7.0)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.velocities, b.velocities)


def test_returned_arrays_are_read_only_and_never_change():
    sim = small_bed(40, 2, Restitution.elastic(), all_pairs=False)
    pos = sim.positions
    kept = pos.copy()
    with pytest.raises(ValueError):
        pos[0, 0] = 1.0
    sim.advance(1.0)
    assert np.array_equal(pos, kept)
    assert not np.array_equal(sim.positions, kept)


def test_tall_flights_grow_the_cell_grid_without_a_ceiling():
    sim = small_bed(60, 4, Restitution("constant", e=0.9), all_pairs=False)
    before = sim._core.cells_z
    sim.tap(40.0, 100.0)  # every sphere: apex ~ 800 diameters up
    sim.advance(30.0)
    assert sim._core.cells_z > before + 100
    assert sim.event_counts["grow"] >= 1
    assert np.all(np.isfinite(sim.positions))


def test_absolute_time_does_not_enter_the_dynamics():
    """Clocks restart at every advance: a bed at t = 2e8 (far beyond a 1e5-tap trajectory)
    evolves bitwise like the same bed at t = 0. Before this, rounding of t ~ 2e6 alone left
    overlaps of 7.5e-10 after A = 8 taps."""
    law = Restitution("power", e0=0.5, u0=1.0, p=2.0)
    base = small_bed(120, 12, law, all_pairs=False)
    base.advance(5.0)
    runs = []
    for t0 in (0.0, 2e8):
        state = dict(base.state(), time=np.array(t0))
        sim = Simulation.from_state(state, box=base.box, wall=True, gravity=1.0, restitution=law)
        for _ in range(3):
            sim.tap(8.0, 1.0)
            sim.advance(10.0)
        runs.append(sim)
    assert np.array_equal(runs[0].positions, runs[1].positions)
    assert runs[1].time == 2e8 + 30.0
    assert runs[1].max_overlap < 1e-12


def test_tc_law_resumes_bitwise():
    """The TC law reads each sphere's last collision time, which a resume carries as absolute
    times: the continuation must still be bitwise that of the uninterrupted run."""
    law = Restitution("tc", e=0.6, t_c=0.05)
    a = small_bed(100, 13, law, all_pairs=False)
    a.advance(4.0)
    b = Simulation.from_state(a.state(), box=a.box, wall=True, gravity=1.0, restitution=law)
    for sim in (a, b):
        for _ in range(3):
            sim.tap(3.0, 1.0)
            sim.advance(3.0)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.state()["last_collision"], b.state()["last_collision"])

"""The paired (SSE2) neighbour-list pair kernel against the scalar one: the same events, bitwise.

`pair_event2` (edmd/src/kernels.h) evaluates two listed partners at once with the scalar
kernel's operations in its order, so every event, in every geometry the list kernel runs
(bulk; a wall without gravity; a wall with gravity; a sphere current or not), must come out
bitwise the scalar kernel's, including exact ties, which must go to the earlier list entry
as in the scalar loop. Each case runs twice from one state, the kernels switched by
`Simulation.paired_kernel`, and compares the event logs (time, kind, i, j) and the final
states bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest

from edmd import Restitution, Simulation
from edmd._core import Engine
from edmd.protocol import bulk_fluid

pytestmark = pytest.mark.skipif(not Engine.paired_available(),
                                reason="this build has no paired kernel (non-x86-64): only the scalar one runs")

POWER = Restitution("power", e0=0.5, u0=1.0, p=2.0)


def _run(make, paired: bool, advance) -> tuple[np.ndarray, np.ndarray, dict, dict]:
    sim = make()
    sim.paired_kernel = paired
    assert sim.paired_kernel is paired
    sim.record_events(200_000)
    advance(sim)
    t, kij = sim.event_log()
    return t, kij, sim.state(), dict(sim.event_counts)


def _same(make, advance) -> int:
    a = _run(make, False, advance)
    b = _run(make, True, advance)
    assert a[0].tobytes() == b[0].tobytes(), "event times differ"
    assert np.array_equal(a[1], b[1]), "event partners differ"
    for k in a[2]:
        assert np.asarray(a[2][k]).tobytes() == np.asarray(b[2][k]).tobytes(), f"final {k} differs"
    assert a[3] == b[3]
    return len(a[0])


def _dense_bulk() -> Simulation:
    fluid = bulk_fluid(500, 0.45, seed=21, method="lattice", equilibration_collisions_per_particle=5)
    st = fluid.state()
    return Simulation(st["positions"], st["velocities"], fluid.box, restitution=POWER, neighbour_skin=0.45)


def _wall_bed(gravity: float) -> Simulation:
    rng = np.random.default_rng(5)
    fluid = bulk_fluid(200, 0.3, seed=9, equilibration_collisions_per_particle=2)
    pos = fluid.positions.copy()
    pos[:, 2] += 0.5  # the periodic cube's content above the wall
    vel = rng.normal(size=pos.shape)
    return Simulation(pos, vel, (fluid.box[0], fluid.box[1], None), wall=True, gravity=gravity,
                      restitution=POWER, neighbour_skin=0.25)


@pytest.mark.parametrize("name,make", [("dense bulk, lists", _dense_bulk),
                                       ("wall without gravity, lists", lambda: _wall_bed(0.0)),
                                       ("wall with gravity, lists", lambda: _wall_bed(1.0))])
def test_the_kernels_make_the_same_events(name, make):
    sim = make()
    assert sim.neighbour_skin > 0, "the case must run the list kernel"
    n = _same(make, lambda s: s.advance(4.0))
    assert n > 1_000  # enough events for both clock states and odd and even lists to occur


def _ties() -> Simulation:
    """Spheres whose two partners reach them at exactly the same instant. The middle sphere
    must come first in the engine's storage order (a unit grid by z, then y, then x), so that
    it is the one popped at the tie and its own kernel decides it: its partners sit above it
    in y and in z. At (4, 4, 4) a sphere at rest, partners 1.5 away approaching at the same
    speed (meeting at t = 1); at (10, 4, 4) the same with the partners touching (c = 0,
    approaching: it collides at once); a sphere at rest far from all (no event) and a touching
    pair moving apart (never an event)."""
    pos = [[4.0, 4.0, 4.0], [4.0, 5.5, 4.0], [4.0, 4.0, 5.5],
           [10.0, 4.0, 4.0], [10.0, 5.0, 4.0], [10.0, 4.0, 5.0],
           [4.0, 10.0, 10.0],
           [10.0, 10.0, 10.0], [11.0, 10.0, 10.0]]
    vel = [[0.0, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, -0.5],
           [0.0, 0.0, 0.0], [0.0, -0.25, 0.0], [0.0, 0.0, -0.25],
           [0.0, 0.0, 0.0],
           [-0.1, 0.0, 0.0], [0.1, 0.0, 0.0]]
    return Simulation(np.array(pos), np.array(vel), (14.0, 14.0, 14.0), neighbour_skin=0.5)


def test_exact_ties_go_to_the_same_partner():
    """A kernel that offered its second lane first would give a tie to the later list entry:
    the first event's partner would change (checked: swapping the lanes fails this test)."""
    sim = _ties()
    assert sim.neighbour_skin > 0
    _same(_ties, lambda s: s.advance(3.0))
    t, kij = _run(_ties, True, lambda s: s.advance(3.0))[:2]
    assert t[0] == 0.0 and t[1] == 0.0 and kij[0, 1] == 3 and kij[1, 1] == 3  # the touching trio, at once
    at_one = kij[t == 1.0]
    assert len(at_one) == 2 and set(at_one[:, 1].tolist()) == {0}  # the middle sphere takes both, in turn

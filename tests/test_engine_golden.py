"""Final-state hashes: the engine's trajectories, bitwise, in every mode it has.

Refactors of the C++ core (its split into kernels, neighbour structures and the loop) must
leave every trajectory bitwise unchanged; these hashes are the check. They hold for the
build flags of CMakeLists.txt (-O3 -ffp-contract=off, IEEE double, glibc's libm) on x86-64:
a change of compiler, flags or libm that alters rounding changes them too, and then a
failure here means "re-derive and compare by other means", not necessarily a bug. To
re-derive: ``python tests/test_engine_golden.py`` prints the current values.
"""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from edmd import Restitution, Simulation, SleepRule
from edmd.protocol import bulk_fluid, prepare_bed, run_taps
from edmd.settling import Converged, Sleeping

POWER = Restitution("power", e0=0.5, u0=1.0, p=2.0)


def _digest(sim: Simulation) -> str:
    h = hashlib.sha256()
    for a in (sim.positions, sim.velocities, np.array([sim.time])):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    h.update(repr(sorted(sim.event_counts.items())).encode())
    return h.hexdigest()[:16]


def _bulk(**kw) -> Simulation:
    fluid = bulk_fluid(128, 0.3, seed=11, equilibration_collisions_per_particle=5)
    st = fluid.state()
    sim = Simulation(st["positions"], st["velocities"], fluid.box, **kw)
    sim.advance(3.0)
    return sim


def _bed(rule=None, law=POWER, skin=None) -> Simulation:
    bed = prepare_bed(120, 0.2, restitution=law, settle_time=30.0, seed=5,
                      equilibration_collisions_per_particle=5, settling=rule)
    if skin is not None:  # the same bed through the other neighbour structure
        st = bed.state()
        bed = Simulation.from_state(st, box=bed.box, wall=True, gravity=1.0, restitution=law,
                                    neighbour_skin=skin, sleep=rule.sleep if rule else None)
    run_taps(bed, 4.0, taps=2, interval=25.0, settling=rule)
    return bed


SCENARIOS = {
    "bulk, cells": lambda: _bulk(neighbour_skin=0.0),
    "bulk, lists": lambda: _bulk(neighbour_skin=0.3),
    "bulk, all pairs": lambda: _bulk(all_pairs=True),
    "bulk, constant e": lambda: _bulk(restitution=Restitution("constant", e=0.98)),
    "bed, power law, default structure": lambda: _bed(),
    "bed, power law, cells": lambda: _bed(skin=0.0),
    "bed, converged rule": lambda: _bed(Converged(check_every=5.0, window=10.0)),
    "bed, sleeping spheres": lambda: _bed(Sleeping(SleepRule())),
    "bed, tc law": lambda: _bed(law=Restitution("tc", e=0.7, t_c=0.01)),
    "bed, threshold law": lambda: _bed(law=Restitution("threshold", e=0.7, u_c=0.1)),
}

GOLDEN = {
    'bed, converged rule': 'd19448651d555449',
    'bed, power law, cells': '9cd2efe07b3cade3',
    'bed, power law, default structure': 'c9fb399f4620f946',
    'bed, sleeping spheres': '3c4384a61a8dc881',
    'bed, tc law': '9f26e23c88d612fe',
    'bed, threshold law': 'b0a2e83b4b7bb2d7',
    'bulk, all pairs': '6227294eda3f1c2e',
    'bulk, cells': '9dbec4838c098655',
    'bulk, constant e': '0207116db4a98acb',
    'bulk, lists': '9dfb2af2091cab91',
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_final_state_is_bitwise_the_recorded_one(name):
    assert _digest(SCENARIOS[name]()) == GOLDEN[name]


@pytest.mark.parametrize("name", ["bulk, lists", "bed, power law, default structure", "bed, tc law"])
def test_the_scalar_pair_kernel_gives_the_same_bits(name, monkeypatch):
    """The paired (SSE2) list kernel is the default; the scalar one must give the recorded
    trajectory too. Every Simulation is built with the switch off, so both paths are checked
    against one record (the records predate the paired kernel)."""
    init = Simulation.__init__

    def scalar(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.paired_kernel = False

    monkeypatch.setattr(Simulation, "__init__", scalar)
    sim = SCENARIOS[name]()
    assert sim.paired_kernel is False
    assert _digest(sim) == GOLDEN[name]


def test_the_scenarios_are_distinct():  # a hash that ignored the state would pass the test above
    assert len(set(GOLDEN.values())) == len(GOLDEN) == len(SCENARIOS)


if __name__ == "__main__":
    for name in sorted(SCENARIOS):
        print(f"    {name!r}: {_digest(SCENARIOS[name]())!r},")

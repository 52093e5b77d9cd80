"""The paired (SSE2) pair kernel against the scalar one: CPU seconds per settled tap, same states.

    python benchmarks/bench_kernel.py [--quick] [--json out.json]

The neighbour-list pair kernel takes two listed partners per step (edmd/src/kernels.h,
``pair_event2``); ``Simulation.paired_kernel = False`` runs the scalar kernel, which gives the
same trajectories bitwise. Each case prepares one bed of a shipped scene, taps it under the
scene's settling rule with both kernels from the same state, in alternating order (scalar
first on even taps, paired first on odd ones: a load that drifts over the run, or a cost of
going first, shifts both sides alike), and checks after every tap that the two states, event
counts and collision clocks are bitwise equal (a benchmark that measured two different
trajectories would measure nothing). Printed: CPU seconds and events per settled tap of each
kernel, the ratio paired / scalar over the case (< 1: the paired kernel is faster) and its
range over the taps. Bulk: an equilibrated fluid at phi = 0.45 (neighbour lists), collisions
per CPU second, in rounds alternated likewise. Ratios are of this machine's CPU (the document
names its model): the operations saved are the same everywhere, their price is not.
"""
from __future__ import annotations

import argparse
import hashlib
import json

from _common import ROOT, add_json_argument, header, ratio, timed, write_json

import numpy as np  # noqa: E402

from edmd import Simulation  # noqa: E402
from edmd._core import Engine  # noqa: E402
from edmd.ensemble import prepare_scene_bed  # noqa: E402
from edmd.protocol import bulk_fluid, run_taps  # noqa: E402
from edmd.scene import Scene  # noqa: E402

CASES = {"quick": [("reproduction.toml", 6.0, 2)],
         "full": [("reproduction.toml", 6.0, 6), ("reproduction.toml", 3.6, 6), ("paper.toml", 6.0, 2)]}


def _digest(sim: Simulation) -> str:
    h = hashlib.sha256()
    st = sim.state()
    for k in sorted(st):
        h.update(np.ascontiguousarray(st[k], dtype=np.float64).tobytes())
    h.update(repr(sorted(sim.event_counts.items())).encode())
    return h.hexdigest()


def _clone(sim: Simulation, paired: bool) -> Simulation:
    twin = Simulation.from_state(sim.state(), box=sim.box, wall=sim.wall, gravity=sim.gravity,
                                 restitution=sim.restitution, neighbour_skin=sim.neighbour_skin,
                                 event_cap=sim.event_cap, sleep=sim.sleep)
    twin.paired_kernel = paired
    return twin


def _order(k: int) -> tuple[bool, bool]:
    """Which kernel goes first in round k: scalar on even rounds, paired on odd ones."""
    return (False, True) if k % 2 == 0 else (True, False)


def bed_case(scene_file: str, amplitude: float, taps: int) -> dict:
    scene = Scene.load(ROOT / "scenes" / scene_file)
    sim = prepare_scene_bed(scene, seed=scene.ensemble.seed)
    cpu = {False: 0.0, True: 0.0}
    events = {False: 0, True: 0}
    per_tap = []
    settling = scene.make_settling()
    for k in range(taps):
        ends, spent = {}, {}
        for paired in _order(k):
            twin = _clone(sim, paired)
            with timed() as t:
                s = run_taps(twin, amplitude, taps=1, interval=scene.tapping.interval,
                             layer_height=scene.tapping.bottom_layer_height, settling=settling)
            spent[paired] = t.cpu
            events[paired] += int(s.events[1])
            ends[paired] = twin
        for paired in spent:
            cpu[paired] += spent[paired]
        per_tap.append(ratio(spent[True], spent[False]))
        if _digest(ends[False]) != _digest(ends[True]) or events[False] != events[True]:
            raise SystemExit(f"bench_kernel: {scene_file} A = {amplitude}: the paired and scalar kernels "
                             "left different states: they must be bitwise equal")
        sim = ends[True]
    return {"scene": scene_file, "n": sim.n, "amplitude": amplitude, "taps": taps,
            "events_per_tap": events[True] / taps, "bitwise_equal": True,
            "scalar_cpu_s_per_tap": cpu[False] / taps, "paired_cpu_s_per_tap": cpu[True] / taps,
            "ratio_paired_vs_scalar_baseline": ratio(cpu[True], cpu[False]),
            "ratio_range_over_taps": [min(per_tap), max(per_tap)]}


def bulk_case(collisions: int, rounds: int) -> dict:
    sim = bulk_fluid(1000, 0.45, seed=1, method="lattice", equilibration_collisions_per_particle=20)
    cpu = {False: 0.0, True: 0.0}
    per_round = []
    for k in range(rounds):
        ends, spent = {}, {}
        for paired in _order(k):
            twin = _clone(sim, paired)
            with timed() as t:
                twin.advance_collisions(collisions)
            spent[paired] = t.cpu
            ends[paired] = twin
        for paired in spent:
            cpu[paired] += spent[paired]
        per_round.append(ratio(spent[True], spent[False]))
        if _digest(ends[False]) != _digest(ends[True]):
            raise SystemExit("bench_kernel: bulk: the paired and scalar kernels left different states")
        sim = ends[True]
    n = collisions * rounds
    return {"bulk": "phi 0.45, N 1000", "skin": sim.neighbour_skin, "collisions": n, "bitwise_equal": True,
            "scalar_collisions_per_s": n / cpu[False], "paired_collisions_per_s": n / cpu[True],
            "ratio_paired_vs_scalar_baseline": ratio(cpu[True], cpu[False]),
            "ratio_range_over_rounds": [min(per_round), max(per_round)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one short case (a smoke run)")
    add_json_argument(ap, "kernel")
    args = ap.parse_args()
    if not Engine.paired_available():
        raise SystemExit("bench_kernel: this build has no paired kernel (it needs SSE2 double arithmetic, "
                         "x86-64): there is nothing to compare")
    out = header("kernel", beds=[], bulk=[])
    for case in CASES["quick" if args.quick else "full"]:
        r = bed_case(*case)
        print(json.dumps(r), flush=True)
        out["beds"].append(r)
    r = bulk_case(50_000 if args.quick else 200_000, 2 if args.quick else 4)
    print(json.dumps(r), flush=True)
    out["bulk"].append(r)
    write_json(out, args.json)


if __name__ == "__main__":
    main()

"""EDMD engine throughput: bulk collisions per second and the bed's cost per tap.

    python benchmarks/bench_engine.py [--quick] [--json out.json]

Bulk: an equilibrated elastic fluid (N = 1000, 8000; phi = 0.2, 0.45), collisions per CPU
second over a fixed number of collisions. In the same process the all-pairs O(N^2) mode of
the same engine runs the N = 1000 cases as a baseline, so the printed ratio shows what the
cell list and calendar buy on this machine whatever its load. The external anchor is
Smallenburg's EDMD codes (Eur. Phys. J. E 45, 22 (2022)) measured on this machine, one core:
0.74 M collisions/s (cell list, N = 1000, phi = 0.2) and 1.0 M/s (neighbour list, phi = 0.45).

Bed: the shipped default law, A = 6, interval 15, N = 250 ... 16000: events and CPU seconds per
tap, and the fitted exponent of CPU seconds per tap against N, (a) for the paper's protocol,
whose bed deepens as N^(1/3) (so events per sphere grow: physics), and (b) for the N = 250 bed
tiled sideways at constant depth (the engine's own scaling).
CPU seconds (time.process_time) rather than wall time: this machine is shared.
"""
from __future__ import annotations

import argparse
import json

from _common import add_json_argument, header, ratio, timed, write_json

import numpy as np  # noqa: E402

from edmd import Restitution, Simulation  # noqa: E402
from edmd.protocol import bulk_fluid, prepare_bed, run_taps  # noqa: E402

ANCHOR = {0.2: 0.74e6, 0.45: 1.0e6}
DEFAULT_LAW = Restitution("power", e0=0.5, u0=1.0, p=2.0)


def bulk_rate(n: int, phi: float, collisions: int, all_pairs: bool = False) -> dict:
    method = "insertion" if phi <= 0.3 else "lattice"
    fluid = bulk_fluid(n, phi, seed=1, method=method, equilibration_collisions_per_particle=20)
    sim = fluid
    if all_pairs:
        sim = Simulation(fluid.positions, fluid.velocities, fluid.box, all_pairs=True, check_overlaps=False)
    before = dict(sim.event_counts)
    with timed() as t:
        sim.advance_collisions(collisions)
    cpu = t.cpu
    after = sim.event_counts
    per = {k: (after[k] - before[k]) / collisions for k in ("cell", "stale")}
    mode = "all-pairs" if all_pairs else f"lists skin {sim.neighbour_skin}" if sim.neighbour_skin else "cells"
    return {"n": n, "phi": phi, "mode": mode, "collisions": collisions,
            "cpu_s": cpu, "collisions_per_s": collisions / cpu,
            "cell_events_per_collision": per["cell"], "stale_per_collision": per["stale"]}


def bed_cost(n: int, taps: int, interval: float = 15.0) -> dict:
    with timed() as t:
        sim = prepare_bed(n, 0.2, restitution=DEFAULT_LAW, seed=7, settle_time=interval)
    prep = t.cpu
    with timed() as t:
        s = run_taps(sim, 6.0, taps=taps, interval=interval)
    cpu = t.cpu
    ev = float(s.events[1:].mean())
    return {"n": n, "amplitude": 6.0, "interval": interval, "taps": taps, "law": DEFAULT_LAW.to_mapping(),
            "prep_cpu_s": prep, "cpu_s_per_tap": cpu / taps, "events_per_tap": ev,
            "events_per_sphere_per_tap": ev / n, "events_per_s": ev * taps / cpu}


def bed_cost_fixed_depth(k: int, taps: int, interval: float = 15.0) -> dict:
    """The N = 250 bed tiled k x k sideways: N grows at constant depth, so the events per
    sphere stay put and the fitted exponent measures the engine, not the bed's physics."""
    base = prepare_bed(250, 0.2, restitution=DEFAULT_LAW, seed=7, settle_time=interval)
    lx, ly, _ = base.box
    shifts = np.array([[a * lx, b * ly, 0.0] for a in range(k) for b in range(k)])
    pos = (base.positions[None, :, :] + shifts[:, None, :]).reshape(-1, 3)
    vel = np.tile(base.velocities, (k * k, 1))
    sim = Simulation(pos, vel, (k * lx, k * ly, None), wall=True, gravity=1.0, restitution=DEFAULT_LAW,
                     check_overlaps=False)
    with timed() as t:
        s = run_taps(sim, 6.0, taps=taps, interval=interval)
    cpu = t.cpu
    ev = float(s.events[1:].mean())
    return {"n": sim.n, "tiles": k * k, "cpu_s_per_tap": cpu / taps, "events_per_tap": ev,
            "events_per_sphere_per_tap": ev / sim.n, "events_per_s": ev * taps / cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    add_json_argument(ap, "engine")
    args = ap.parse_args()
    out = header("engine", bulk=[], bed=[])
    sizes = [1000] if args.quick else [1000, 8000]
    for phi in (0.2, 0.45):
        base = bulk_rate(1000, phi, 5_000 if args.quick else 20_000, all_pairs=True)
        print(json.dumps(base), flush=True)
        out["bulk"].append(base)
        for n in sizes:
            r = bulk_rate(n, phi, (100_000 if args.quick else 500_000) * n // 1000)
            r["ratio_vs_all_pairs_baseline"] = ratio(r["collisions_per_s"], base["collisions_per_s"])
            r["ratio_vs_anchor"] = ratio(r["collisions_per_s"], ANCHOR[phi])
            print(json.dumps(r), flush=True)
            out["bulk"].append(r)
    bed_sizes = [250, 1000] if args.quick else [250, 1000, 4000, 16000]
    for n in bed_sizes:
        r = bed_cost(n, taps=2 if n >= 4000 else 4)
        print(json.dumps(r), flush=True)
        out["bed"].append(r)
    ns = np.array([r["n"] for r in out["bed"]], float)
    cost = np.array([r["cpu_s_per_tap"] for r in out["bed"]])
    out["bed_scaling_exponent"] = float(np.polyfit(np.log(ns), np.log(cost), 1)[0])
    events = np.array([r["events_per_tap"] for r in out["bed"]])
    out["bed_events_scaling_exponent"] = float(np.polyfit(np.log(ns), np.log(events), 1)[0])
    out["bed_fixed_depth"] = []
    for k in ([1, 2] if args.quick else [1, 2, 4, 8]):
        r = bed_cost_fixed_depth(k, taps=2 if k >= 4 else 4)
        print(json.dumps(r), flush=True)
        out["bed_fixed_depth"].append(r)
    ns = np.array([r["n"] for r in out["bed_fixed_depth"]], float)
    cost = np.array([r["cpu_s_per_tap"] for r in out["bed_fixed_depth"]])
    out["bed_fixed_depth_scaling_exponent"] = float(np.polyfit(np.log(ns), np.log(cost), 1)[0])
    print(json.dumps({k: out[k] for k in ("bed_scaling_exponent", "bed_events_scaling_exponent",
                                          "bed_fixed_depth_scaling_exponent")}))
    write_json(out, args.json)


if __name__ == "__main__":
    main()

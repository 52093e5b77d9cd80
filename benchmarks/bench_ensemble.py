"""Ensemble throughput: taps per second per worker, parallel efficiency, projected cost.

    .venv/bin/python benchmarks/bench_ensemble.py [--json OUT.json] [--quick]

For the demo scene and for the paper's N = 1000 bed it runs a small ensemble
(``run_ensemble`` through the real executors and results store) with 1 and 2
local worker processes and reports

* taps/s per worker (wall clock, including preparation and file writes),
* parallel efficiency  E = throughput(2 workers) / (2 x throughput(1 worker)),
* the per-unit cost split: preparation seconds + seconds per tap (measured in
  one process, no pool), and from it
* the projected core-hours of ``scenes/paper.toml``:
  n_A x replicas x (prep + taps x t_tap) + n_traj x trajectory_taps x t_tap.

Per-tap cost depends on the amplitude (stronger taps fly higher, take more
events to settle): the projection uses the mean over the scene's amplitudes
sampled here. A timing, never a test; numbers go to docs/performance-ensemble.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from _common import ROOT, add_json_argument, header, ratio, timed, write_json

from edmd import Simulation  # noqa: E402
from edmd.ensemble import prepare_scene_bed, run_ensemble, _tap_kwargs  # noqa: E402
from edmd.executors import PoolExecutor  # noqa: E402
from edmd.protocol import run_taps  # noqa: E402
from edmd.scene import Scene, replica_seed  # noqa: E402


def unit_cost(scene: Scene, amplitudes, replicas: int, taps: int) -> dict:
    """Preparation seconds and seconds per tap, measured in this process."""
    prep, tap, events = [], [], []
    for r in range(replicas):
        with timed() as t:
            bed = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, r))
        prep.append(t.wall)
        for a in amplitudes:  # the same bed for every amplitude, as in a run (cloned, bitwise)
            sim = Simulation.from_state(bed.state(), box=bed.box, wall=True, gravity=scene.system.gravity,
                                        restitution=scene.make_restitution(), sleep=scene.make_settling().sleep)
            with timed() as t:
                s = run_taps(sim, a, taps=taps, **_tap_kwargs(scene))
            tap.append(t.wall / taps)
            events.append(float(s.events[1:].mean()))
    return {"prep_seconds": statistics.mean(prep), "seconds_per_tap": statistics.mean(tap),
            "events_per_tap": statistics.mean(events), "events_per_second": statistics.mean(events) / statistics.mean(tap),
            "samples": len(tap)}


def throughput(scene: Scene, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as d, PoolExecutor(workers) as ex:
        # warm the pool (spawn + imports) outside the timing
        list(ex.imap_unordered(_noop, [(i, ()) for i in range(workers)]))
        with timed() as t:
            s = run_ensemble(scene, Path(d) / "b.h5", executor=ex, quiet=True, log=lambda m: None)
        wall = t.wall
    taps = s.taps
    return {"workers": workers, "units": s.units_run, "taps": taps, "wall_seconds": wall,
            "taps_per_second": taps / wall, "taps_per_second_per_worker": taps / wall / workers,
            "events_per_second": s.events / wall}


def _noop():
    return None


def bench(name: str, scene: Scene, *, replicas: int, taps: int, cost_replicas: int, cost_taps: int,
          workers=(1, 2)) -> dict:
    small = scene.varied({"ensemble": {"replicas": replicas}, "tapping": {"taps": taps},
                          "trajectory": None, "snapshots": None}, source=f"{scene.source} [benchmark]")
    out = {"scene": name, "n_particles": scene.system.n_particles, "interval": scene.tapping.interval,
           "settling": {"rule": scene.settling.rule, **scene.settling.params}}
    if workers:
        print(f"[{name}] N = {scene.system.n_particles}: {len(small.tapping.amplitudes)} amplitudes x "
              f"{replicas} replicas x {taps} taps", flush=True)
        runs = [throughput(small, w) for w in workers]
        for r in runs:
            print(f"  {r['workers']} worker(s): {r['taps_per_second_per_worker']:.3g} taps/s per worker "
                  f"({r['events_per_second']:.3g} events/s, {r['wall_seconds']:.1f} s)", flush=True)
        out["runs"] = runs
        if len(runs) == 2:
            out["parallel_efficiency"] = ratio(runs[1]["taps_per_second"], 2 * runs[0]["taps_per_second"])
            print(f"  parallel efficiency (2 vs 1): {out['parallel_efficiency']:.2f}", flush=True)
    amps = scene.tapping.amplitudes
    cost = unit_cost(scene, (amps[0], amps[-1]) if len(amps) > 1 else amps, cost_replicas, cost_taps)
    print(f"  [{name}] one process: prep {cost['prep_seconds']:.3g} s, {cost['seconds_per_tap']:.3g} s/tap "
          f"({cost['events_per_tap']:.3g} events/tap, {cost['events_per_second']:.3g} events/s)", flush=True)
    out["unit_cost"] = cost
    return out


def project(scene: Scene, cost: dict) -> dict:
    t = scene.tapping
    unit = cost["prep_seconds"] + t.taps * cost["seconds_per_tap"]
    ens = len(t.amplitudes) * scene.ensemble.replicas * unit
    traj = len(scene.trajectory_amplitudes()) * (scene.trajectory.taps if scene.trajectory else 0) * cost["seconds_per_tap"]
    return {"unit_seconds": unit, "ensemble_core_hours": ens / 3600, "trajectory_core_hours": traj / 3600,
            "total_core_hours": (ens + traj) / 3600, "units": len(t.amplitudes) * scene.ensemble.replicas}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_argument(ap, "ensemble")
    ap.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    ap.add_argument("--paper-workers", default="", help="also time N = 1000 pool runs, e.g. 1,2 (slow)")
    ap.add_argument("--only", default="", help="comma-separated parts: demo, paper")
    args = ap.parse_args(argv)
    demo = Scene.load(ROOT / "scenes" / "demo.toml")
    paper = Scene.load(ROOT / "scenes" / "paper.toml")
    q = args.quick
    out = header("ensemble")
    parts = set(args.only.split(",")) if args.only else {"demo", "paper"}
    if "demo" in parts:
        out["demo"] = bench("demo", demo, replicas=4 if q else 12, taps=10 if q else 20, cost_replicas=2,
                            cost_taps=5 if q else 10)
    # N = 1000 at the paper's protocol costs minutes per tap: one process, one tap per amplitude
    # (A = 4.5 and 8.0, the ends of the range), unless --paper-workers asks for the pool runs too.
    pw = tuple(int(x) for x in args.paper_workers.split(",")) if args.paper_workers else ()
    if "paper" in parts:
        out["paper_N1000"] = bench("paper N=1000", paper, replicas=1, taps=1, cost_replicas=1, cost_taps=1,
                                   workers=pw)
    for key in ("paper_N1000",):
        if key not in out:
            continue
        proj = project(paper, out[key]["unit_cost"])
        out[key]["projection"] = proj
        print(f"[projection from {key}] scenes/paper.toml: {proj['units']} units x {proj['unit_seconds']:.3g} s = "
              f"{proj['ensemble_core_hours']:.3g} core-h ensemble + {proj['trajectory_core_hours']:.3g} core-h "
              f"trajectories = {proj['total_core_hours']:.3g} core-hours", flush=True)
    write_json(out, args.json, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

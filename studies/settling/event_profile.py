"""Where a settling bed's events go: per sphere and per height, at t = 20, 30, 45 after a tap.

    python studies/settling/event_profile.py [--json out.json]

The paper scene's bed 0 (N = 1000), one warm-up tap at A = 6 under the scene's rule, then a
tap followed by plain dynamics; over one time unit at each mark: the events per unit time,
the share of the busiest 1 % and 10 % of spheres, the wall's share, and the events per
sphere by layer (heights in bins of 0.8 a from the wall). The question it answers: could a
shortcut for a few spheres (rattlers, the bottom layer) make waiting cheap? (docs/settling.md)
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from edmd.ensemble import prepare_scene_bed
from edmd.protocol import run_taps
from edmd.scene import Scene, replica_seed

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "paper.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the result here")
    args = ap.parse_args()
    scene = Scene.load(SCENE)
    sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, 0))
    run_taps(sim, 6.0, taps=1, interval=scene.tapping.interval, layer_height=1.0, settling=scene.make_settling())
    sim.tap(6.0, 1.0)
    t0, out = sim.time, []
    for mark in (20.0, 30.0, 45.0):
        sim.advance(t0 + mark - sim.time)
        sim.record_events(5_000_000)
        c = time.process_time()
        events = sim.advance(1.0)
        cpu = time.process_time() - c
        _, kij = sim.event_log()
        kind, i, j = kij[:, 0], kij[:, 1], kij[:, 2]
        per = np.bincount(i, minlength=sim.n) + np.bincount(j[kind == 1], minlength=sim.n)
        share = np.cumsum(np.sort(per)[::-1]) / per.sum()
        layer = np.floor((sim.positions[:, 2] - 0.5) / 0.8).astype(int)
        by_layer = np.bincount(layer, weights=per) / np.maximum(np.bincount(layer), 1)
        out.append({"t": mark, "events_per_unit_time": int(events), "cpu_s_per_unit_time": cpu,
                    "pair_and_wall_events": int(len(kind)), "wall_share": float(np.mean(kind == 2)),
                    "busiest_1pct_share": float(share[sim.n // 100]), "busiest_10pct_share": float(share[sim.n // 10]),
                    "median_events_per_sphere": float(np.median(per)),
                    "kinetic_energy_per_sphere": sim.kinetic_energy / sim.n,
                    "events_per_sphere_by_layer": [round(float(x), 1) for x in by_layer]})
    text = json.dumps({"scene": str(SCENE.name), "amplitude": 6.0, "bed": 0, "marks": out}, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)


if __name__ == "__main__":
    main()

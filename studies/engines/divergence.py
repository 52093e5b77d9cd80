"""How fast LAMMPS and LIGGGHTS part on one bed: ``python studies/engines/divergence.py``.

Both DEM legs run the engines scene's contact (one force law: their pair e agrees to 1e-10,
tests/test_liggghts.py) from the same EDMD-prepared bed (replica 0, A = 6), for one tap of
increasing length T with no settling stop, and the largest distance between the two
codes' sphere centres at T (minimum image in x and y) is recorded with the two volumes.
If the legs model the same thing, the distance starts at rounding (~1e-15 a) and grows
exponentially (chaos) until it is of the order of a sphere, after which the two packings
are independent draws from the same dynamics; a different model would part at once, at a
size set by the difference. Writes ``divergence.json`` beside this file (~1 CPU minute).
"""
from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from edmd.ensemble import prepare_scene_bed
from edmd.scene import Scene, replica_seed
from validation.lammps_engine import export_bed, run_lammps_taps
from validation.lammps_scene import lammps_setup
from validation.liggghts_engine import run_liggghts_taps

HERE = Path(__file__).resolve().parent
LENGTHS = (0.1, 0.3, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0)
AMPLITUDE = 6.0


def main() -> int:
    scene = Scene.load(HERE / "engines.toml")
    # no settling stop: each run lasts exactly T, so the two codes are compared at one instant
    scene = scene.varied({"lammps": {"settle": "interval"}}, source=f"{scene.source} [divergence]")
    setup = lammps_setup(scene)
    sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, 0))
    box = np.asarray(sim.box[:2], dtype=float)
    out = {"scene": "studies/engines/engines.toml", "replica": 0, "amplitude": AMPLITUDE,
           "made": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "runs": []}
    with tempfile.TemporaryDirectory() as d:
        data = export_bed(sim, Path(d) / "bed.data")
        for length in LENGTHS:
            kw = dict(params=setup.params, restitution=setup.restitution, taps=1, interval=length,
                      layer_height=setup.layer_height, gravity=setup.gravity, snapshot_every=1)
            lmp = run_lammps_taps(data, AMPLITUDE, **kw)
            lig = run_liggghts_taps(data, AMPLITUDE, **kw)
            xa, xb = np.asarray(lmp.frames[-1][1]), np.asarray(lig.frames[-1][1])
            dx = xb - xa
            dx[:, :2] -= box * np.round(dx[:, :2] / box)
            dist = np.sqrt((dx ** 2).sum(axis=1))
            row = {"T": length, "max_distance": float(dist.max()), "median_distance": float(np.median(dist)),
                   "volume_lammps": float(lmp.volumes[1]), "volume_liggghts": float(lig.volumes[1]),
                   "bulk_lammps": float(lmp.bulk_volumes[1]), "bulk_liggghts": float(lig.bulk_volumes[1])}
            out["runs"].append(row)
            print(f"T = {length:5g}: largest distance {row['max_distance']:.3g} a, median {row['median_distance']:.3g} a; "
                  f"bulk V {row['bulk_lammps']:.6g} vs {row['bulk_liggghts']:.6g}", flush=True)
    growth = [(r["T"], r["max_distance"]) for r in out["runs"] if 0 < r["max_distance"] < 0.1]
    if len(growth) >= 2:
        t, y = np.array(growth).T
        out["lyapunov_per_time"] = float(np.polyfit(t, np.log(y), 1)[0])   # e-folding rate of the parting
    (HERE / "divergence.json").write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The speed/accuracy sweep of docs/speed-accuracy.md: one call of validation.sweep.run_sweep.

    python studies/validation/sweep/run_sweep.py            # this grid, resumable (timings.json)
    python studies/validation/sweep/run_sweep.py --full     # + LAMMPS t_c=1e-3, dt=t_c/50
    python studies/validation/sweep/run_sweep.py --no-run   # redraw table and figure from timings.json
    tapsuite sweep scenes/sweep.toml -o sweep/ [--resume]   # the CLI's default grid

Grid (on scenes/sweep.toml, N = 60, 4 replicas x 8 taps, A = 4.5 and 7.5; its cap 200):

* EDMD, each of three restitution laws (power p = 2, the scene's; power p = 3; threshold
  u_c = 0.3) under: the scene's converged rule (window 20, tolerance 1e-3: the reference,
  with the scene's law); two looser converged rules (window 10 with tolerance 2e-3, the
  reproduction scene's; window 10 with 5e-3); the sleep rule; and the fixed rule at
  intervals 15, 30 and 60, the old protocol's lever. Rules that end a tap themselves run at
  the scene's cap.
* LAMMPS (the scene's constant-e Hertz contact, each tap ended at rest): contact time
  (1e-2, 3e-3, 1e-3) x timestep fraction (1/10, 1/20, 1/50). Without ``--full`` the most
  expensive point (t_c = 1e-3, dt = t_c/50) is skipped.

Each point runs serially in this process (one core); cost = CPU seconds per tap per replica.
A finished point is not rerun: rerunning continues an interrupted sweep (timings.json).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from edmd.scene import Scene
from validation.sweep import run_sweep

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]

LAWS = [{"law": "power", "e0": 0.5, "u0": 1.0, "p": 2.0},
        {"law": "power", "e0": 0.5, "u0": 1.0, "p": 3.0},
        {"law": "threshold", "e": 0.5, "u_c": 0.3}]
#: the settling rules: the scene's own (converged, window 20, tolerance 1e-3) comes first by itself
RULES = ("converged",
         {"rule": "converged", "check_every": 5.0, "window": 10.0, "tolerance": 2e-3},
         {"rule": "converged", "check_every": 5.0, "window": 10.0, "tolerance": 5e-3},
         "sleep", "fixed")
#: the fixed rule's intervals (the other rules run at the scene's cap)
INTERVALS = (60.0, 30.0, 15.0)
CONTACT_TIMES = (1e-2, 3e-3, 1e-3)
FRACTIONS = (1 / 10, 1 / 20, 1 / 50)
#: the point --full adds (half the cost of the whole LAMMPS grid)
EXPENSIVE = {"contact_time": 1e-3, "timestep_fraction": 1 / 50}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "scenes" / "sweep.toml"))
    ap.add_argument("-o", "--output", default=str(HERE))
    ap.add_argument("--full", action="store_true", help="include LAMMPS t_c=1e-3, dt=t_c/50")
    ap.add_argument("--keep-h5", action="store_true", help="keep the points' HDF5 files")
    ap.add_argument("--no-run", action="store_true",
                    help="run nothing: write the table and figure from timings.json")
    args = ap.parse_args(argv)
    skip = {} if args.full else {
        json.dumps(EXPENSIVE, sort_keys=True): "not run (budget): python studies/validation/sweep/run_sweep.py --full"}
    run_sweep(Scene.load(args.scene), args.output, contact_times=CONTACT_TIMES, fractions=FRACTIONS,
              intervals=INTERVALS, rules=RULES, laws=LAWS,
              skip=skip, run=not args.no_run, keep_points=args.keep_h5,
              log=lambda msg: print(msg, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

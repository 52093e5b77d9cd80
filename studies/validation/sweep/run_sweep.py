"""The speed/accuracy sweep of docs/speed-accuracy.md: one call of validation.sweep.run_sweep.

    python studies/validation/sweep/run_sweep.py            # this grid, resumable (timings.json)
    python studies/validation/sweep/run_sweep.py --full     # + LAMMPS t_c=1e-3, dt=t_c/50
    python studies/validation/sweep/run_sweep.py --no-run   # redraw table and figure from timings.json
    tapsuite sweep scenes/sweep.toml -o sweep/ [--resume]   # the CLI's default grid

(Its committed results predate the settled state: docs/speed-accuracy.md. The grid now
crosses the intervals with the settling rules fixed / converged / sleep, where a converged
rule's 20-unit window does not fit an interval the point is reported as an error.)

Grid (on scenes/sweep.toml): EDMD tap interval (30, 15, 10) x settling rule x restitution
law (power p=2 = the scene's, power p=3, threshold u_c=0.3); LAMMPS contact time (1e-2,
3e-3, 1e-3) x timestep fraction (1/10, 1/20, 1/50) at the scene's interval 15 with constant
e = 0.5, plus (unless ``--no-long``) LAMMPS t_c = (1e-2, 3e-3, 1e-3) at dt = t_c/20 and the
reference interval 30. Without ``--full`` the most expensive point (t_c = 1e-3, dt = t_c/50,
half the cost of the whole LAMMPS grid) is skipped. The reference is EDMD, interval 30, the
scene's law. Each point runs serially in this process (one core); cost = CPU seconds per
tap per replica. A finished point is not rerun: rerunning continues an interrupted sweep.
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
INTERVALS = (30.0, 15.0, 10.0)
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
    ap.add_argument("--no-long", action="store_true",
                    help="skip the LAMMPS points at the reference interval (30)")
    ap.add_argument("--no-run", action="store_true",
                    help="run nothing: write the table and figure from timings.json")
    args = ap.parse_args(argv)
    # LAMMPS at the reference's interval, so that the contact-time trend is not hidden by the
    # interval (at interval 15 the small bed is still in flight at A = 7.5)
    long = [] if args.no_long else [{"contact_time": t_c, "timestep_fraction": 1 / 20, "interval": max(INTERVALS)}
                                    for t_c in CONTACT_TIMES]
    skip = {} if args.full else {
        json.dumps(EXPENSIVE, sort_keys=True): "not run (budget): python studies/validation/sweep/run_sweep.py --full"}
    run_sweep(Scene.load(args.scene), args.output, contact_times=CONTACT_TIMES, fractions=FRACTIONS,
              intervals=INTERVALS, rules=("fixed", "converged", "sleep"), laws=LAWS, extra_lammps=long,
              skip=skip, run=not args.no_run, keep_points=args.keep_h5,
              log=lambda msg: print(msg, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""LAMMPS cost per tap beside the EDMD cost per tap, for the same prepared bed.

For each N and each LAMMPS contact time: one EDMD prepared bed (the baseline, run in this
process: ``run_taps`` over ``--edmd-taps`` full intervals), written as a LAMMPS data file;
LAMMPS loads it, taps it, and runs a window of ``--window-steps`` steps right after the
tap. Its cost per tap is the window's cost scaled to the full interval
(interval / dt steps): the window right after a tap, with the bed in flight and colliding,
is not cheaper per step than the settled rest of the interval (contacts persist in a soft
bed at rest), so the extrapolation does not flatter LAMMPS.

Prints one JSON document: per configuration the LAMMPS atom-steps per second, seconds per
tap, steps per tap, the largest overlap in the window, the EDMD seconds and events per tap,
and ``ratio`` = LAMMPS seconds per tap / EDMD seconds per tap (the goal: >= 20 at the
contact time that matches the EDMD volumes).

    .venv/bin/python benchmarks/bench_lammps.py            # N = 250, 1000; t_c = 1e-2, 3e-3, 1e-3
    .venv/bin/python benchmarks/bench_lammps.py --quick    # N = 250, t_c = 1e-2 (seconds)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from _common import add_json_argument, dump, header, ratio, timed, write_json

import numpy as np  # noqa: E402

from edmd import Restitution  # noqa: E402
from edmd.protocol import prepare_bed, run_taps  # noqa: E402
from validation.lammps_engine import LammpsReplica, export_bed  # noqa: E402
from validation.lammps_runtime import lammps_version  # noqa: E402
from validation.lammps_scene import check_timestep, validate_lammps_table  # noqa: E402


def bench(n: int, contact_times, *, amplitude: float, interval: float, window: int,
          edmd_taps: int, fraction: float, seed: int, restitution: dict, e_lammps: float,
          workdir: Path) -> list[dict]:
    law = Restitution(**restitution)
    with timed() as t:
        sim = prepare_bed(n, 0.2, restitution=law, seed=seed, settle_time=interval)
    prep_s = t.wall
    data = export_bed(sim, workdir / f"bed-{n}.data")
    # the baseline: EDMD, full intervals
    with timed() as t:
        series = run_taps(sim, amplitude, taps=edmd_taps, interval=interval)
    edmd_s = t.wall / edmd_taps
    edmd_events = float(np.mean(series.events[1:]))
    rows = []
    for t_c in contact_times:
        p = validate_lammps_table({"contact_time": t_c, "timestep_fraction": fraction}, source="bench")
        check_timestep(p, amplitude_max=amplitude, layer_height=1.0)
        with LammpsReplica(p, restitution=e_lammps).load(data) as rep:
            steps_per_tap = rep.interval_steps(interval)
            w = min(window, steps_per_tap)
            with timed() as t:
                r = rep.tap(amplitude, w * p.timestep)
            wall = t.wall
        s_per_tap = wall * steps_per_tap / r.steps
        rows.append({
            "n_particles": n, "contact_time": t_c, "timestep": p.timestep,
            "stiffness": p.stiffness, "steps_per_tap": steps_per_tap, "window_steps": r.steps,
            "lammps_atom_steps_per_second": n * r.steps / wall,
            "lammps_seconds_per_tap": s_per_tap, "lammps_max_overlap_window": r.max_overlap,
            "edmd_seconds_per_tap": edmd_s, "edmd_events_per_tap": edmd_events,
            "edmd_preparation_seconds": prep_s, "ratio": ratio(s_per_tap, edmd_s),
        })
        print(f"# N={n} t_c={t_c:g}: LAMMPS {s_per_tap:.3g} s/tap "
              f"({rows[-1]['lammps_atom_steps_per_second']:.3g} atom-steps/s), "
              f"EDMD {edmd_s:.3g} s/tap, ratio {rows[-1]['ratio']:.3g}", file=sys.stderr, flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 250, t_c = 1e-2 only")
    ap.add_argument("--n", type=int, nargs="+", default=[250, 1000])
    ap.add_argument("--contact-times", type=float, nargs="+", default=[1e-2, 3e-3, 1e-3])
    ap.add_argument("--timestep-fraction", type=float, default=0.05)
    ap.add_argument("--amplitude", type=float, default=6.0)
    ap.add_argument("--interval", type=float, default=15.0)
    ap.add_argument("--window-steps", type=int, default=2000)
    ap.add_argument("--edmd-taps", type=int, default=2)
    ap.add_argument("--seed", type=int, default=7)
    add_json_argument(ap, "lammps")
    a = ap.parse_args(argv)
    head = header("lammps_cost_per_tap", baseline="edmd run_taps on the same prepared bed, same process",
                  lammps_version=lammps_version())  # the load average at the start
    if a.quick:
        a.n, a.contact_times, a.edmd_taps = [250], [1e-2], 1
    # EDMD needs a nonlinear law (a constant e freezes); LAMMPS uses its high-speed e
    restitution = {"law": "power", "e0": 0.5, "u0": 1.0, "p": 2.0}  # the shipped default
    with tempfile.TemporaryDirectory(prefix="bench-lammps-") as d:
        rows = []
        for n in a.n:
            rows += bench(n, a.contact_times, amplitude=a.amplitude, interval=a.interval,
                          window=a.window_steps, edmd_taps=a.edmd_taps,
                          fraction=a.timestep_fraction, seed=a.seed, restitution=restitution,
                          e_lammps=0.5, workdir=Path(d))
    doc = dict(head)
    doc.update({
        "amplitude": a.amplitude, "interval": a.interval, "restitution_edmd": restitution,
        "restitution_lammps": 0.5, "timestep_fraction": a.timestep_fraction,
        "results": rows,
    })
    print(dump(doc, indent=2))
    write_json(doc, a.json, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

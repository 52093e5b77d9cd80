"""CPU seconds per settled tap, engine by engine, in one run: EDMD, LAMMPS and LIGGGHTS.

Each engine runs its real work unit (``edmd.ensemble.run_unit``,
``validation.lammps_adapter.run_lammps_unit``, ``validation.liggghts_adapter.run_liggghts_unit``)
on the same scene, replica and seed: the same EDMD-prepared bed, ``--taps`` taps at
``--amplitude``, each measured settled as the scene says (EDMD: the ``[settling]`` rule;
the DEM legs: at rest, ``settle = "kinetic_energy"``). The bed's preparation, the same for
every engine, is timed once and subtracted. CPU seconds are this process's plus its
children's (LIGGGHTS runs as a subprocess), so the load of the shared machine does not
enter; ``ratio`` is each engine's seconds per tap over EDMD's, measured in this run.

    .venv/bin/python benchmarks/bench_engines.py                  # N = 250, 1000; 2 taps at A = 6
    .venv/bin/python benchmarks/bench_engines.py --n 250 --taps 1 # a quick look
    .venv/bin/python benchmarks/bench_engines.py --n 250 --scene studies/same-physics/tc1e-2.toml \
        --contact-times 1e-2,3e-3,1e-3 --json benchmarks/results/engines-contact-times.json
"""
from __future__ import annotations

import argparse
import os
import shutil
import time

from _common import cpu_with_children as cpu, add_json_argument, dump, header, ratio, write_json

from edmd.ensemble import prepare_scene_bed, run_unit  # noqa: E402
from edmd.scene import Scene, replica_seed  # noqa: E402
from validation.lammps_adapter import run_lammps_unit  # noqa: E402
from validation.liggghts_adapter import run_liggghts_unit  # noqa: E402


def bench(n: int, *, taps: int, amplitude: float, scene_path: str, contact_times=None) -> dict:
    base = Scene.load(scene_path)
    scene = base.varied({"system": {"n_particles": n}, "tapping": {"taps": taps, "amplitudes": [amplitude]},
                         "ensemble": {"replicas": 1}, "snapshots": None, "trajectory": None},
                        source=f"{scene_path} [bench N = {n}]")
    text, seed = scene.to_toml(), replica_seed(scene.ensemble.seed, 0)
    c0 = cpu()
    prepare_scene_bed(scene, seed)
    prep = cpu() - c0
    dem = {"lammps": run_lammps_unit}
    if shutil.which(os.environ.get("TAPSUITE_LIGGGHTS", "liggghts")):
        dem["liggghts"] = run_liggghts_unit
    # (label, unit, scene text): EDMD once; each DEM leg at the scene's contact, or at each
    # of contact_times (the [lammps] table's contact_time varied; with damping_contact_time
    # the viscoelastic law stays the same along the series)
    engines = [("edmd", run_unit, text)]
    for name, unit in dem.items():
        if not contact_times:
            engines.append((name, unit, text))
        for tc in contact_times or ():
            varied = scene.varied({"lammps": {"contact_time": tc}}, source=f"{scene.source} [t_c = {tc:g}]")
            engines.append((f"{name} t_c={tc:g}", unit, varied.to_toml()))
    out = {"n_particles": n, "taps": taps, "amplitude": amplitude, "preparation_cpu": prep, "engines": {}}
    for name, unit, unit_text in engines:
        c0, w0 = cpu(), time.perf_counter()
        res = unit(unit_text, amplitude, 0, seed)
        c, w = cpu() - c0, time.perf_counter() - w0
        row = {"cpu_per_tap": (c - prep) / taps, "wall_per_tap": (w - prep) / taps,
               "events_per_tap": float(sum(res["events"][1:])) / taps,
               "counts": "events" if name == "edmd" else "timesteps",
               "volume": float(res["volumes"][-1]), "bulk_volume": float(res["bulk_volumes"][-1]),
               "kinetic_energy_per_sphere": float(res["kinetic_energy"][-1]) / n}
        if "settle_times" in res:
            row["settle_times"] = [float(x) for x in res["settle_times"][1:]]
        out["engines"][name] = row
        print(f"[N = {n}] {name}: {row['cpu_per_tap']:.3g} CPU s per settled tap", flush=True)
    ref = out["engines"]["edmd"]["cpu_per_tap"]
    for row in out["engines"].values():
        row["ratio"] = ratio(row["cpu_per_tap"], ref)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[250, 1000])
    ap.add_argument("--taps", type=int, default=2)
    ap.add_argument("--amplitude", type=float, default=6.0)
    ap.add_argument("--scene", default="scenes/validation.toml",
                    help="the scene whose law, rule and [lammps] contact every engine runs")
    ap.add_argument("--contact-times", type=lambda t: [float(x) for x in t.split(",")], default=None,
                    metavar="T1,T2,...", help="run each DEM leg at these [lammps] contact times (default: the "
                                              "scene's own)")
    add_json_argument(ap, "engines")
    args = ap.parse_args(argv)
    doc = header("engines", scene=args.scene, contact_times=args.contact_times,
                 runs=[bench(n, taps=args.taps, amplitude=args.amplitude, scene_path=args.scene,
                             contact_times=args.contact_times) for n in args.n])
    print(dump(doc))
    write_json(doc, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The speed/accuracy sweep of docs/speed-accuracy.md, resumable.

    . .venv/bin/activate && python validation/results/sweep/run_sweep.py            # this grid
    python validation/results/sweep/run_sweep.py --full                              # + LAMMPS t_c=1e-3, dt=t_c/50
    tapsuite sweep scenes/sweep.toml -o sweep/                                       # the CLI's default grid

(Its committed results predate the settled state: docs/speed-accuracy.md. The grid now
crosses the intervals with the settling rules fixed / converged / sleep, where a converged
rule's 20-unit window does not fit an interval the point is reported as an error.)

Grid (``validation.sweep.sweep_points`` on scenes/sweep.toml): EDMD tap interval (30, 15, 10)
x settling rule x restitution law (power p=2 = the scene's,
power p=3, threshold u_c=0.3); LAMMPS contact time (1e-2, 3e-3, 1e-3) x timestep fraction
(1/10, 1/20, 1/50) at the scene's interval 15 with constant e = 0.5, plus (unless
``--no-long``) LAMMPS t_c = (1e-2, 3e-3, 1e-3) at dt = t_c/20 and the reference interval 30. Without ``--full`` the
most expensive point (t_c = 1e-3, dt = t_c/50, half the cost of the whole LAMMPS grid) is
skipped. The reference is EDMD, interval 30, no early stop, the scene's law.

Each point runs serially in this process (one core). Cost = CPU seconds of this process
per tap per replica (``time.process_time``; wall seconds are recorded too, but the machine
is shared, so wall time measures the neighbours). A finished point is not rerun: its
results file is complete and its timing is in ``timings.json``; rerunning the script
continues an interrupted sweep.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
sys.path.insert(0, str(ROOT))

LAWS = [{"law": "power", "e0": 0.5, "u0": 1.0, "p": 2.0},
        {"law": "power", "e0": 0.5, "u0": 1.0, "p": 3.0},
        {"law": "threshold", "e": 0.5, "u_c": 0.3}]
INTERVALS = (30.0, 15.0, 10.0)
CONTACT_TIMES = (1e-2, 3e-3, 1e-3)
FRACTIONS = (1 / 10, 1 / 20, 1 / 50)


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

    from edmd.ensemble import run_ensemble
    from edmd.scene import Scene
    from validation.lammps_adapter import LAMMPS
    from validation.sweep import SweepPoint, _phi, _variant, pareto_front, sweep_points

    scene = Scene.load(args.scene)
    out = Path(args.output)
    pts = out / "points"
    pts.mkdir(parents=True, exist_ok=True)
    tfile = out / "timings.json"
    timings = json.loads(tfile.read_text()) if tfile.exists() else {}
    grid = sweep_points(scene, contact_times=CONTACT_TIMES, fractions=FRACTIONS,
                        intervals=INTERVALS, rules=("fixed", "converged", "sleep"), laws=LAWS)
    if not args.no_long:
        # LAMMPS at the reference's interval, so that the contact-time trend is not hidden
        # by the interval (at interval 15 the small bed is still in flight at A = 7.5)
        for t_c in CONTACT_TIMES:
            settings = {"contact_time": t_c, "timestep_fraction": 1 / 20, "interval": max(INTERVALS)}
            name = f"lammps-{len(grid):02d}"
            table = {k: v for k, v in (scene.lammps or {}).items() if k != "stiffness"}
            table.update(contact_time=t_c, timestep_fraction=1 / 20)
            grid.append((SweepPoint(name, "lammps", settings),
                         _variant(scene, lammps=table, interval=max(INTERVALS), name=name)))
    units = scene.ensemble.replicas * len(scene.tapping.amplitudes) * scene.tapping.taps
    skipped = []
    for p, variant in grid:
        key = json.dumps(p.settings, sort_keys=True)
        if p.engine == "lammps" and not args.full and p.settings == {"contact_time": 1e-3,
                                                                      "timestep_fraction": 1 / 50}:
            p.error = "not run (budget): python validation/results/sweep/run_sweep.py --full"
            skipped.append(p)
            continue
        if variant is None:
            print(f"{p.name} {p.settings}: {p.error}", flush=True)
            continue
        path = pts / f"{p.name}.h5"
        if key not in timings and args.no_run:
            p.error = "not run"
            skipped.append(p)
            continue
        if key not in timings:
            c0, w0 = time.process_time(), time.perf_counter()
            try:
                if p.engine == "edmd":
                    run_ensemble(variant, path, force=True, quiet=True, log=lambda *a: None)
                else:
                    run_ensemble(variant, path, engine=LAMMPS, force=True, quiet=True, log=lambda *a: None)
            except Exception as exc:  # noqa: BLE001 - a failed point is a result
                timings[key] = {"error": f"{type(exc).__name__}: {str(exc)[:400]}"}
            else:
                timings[key] = {"cpu": (time.process_time() - c0) / units,
                                "wall": (time.perf_counter() - w0) / units}
                timings[key]["phi"], timings[key]["phi_se"] = _phi(path)
            tfile.write_text(json.dumps(timings, indent=1) + "\n")
        t = timings[key]
        if "error" in t:
            p.error = t["error"]
        else:
            p.seconds_per_tap = t["cpu"]
            p.phi, p.phi_se = t["phi"], t["phi_se"]
        print(f"{p.name} {p.settings}: {t.get('cpu', t.get('error'))}", flush=True)
    points = [p for p, _ in grid]
    ref = next(p for p in points if p.reference)
    for p in points:
        if p.error is None and p.phi:
            p.deviation = max(abs(p.phi[k] - ref.phi[k]) for k in ref.phi)
    pareto_front(points)
    write(points, scene, out, {k: v for k, v in timings.items()})
    if not args.keep_h5:
        for f in pts.glob("*.h5"):
            f.unlink()
        pts.rmdir()
    return 0


def label(p):
    s = p.settings
    if p.engine == "lammps":
        iv = f" T={s['interval']:g}" if "interval" in s else " T=15"
        return f"L t_c={s['contact_time']:g} dt=t_c/{round(1 / s['timestep_fraction'])}{iv}"
    law = s["restitution"]
    lw = f"p={law['p']:g}" if law["law"] == "power" else f"thr u_c={law['u_c']:g}"
    return f"E {lw} T={s['interval']:g} {s.get('settling', 'fixed')}"


def write(points, scene, out: Path, timings) -> None:
    from analysis.render import json_safe

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = next(p for p in points if p.reference)
    se_ref = max(ref.phi_se.values())
    doc = {"scene": "scenes/sweep.toml", "n_particles": scene.system.n_particles,
           "replicas": scene.ensemble.replicas, "taps": scene.tapping.taps,
           "amplitudes": list(scene.tapping.amplitudes),
           "deviation": "max over A of |<phi>(A) - <phi>_ref(A)|, <phi> from V = Lx Ly (max z + 1/2), "
                        "per replica the mean over the second half of the taps",
           "cost": "CPU seconds of one process per tap per replica (wall in 'wall_seconds_per_tap')",
           "reference_standard_error": se_ref,
           "points": []}
    for p in points:
        d = dataclasses.asdict(p)
        d["label"] = label(p)
        t = timings.get(json.dumps(p.settings, sort_keys=True), {})
        d["wall_seconds_per_tap"] = t.get("wall")
        doc["points"].append(d)

    (out / "sweep.json").write_text(json.dumps(json_safe(doc), indent=1) + "\n")
    ok = [p for p in points if p.error is None and math.isfinite(p.deviation)]
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for eng, mk, c in (("edmd", "o", "C0"), ("lammps", "s", "C3")):
        ps = [p for p in ok if p.engine == eng and not p.reference]
        ax.scatter([p.seconds_per_tap for p in ps], [p.deviation for p in ps], marker=mk, c=c,
                   label=eng, alpha=0.8, zorder=3)
    ax.scatter([ref.seconds_per_tap], [0.0], marker="*", s=160, c="k", label="EDMD reference", zorder=4)
    front = sorted((p for p in ok if p.pareto), key=lambda p: p.seconds_per_tap)
    ax.step([p.seconds_per_tap for p in front], [p.deviation for p in front], "k--", lw=1,
            where="post", label="Pareto front")
    ax.scatter([p.seconds_per_tap for p in front], [p.deviation for p in front], s=120,
               facecolors="none", edgecolors="k", zorder=5)
    ax.axhspan(0, 2 * se_ref, color="0.85", zorder=0, label="2 x s.e. of the reference (noise)")
    for p in ok:
        ax.annotate(label(p), (p.seconds_per_tap, p.deviation), fontsize=5.5,
                    xytext=(3, 2), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=0.01, linscale=0.5)
    ax.set_ylim(-0.001, 1.0)
    ax.set_xlabel("cost: CPU seconds per tap per replica (one core)")
    ax.set_ylabel(r"max$_A$ |<phi>(A) - <phi>$_{ref}$(A)|")
    ax.set_title(f"N = {scene.system.n_particles}, {scene.ensemble.replicas} replicas x "
                 f"{scene.tapping.taps} taps, A = {list(scene.tapping.amplitudes)}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "sweep.png", dpi=120)
    plt.close(fig)
    amps = [repr(float(a)) for a in scene.tapping.amplitudes]
    lines = ["| point | settings | CPU s/tap | " + " | ".join(f"<phi>({a})" for a in amps)
             + " | deviation | Pareto | note |",
             "|---|---|---|" + "---|" * len(amps) + "---|---|---|"]
    for p in points:
        cost = f"{p.seconds_per_tap:.3g}" if math.isfinite(p.seconds_per_tap) else ""
        phis = " | ".join(f"{p.phi[a]:.4f} ± {p.phi_se[a]:.4f}" if a in p.phi else "" for a in amps)
        dev = "ref" if p.reference else (f"{p.deviation:.4f}" if math.isfinite(p.deviation) else "")
        lines.append(f"| {p.name} | {label(p)} | {cost} | {phis} | {dev} | {'yes' if p.pareto else ''} | "
                     f"{(p.error or '')[:90]} |")
    (out / "sweep.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())

"""``tapsuite demo``: the README's main job, ``scenes/demo.toml`` end to end.

1. the ensemble (every replica at every amplitude) -> ``DIR/results.h5``
2. the long-trajectory stage, shortened, at each of the scene's trajectory
   amplitudes -> the same file's ``/trajectory`` groups
3. snapshots of the chosen replicas -> ``DIR/results.snapshots/*.dump``
   (LAMMPS dump text: open them in OVITO or MDAnalysis)
4. the analysis report (``analysis.report.write_report``) -> ``DIR/report/``,
   when the analysis package provides it
5. the LAMMPS leg (``validation.demo.run_lammps_leg``: the first replicas'
   beds through the soft-sphere engine and an engine-vs-engine comparison)
   -> ``DIR/lammps/``, when LAMMPS loads (``--no-lammps`` skips it)

Rerunning the demo continues a previous, interrupted one (``--force`` starts
again).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from analysis.render import format_value
from analysis.report import write_report
from analysis.scope import scope_lines
from edmd.ensemble import UnitsFailed, run_ensemble
from edmd.executors import make_executor
from edmd.scene import Scene
from edmd.snapshots import snapshot_dir_for
from edmd.trajectory import run_trajectory
from validation.demo import run_lammps_leg
from validation.lammps_runtime import open_lammps  # the Python side only: LAMMPS loads when a leg opens it

__all__ = ["run_demo", "find_scene", "verdict_lines", "comparison_lines"]


def verdict_lines(summary: dict) -> list[str]:
    """The analysis summary's verdicts, one line each, with their errors and power."""
    lines = []
    for a, c in summary.get("convergence", {}).items():
        i = c.get("I")
        i_txt = f"I = {format_value(i, c['I_se'])}" if c.get("I_se") is not None else f"I = {i}"
        lines.append(f"A = {float(a):g}: <V> = {format_value(c.get('mean_volume'), c.get('mean_volume_se'))} a^3; "
                     f"{c.get('verdict', '')}, {i_txt} taps (KS eps* = {c['eps_star']:.2g} with "
                     f"{c['n_replicas']} replicas)")
    for a, e in summary.get("ergodicity", {}).items():
        lines.append(f"A = {float(a):g} trajectory: {e.get('verdict', '')}")
    for e in summary.get("edwards", []):
        lines.append(f"Edwards {e.get('amplitudes')}: {e.get('verdict', '')}")
    return lines + scope_lines(summary.get("scope", []))


def comparison_lines(res: dict) -> list[str]:
    """The engine comparison's verdicts: counts, then each with its status."""
    vs = res.get("verdicts", [])
    status = [v.get("status") or ("holds" if v.get("holds") else "fails") for v in vs]
    head = (f"LAMMPS leg against EDMD: {status.count('holds')} of {len(vs)} verdicts hold, "
            f"{status.count('fails')} fail, {status.count('no power')} have no power at its size")
    return ([head] + [f"  (setup differs: {w})" for w in res.get("warnings", [])]
            + [f"  {st.upper() if st != 'holds' else st}: {v['claim']} ({v['detail']})"
               for st, v in zip(status, vs)])


def find_scene(name: str = "demo.toml") -> Path:
    """A shipped scene: ``scenes/NAME`` of the source tree this package lives in."""
    here = Path(__file__).resolve().parent
    for base in (here.parent / "scenes", here / "scenes", Path.cwd() / "scenes"):
        if (base / name).is_file():
            return base / name
    raise FileNotFoundError(f"shipped scene {name} not found (looked in {here.parent / 'scenes'})")


def run_demo(output_dir: str | Path = "demo_output", *, workers: int | None = None,
             scene_path: str | Path | None = None, force: bool = False, quiet: bool = False,
             lammps: bool = True) -> dict:
    def log(msg: str) -> None:
        if not quiet:
            print(msg, file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    out = Path(output_dir)
    scene = Scene.load(scene_path or find_scene("demo.toml"))  # bad input before any folder exists
    if workers is not None and workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.h5"
    log(f"tapsuite demo: scene {scene.source} -> {out}/")

    outputs = {"results": str(results)}
    findings: list[str] = []
    with make_executor(workers=workers) as ex:
        try:
            ens = run_ensemble(scene, results, executor=ex, resume=results.exists() and not force, force=force,
                               quiet=quiet,
                               log=log, resume_hint=f"tapsuite demo -o {out}")
            executor = ens.executor
        except UnitsFailed as exc:  # the analysis works on the completed replicas; say what is missing
            log(f"tapsuite demo: warning: {exc}")
            outputs["failed units"] = str(len(exc.failures))
            executor = ex.description
    for a in scene.trajectory_amplitudes():
        run_trajectory(scene, results, a, resume=True, quiet=quiet, log=log,
                       resume_hint=f"tapsuite demo -o {out}")
    if scene.snapshots is not None:
        outputs["snapshots"] = str(snapshot_dir_for(results))

    report_dir = out / "report"
    log(f"tapsuite demo: writing the analysis report to {report_dir}/")
    # the paper's K = 25 lags need more taps than a settled demo affords: half its taps
    k = max(1, min(25, scene.tapping.taps // 2))
    summary = write_report(results, report_dir, burn_in=scene.trajectory.burn_in if scene.trajectory else None,
                           K=k, title=f"tapsuite demo: {scene.name or Path(scene.source).name} (K = {k})")
    outputs["report"] = str(report_dir)
    findings += verdict_lines(summary)

    lammps_error = None
    if lammps:
        try:
            open_lammps(required=()).close()  # raises if LAMMPS (or its MPI library) cannot be loaded
        except Exception as exc:  # noqa: BLE001 - an optional leg: say why it is skipped
            log(f"tapsuite demo: LAMMPS leg skipped: {type(exc).__name__}: {exc}")
        else:
            leg_dir = out / "lammps"
            try:
                with make_executor(workers=workers) as ex:
                    # 6 taps: a settled LAMMPS tap (at rest below the KE threshold) costs
                    # 80k-160k steps here, so the leg's size keeps the demo near 5 minutes;
                    # never more than the EDMD ensemble has to compare with (a smaller --scene)
                    leg = run_lammps_leg(scene, results, leg_dir, executor=ex, log=log,
                                         taps=min(6, scene.tapping.taps),
                                         replicas=min(4, scene.ensemble.replicas))
                findings += comparison_lines(leg)
                outputs["lammps"] = str(leg_dir / "lammps.h5")
                outputs["comparison"] = str(leg_dir / "comparison")
            except Exception as exc:  # noqa: BLE001 - keep the EDMD outputs, report the failure
                lammps_error = f"{type(exc).__name__}: {exc}"
                log(f"tapsuite demo: the LAMMPS leg failed: {lammps_error}")

    wall = time.perf_counter() - t0
    lines = [f"tapsuite demo finished in {wall:.0f} s ({executor}). Outputs:"]
    lines += [f"  {k:<10} {v}" for k, v in outputs.items()]
    if findings:
        lines += ["What it finds (each verdict with its power or error; the report says more):"]
        lines += [f"  {x}" for x in findings]
    (out / "OUTPUTS.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines), flush=True)
    outputs["wall_seconds"] = wall
    if lammps_error is not None:
        raise RuntimeError(f"the demo's LAMMPS leg failed ({lammps_error}); the EDMD outputs above are complete")
    return outputs

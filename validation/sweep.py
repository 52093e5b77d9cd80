"""The speed/accuracy trade, measured: a grid of engine settings, cost per tap against the
deviation of <phi>(A) from the most accurate EDMD result, and the Pareto front.

Grid (every point is a full ensemble run of the scene with one setting changed):

* LAMMPS: ``contact_time`` x ``timestep_fraction`` (the ``[lammps]`` table);
* EDMD: tap ``interval`` (the cap) x settling rule (``[settling] rule``: fixed, converged,
  sleep; docs/settling.md) x restitution law (``[restitution]``).

The reference is the EDMD point with the longest interval, the scene's own settling rule
and law. For every point: CPU seconds of this process per tap per replica (one core,
``time.process_time``; wall seconds are recorded beside them, but a shared machine's wall
time measures the neighbours), <phi>(A) per amplitude (per replica the mean over the last half of the
taps, then over replicas) with its standard error, and the deviation
max_A |<phi>(A) - <phi>_ref(A)|. A point is on the Pareto front when no other point is
both cheaper and closer to the reference.

:func:`run_sweep` writes ``sweep.json``, ``sweep.md`` and ``sweep.png`` into a directory,
with each point's results file beside them (``points/<name>.h5``). It is resumable: each
finished point's timing and <phi> go to ``timings.json`` as soon as it ends, and a rerun on
the same directory runs only the points missing there (``tapsuite sweep --resume``;
studies/validation/sweep/run_sweep.py, the committed study, is one call of it).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from analysis.convergence import mean_se, replica_means
from analysis.render import json_safe
from analysis.store import open_results
from edmd.ensemble import run_ensemble

from .lammps_adapter import LAMMPS

__all__ = ["SweepPoint", "sweep_points", "run_sweep", "pareto_front", "point_label"]


@dataclass
class SweepPoint:
    name: str
    engine: str                      # "edmd" | "lammps"
    settings: dict                   # what differs from the scene
    seconds_per_tap: float = math.nan
    phi: dict = field(default_factory=dict)      # repr(A) -> <phi>
    phi_se: dict = field(default_factory=dict)
    deviation: float = math.nan
    reference: bool = False
    pareto: bool = False
    error: str | None = None


def _variant(scene, *, lammps=None, interval=None, settling=None, restitution=None, name="variant"):
    """One grid point's scene: :meth:`edmd.scene.Scene.varied` (the one way to vary a scene)."""
    changes, replace = {}, {}
    if interval is not None:
        changes["tapping"] = {"interval": float(interval)}
    if settling is not None and settling != scene.settling.rule:  # another rule, with its defaults
        replace["settling"] = {"rule": settling}
    if restitution is not None:
        replace["restitution"] = dict(restitution)
    if lammps:
        # a contact time replaces a stiffness and the other way round (exactly one is given)
        other = {"contact_time": "stiffness", "stiffness": "contact_time"}
        changes["lammps"] = {**{other[k]: None for k in lammps if k in other}, **lammps}
    return scene.varied(changes, replace=replace, source=f"{scene.source} [{name}]")


def sweep_points(scene, *, contact_times=(1e-2, 3e-3, 1e-3), fractions=(1 / 10, 1 / 20, 1 / 50),
                 intervals=None, rules=None, laws=None, extra_lammps=()):
    """The grid as (SweepPoint, scene variant) pairs; the first is the EDMD reference.

    ``extra_lammps``: more LAMMPS points, each a dict of ``contact_time``,
    ``timestep_fraction`` and optionally ``interval``.
    """
    intervals = tuple(intervals) if intervals else (scene.tapping.interval,)
    own = scene.settling.rule
    rules = [own] + [r for r in (rules or ("fixed", "converged", "sleep")) if r != own]
    laws = list(laws) if laws else [dict(scene.restitution)]
    out = []
    ref_interval = max(intervals)
    for law in [dict(scene.restitution)] + [l for l in laws if dict(l) != dict(scene.restitution)]:
        for iv in sorted(intervals, reverse=True):
            for rule in rules:
                settings = {"interval": iv, "settling": rule, "restitution": law}
                name = f"edmd-{len(out):02d}"
                p = SweepPoint(name, "edmd", settings)
                p.reference = (law == dict(scene.restitution) and iv == ref_interval and rule == own)
                try:
                    variant = _variant(scene, interval=iv, settling=rule, restitution=law, name=name)
                except Exception as exc:  # noqa: BLE001 - e.g. a window longer than the interval
                    p.error = f"{type(exc).__name__}: {exc}"
                    variant = None
                out.append((p, variant))
    for t_c in contact_times:
        for f in fractions:
            settings = {"contact_time": t_c, "timestep_fraction": f}
            name = f"lammps-{len(out):02d}"
            try:
                variant = _variant(scene, lammps={"contact_time": t_c, "timestep_fraction": f}, name=name)
            except Exception as exc:  # noqa: BLE001 - reported on the point
                p = SweepPoint(name, "lammps", settings, error=f"{type(exc).__name__}: {exc}")
                out.append((p, None))
                continue
            out.append((SweepPoint(name, "lammps", settings), variant))
    for settings in extra_lammps:
        settings = dict(settings)
        name = f"lammps-{len(out):02d}"
        table = {k: settings[k] for k in ("contact_time", "timestep_fraction")}
        try:
            variant = _variant(scene, lammps=table, interval=settings.get("interval"), name=name)
        except Exception as exc:  # noqa: BLE001 - reported on the point
            out.append((SweepPoint(name, "lammps", settings, error=f"{type(exc).__name__}: {exc}"), None))
            continue
        out.append((SweepPoint(name, "lammps", settings), variant))
    return out


def _phi(path, tail_frac: float = 0.5):
    res = open_results(path)
    nv = res.n_particles * math.pi / 6.0
    first = max(1, res.taps - max(1, int(res.taps * tail_frac)) + 1)
    phi, se = {}, {}
    for a in res.amplitudes:
        phi[repr(a)], se[repr(a)], _ = mean_se(replica_means(nv / res.volumes(a), first, res.completed(a)))
    return phi, se


def pareto_front(points: list[SweepPoint]) -> None:
    """Mark ``pareto`` on every finite point no other point beats in both cost and deviation."""
    ok = [p for p in points if p.error is None and math.isfinite(p.seconds_per_tap)
          and math.isfinite(p.deviation)]
    for p in ok:
        p.pareto = not any(q is not p and q.seconds_per_tap <= p.seconds_per_tap
                           and q.deviation <= p.deviation
                           and (q.seconds_per_tap < p.seconds_per_tap or q.deviation < p.deviation)
                           for q in ok)


def _key(settings: dict) -> str:
    return json.dumps(settings, sort_keys=True)


def _save(path: Path, timings: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(timings, indent=1) + "\n")
    os.replace(tmp, path)  # a killed sweep leaves the last complete timings


def run_sweep(scene, outdir, *, contact_times=(1e-2, 3e-3, 1e-3), fractions=(1 / 10, 1 / 20, 1 / 50),
              intervals=None, rules=None, laws=None, extra_lammps=(), skip=None, run=True,
              keep_points=True, log=print) -> list[SweepPoint]:
    """Run the grid on ``scene`` (use a small ensemble) into ``outdir``; write the table and figure.

    Resumable: a point whose settings are in ``outdir/timings.json`` is not run again.
    ``skip``: {settings key (JSON, sorted keys): reason} of points not to run (a budget).
    ``run=False`` runs nothing (redraws from ``timings.json``). ``keep_points=False``
    removes the points' results files at the end.
    """
    out = Path(outdir)
    pts_dir = out / "points"
    pts_dir.mkdir(parents=True, exist_ok=True)
    tfile = out / "timings.json"
    timings = json.loads(tfile.read_text()) if tfile.exists() else {}
    skip = dict(skip or {})
    grid = sweep_points(scene, contact_times=contact_times, fractions=fractions, intervals=intervals,
                        rules=rules, laws=laws, extra_lammps=extra_lammps)
    units = scene.ensemble.replicas * len(scene.tapping.amplitudes) * scene.tapping.taps
    for p, variant in grid:
        key = _key(p.settings)
        if key not in timings and key in skip:
            p.error = skip[key]
            continue
        if variant is None:
            log(f"tapsuite sweep: {p.name} {p.settings}: {p.error}")
            continue
        if key not in timings:
            if not run:
                p.error = "not run"
                continue
            path = pts_dir / f"{p.name}.h5"
            c0, w0 = time.process_time(), time.perf_counter()
            try:
                if p.engine == "edmd":
                    run_ensemble(variant, path, force=True, quiet=True, log=lambda *a: None)
                else:
                    run_ensemble(variant, path, engine=LAMMPS, force=True, quiet=True, log=lambda *a: None)
            except Exception as exc:  # noqa: BLE001 - a failed point is a result of the sweep
                timings[key] = {"error": f"{type(exc).__name__}: {str(exc)[:400]}"}
            else:
                timings[key] = {"cpu": (time.process_time() - c0) / units,
                                "wall": (time.perf_counter() - w0) / units}
                timings[key]["phi"], timings[key]["phi_se"] = _phi(path)
            _save(tfile, timings)
        t = timings[key]
        if "error" in t:
            p.error = t["error"]
            log(f"tapsuite sweep: {p.name} {p.settings}: {p.error}")
        else:
            p.seconds_per_tap, p.phi, p.phi_se = t["cpu"], t["phi"], t["phi_se"]
            log(f"tapsuite sweep: {p.name} {p.settings}: {p.seconds_per_tap:.3g} CPU s/tap")
    points = [p for p, _ in grid]
    ref = next(p for p in points if p.reference)
    if ref.error is None and ref.phi:
        for p in points:
            if p.error is None and p.phi:
                p.deviation = max(abs(p.phi[k] - ref.phi[k]) for k in ref.phi)
    pareto_front(points)
    _write(points, scene, out, timings)
    if not keep_points:
        for f in pts_dir.glob("*.h5"):
            f.unlink()
        pts_dir.rmdir()
    return points


def point_label(p: SweepPoint, scene) -> str:
    """A short label of a point's settings (the figure's annotations, the table)."""
    s = p.settings
    if p.engine == "lammps":
        iv = s.get("interval", scene.tapping.interval)
        return f"L t_c={s['contact_time']:g} dt=t_c/{round(1 / s['timestep_fraction'])} T={iv:g}"
    law = s["restitution"]
    if law.get("law") == "power":
        lw = f"p={law['p']:g}"
    elif law.get("law") == "threshold":
        lw = f"thr u_c={law['u_c']:g}"
    else:
        lw = str(law.get("law"))
    return f"E {lw} T={s['interval']:g} {s.get('settling', 'fixed')}"


def _write(points, scene, out: Path, timings: dict) -> None:
    import matplotlib  # optional heavy import: only the figure needs it
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    ref = next(p for p in points if p.reference)
    se_ref = max(ref.phi_se.values()) if ref.phi_se else math.nan
    doc = {"scene": str(scene.source), "n_particles": scene.system.n_particles,
           "replicas": scene.ensemble.replicas, "taps": scene.tapping.taps,
           "amplitudes": list(scene.tapping.amplitudes),
           "deviation": "max over A of |<phi>(A) - <phi>_ref(A)|, <phi> from V = Lx Ly (max z + 1/2), "
                        "per replica the mean over the second half of the taps",
           "cost": "CPU seconds of one process per tap per replica (wall in 'wall_seconds_per_tap')",
           "reference_standard_error": se_ref,
           "points": []}
    for p in points:
        d = dataclasses.asdict(p)
        d["label"] = point_label(p, scene)
        d["wall_seconds_per_tap"] = timings.get(_key(p.settings), {}).get("wall")
        doc["points"].append(d)
    (out / "sweep.json").write_text(json.dumps(json_safe(doc), indent=1) + "\n")

    ok = [p for p in points if p.error is None and math.isfinite(p.deviation)]
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for eng, mk, c in (("edmd", "o", "C0"), ("lammps", "s", "C3")):
        ps = [p for p in ok if p.engine == eng and not p.reference]
        ax.scatter([p.seconds_per_tap for p in ps], [p.deviation for p in ps], marker=mk, c=c,
                   label=eng, alpha=0.8, zorder=3)
    if ref in ok:
        ax.scatter([ref.seconds_per_tap], [0.0], marker="*", s=160, c="k", label="EDMD reference", zorder=4)
    front = sorted((p for p in ok if p.pareto), key=lambda p: p.seconds_per_tap)
    ax.step([p.seconds_per_tap for p in front], [p.deviation for p in front], "k--", lw=1,
            where="post", label="Pareto front")
    ax.scatter([p.seconds_per_tap for p in front], [p.deviation for p in front], s=120,
               facecolors="none", edgecolors="k", zorder=5)
    if math.isfinite(se_ref):
        ax.axhspan(0, 2 * se_ref, color="0.85", zorder=0, label="2 x s.e. of the reference (noise)")
    for p in ok:
        ax.annotate(point_label(p, scene), (p.seconds_per_tap, p.deviation), fontsize=5.5,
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
    lines = [f"# Speed/accuracy sweep: {scene.source}", "",
             f"N = {scene.system.n_particles}, {scene.ensemble.replicas} replicas, "
             f"{scene.tapping.taps} taps, A = {list(scene.tapping.amplitudes)}. "
             f"Deviation: {doc['deviation']}; cost: {doc['cost']}.", "",
             "| point | settings | CPU s/tap | " + " | ".join(f"<phi>({a})" for a in amps)
             + " | deviation | Pareto | note |",
             "|---|---|---|" + "---|" * len(amps) + "---|---|---|"]
    for p in points:
        cost = f"{p.seconds_per_tap:.3g}" if math.isfinite(p.seconds_per_tap) else ""
        phis = " | ".join(f"{p.phi[a]:.4f} ± {p.phi_se[a]:.4f}" if a in p.phi else "" for a in amps)
        dev = "ref" if p.reference else (f"{p.deviation:.4f}" if math.isfinite(p.deviation) else "")
        lines.append(f"| {p.name} | {point_label(p, scene)} | {cost} | {phis} | {dev} | "
                     f"{'yes' if p.pareto else ''} | {(p.error or '')[:90]} |")
    lines += ["", "![sweep](sweep.png)"]
    (out / "sweep.md").write_text("\n".join(lines) + "\n")

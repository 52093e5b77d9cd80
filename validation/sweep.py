"""The speed/accuracy trade, measured: a grid of engine settings, cost per tap against the
deviation of <phi>(A) from the most accurate EDMD result, and the Pareto front.

Grid (every point is a full ensemble run of the scene with one setting changed):

* LAMMPS: ``contact_time`` x ``timestep_fraction`` (the ``[lammps]`` table), each tap ended
  as the scene's ``[lammps]`` table says (at rest by default) within the scene's cap;
* EDMD: settling rule (``[settling]``: a rule name with its defaults, or a whole table such
  as a looser converged rule; docs/settling.md) x restitution law (``[restitution]``). A rule
  that ends the interval itself (converged, sleep) runs at the scene's ``[tapping] interval``,
  the cap; the ``fixed`` rule runs at each of ``intervals``, which are then its speed knob.

The reference is the scene's own rule and law (a scene whose own rule is ``fixed``: the
longest interval). For every point: CPU seconds of this process per tap per replica (one
core, ``time.process_time``; the preparation left out by the taps' share of the events; wall
seconds are recorded beside them, but a shared machine's wall time measures the
neighbours), <phi>(A) per amplitude (per replica the mean over the
last half of the taps, then over replicas) with its standard error, how many measurements
reached the cap unsettled, and the deviation from the reference: per amplitude the paired
mean difference over replicas (every point runs the scene's seeds, so replica r of every
point starts from the same preparation protocol and seed; under the same law, from the same
bed) with its standard error, and the deviation max_A |d(A)| with the error of that A's d.
A point is on the Pareto front when no other point is both cheaper and closer to the
reference.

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

import numpy as np

from analysis.convergence import mean_se, replica_means
from analysis.io import settling_counts
from analysis.render import json_safe
from analysis.store import open_results
from edmd.ensemble import run_ensemble

from .lammps_adapter import LAMMPS

__all__ = ["SweepPoint", "sweep_points", "run_sweep", "pareto_front", "point_label", "figure_label"]


@dataclass
class SweepPoint:
    name: str
    engine: str                      # "edmd" | "lammps"
    settings: dict                   # what differs from the scene
    seconds_per_tap: float = math.nan
    phi: dict = field(default_factory=dict)      # repr(A) -> <phi>
    phi_se: dict = field(default_factory=dict)
    deviation: float = math.nan
    deviation_se: float = math.nan               # the standard error of the paired d at the A of the max
    difference: dict = field(default_factory=dict)     # repr(A) -> paired <phi> - <phi>_ref
    difference_se: dict = field(default_factory=dict)
    unsettled: dict = field(default_factory=dict)      # repr(A) -> [unsettled, measured]
    reference: bool = False
    pareto: bool = False
    error: str | None = None


def _rule_name(rule) -> str:
    return rule if isinstance(rule, str) else str(rule["rule"])


def _variant(scene, *, lammps=None, interval=None, settling=None, restitution=None, name="variant"):
    """One grid point's scene: :meth:`edmd.scene.Scene.varied` (the one way to vary a scene).
    ``settling``: a rule name (the scene's own table if it is the scene's rule, else the
    rule's defaults) or a whole ``[settling]`` table."""
    changes, replace = {}, {}
    if interval is not None:
        changes["tapping"] = {"interval": float(interval)}
    if isinstance(settling, dict):
        replace["settling"] = dict(settling)
    elif settling is not None and settling != scene.settling.rule:  # another rule, with its defaults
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

    ``rules``: rule names or ``[settling]`` tables; the scene's own rule is always in the
    grid, first. ``intervals``: the ``fixed`` rule's intervals (default: the scene's); every
    other rule runs at the scene's cap. ``extra_lammps``: more LAMMPS points, each a dict of
    ``contact_time``, ``timestep_fraction`` and optionally ``interval``.
    """
    cap = float(scene.tapping.interval)
    intervals = tuple(float(i) for i in intervals) if intervals else (cap,)
    own = scene.settling.rule
    rules = [own] + [r for r in (rules or ("fixed", "converged", "sleep")) if r != own]
    laws = list(laws) if laws else [dict(scene.restitution)]
    out = []
    for law in [dict(scene.restitution)] + [l for l in laws if dict(l) != dict(scene.restitution)]:
        for rule in rules:
            fixed = _rule_name(rule) == "fixed"
            for iv in (sorted(intervals, reverse=True) if fixed else (cap,)):
                settings = {"interval": iv, "settling": rule, "restitution": law}
                name = f"edmd-{len(out):02d}"
                p = SweepPoint(name, "edmd", settings)
                p.reference = (law == dict(scene.restitution) and rule == own
                               and (own != "fixed" or iv == max(intervals)))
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


def _measure(path, tail_frac: float = 0.5) -> dict:
    """A finished point's results: <phi>(A) ± s.e., the replicas' own tail means (for the
    paired difference) and [unsettled, measured] per amplitude."""
    res = open_results(path)
    nv = res.n_particles * math.pi / 6.0
    first = max(1, res.taps - max(1, int(res.taps * tail_frac)) + 1)
    phi, se, reps = {}, {}, {}
    for a in res.amplitudes:
        m = replica_means(nv / res.volumes(a), first, res.completed(a))
        phi[repr(a)], se[repr(a)], _ = mean_se(m)
        reps[repr(a)] = [float(x) for x in m]
    counts = settling_counts(res)
    unsettled = {repr(a): [c["unsettled"], c["measured"]] for a, c in counts.items()}
    # the taps' share of the run's events (EDMD) or timesteps (LAMMPS): tap 0 is the preparation
    events = np.concatenate([res.events(a)[res.completed(a)] for a in res.amplitudes])
    share = float(events[:, 1:].sum() / events.sum()) if events.sum() > 0 else 1.0
    return {"phi": phi, "phi_se": se, "phi_replicas": reps, "unsettled": unsettled, "tap_share": share}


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
        if key in timings and "error" not in timings[key] and "tap_share" not in timings[key]:
            del timings[key]  # a point of an older sweep (no per-replica values, no tap share): run it again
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
                cpu, wall = (time.process_time() - c0) / units, (time.perf_counter() - w0) / units
                timings[key] = _measure(path)
                # the cost of a tap: the run's CPU times the taps' share of its events (the
                # preparation excluded; an event's cost taken as the same in both)
                timings[key].update(cpu=cpu * timings[key]["tap_share"], cpu_with_preparation=cpu,
                                    wall=wall)
            _save(tfile, timings)
        t = timings[key]
        if "error" in t:
            p.error = t["error"]
            log(f"tapsuite sweep: {p.name} {p.settings}: {p.error}")
        else:
            p.seconds_per_tap, p.phi, p.phi_se = t["cpu"], t["phi"], t["phi_se"]
            p.unsettled = t.get("unsettled", {})
            log(f"tapsuite sweep: {p.name} {p.settings}: {p.seconds_per_tap:.3g} CPU s/tap")
    points = [p for p, _ in grid]
    ref = next(p for p in points if p.reference)
    ref_reps = timings.get(_key(ref.settings), {}).get("phi_replicas", {})
    if ref.error is None and ref_reps:
        for p in points:
            reps = timings.get(_key(p.settings), {}).get("phi_replicas", {}) if p.error is None else {}
            if not reps:
                continue
            for k in ref_reps:
                # the paired difference: the mean and error of the replicas' own differences
                p.difference[k], p.difference_se[k], _ = mean_se(np.subtract(reps[k], ref_reps[k]))
            worst = max(ref_reps, key=lambda k: abs(p.difference[k]))
            p.deviation, p.deviation_se = abs(p.difference[worst]), p.difference_se[worst]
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
    rule = s.get("settling", "fixed")
    if isinstance(rule, dict):  # a whole table: its name and what it sets
        rule = " ".join([str(rule["rule"])] + [f"{k}={v:g}" if isinstance(v, (int, float)) else f"{k}={v}"
                                               for k, v in rule.items() if k != "rule"])
    return f"E {lw} T={s['interval']:g} {rule}"


def figure_label(p: SweepPoint) -> str:
    """A few characters per point for the figure (the table has the whole settings)."""
    s = p.settings
    if p.engine == "lammps":
        return f"L {s['contact_time']:g} /{round(1 / s['timestep_fraction'])}"
    law = s["restitution"]
    lw = f"p{law['p']:g}" if law.get("law") == "power" else ("thr" if law.get("law") == "threshold" else str(law.get("law")))
    rule = s.get("settling", "fixed")
    if isinstance(rule, dict):
        rule = f"w{rule.get('window', '')}/{rule.get('tolerance', '')}".replace(".0/", "/")
    elif rule == "fixed":
        rule = f"T{s['interval']:g}"
    elif rule == "converged":
        rule = "conv"
    return f"{lw} {rule}"


def _write(points, scene, out: Path, timings: dict) -> None:
    import matplotlib  # optional heavy import: only the figure needs it
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    ref = next(p for p in points if p.reference)
    doc = {"scene": str(scene.source), "n_particles": scene.system.n_particles,
           "replicas": scene.ensemble.replicas, "taps": scene.tapping.taps,
           "amplitudes": list(scene.tapping.amplitudes),
           "deviation": "max over A of |d(A)|, d(A) the paired mean over replicas of <phi>_r(A) - "
                        "<phi>_ref,r(A) (replica r of every point runs the scene's seed r), <phi>_r from "
                        "V = Lx Ly (max z + 1/2), the mean over the second half of replica r's taps; "
                        "deviation_se: the standard error of that A's d",
           "cost": "CPU seconds of one process per tap per replica, the preparation excluded: the run's "
                   "CPU times the taps' share of its events or timesteps (an event taken to cost the same "
                   "in the preparation and the taps; a LAMMPS point's EDMD preparation stays in). Wall "
                   "seconds, the preparation included, in 'wall_seconds_per_tap'",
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
        ax.errorbar([p.seconds_per_tap for p in ps], [p.deviation for p in ps],
                    yerr=[p.deviation_se if math.isfinite(p.deviation_se) else 0.0 for p in ps],
                    fmt=mk, c=c, ms=5, elinewidth=0.8, capsize=2, label=f"{eng} (± s.e. of the paired d)",
                    alpha=0.8, zorder=3)
    if ref in ok:
        ax.scatter([ref.seconds_per_tap], [0.0], marker="*", s=160, c="k", label="EDMD reference", zorder=4)
    front = sorted((p for p in ok if p.pareto), key=lambda p: p.seconds_per_tap)
    ax.step([p.seconds_per_tap for p in front], [p.deviation for p in front], "k--", lw=1,
            where="post", label="Pareto front")
    ax.scatter([p.seconds_per_tap for p in front], [p.deviation for p in front], s=120,
               facecolors="none", edgecolors="k", zorder=5)
    for p in ok:
        ax.annotate(figure_label(p), (p.seconds_per_tap, p.deviation), fontsize=6,
                    xytext=(3, 2), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=0.01, linscale=0.5)
    ax.set_ylim(-0.001, 1.0)
    ax.set_xlabel("cost: CPU seconds per tap per replica (one core)")
    ax.set_ylabel(r"deviation max$_A$ |d(A)| of the packing fraction $\phi$ (dimensionless)")
    ax.set_title(f"N = {scene.system.n_particles}, {scene.ensemble.replicas} replicas x "
                 f"{scene.tapping.taps} taps, A = {list(scene.tapping.amplitudes)}\n"
                 "labels: law (p2, p3, thr) and rule (conv, sleep, T = fixed interval, w = window/tolerance); "
                 "L = LAMMPS t_c /dt", fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "sweep.png", dpi=120)
    plt.close(fig)

    amps = [repr(float(a)) for a in scene.tapping.amplitudes]
    lines = [f"# Speed/accuracy sweep: {scene.source}", "",
             f"N = {scene.system.n_particles}, {scene.ensemble.replicas} replicas, "
             f"{scene.tapping.taps} taps, A = {list(scene.tapping.amplitudes)}. "
             f"Deviation: {doc['deviation']}; cost: {doc['cost']}. Unsettled: the measurements "
             "that reached the cap before the point's rule saw the packing settle (EDMD counts the prepared "
             "beds too, which its rule settles; LAMMPS its taps only; blank where the "
             "rule checks nothing: fixed).", "",
             "| point | settings | CPU s/tap | " + " | ".join(f"<phi>({a})" for a in amps)
             + " | " + " | ".join(f"d({a})" for a in amps) + " | unsettled | deviation | Pareto | note |",
             "|---|---|---|" + "---|" * (2 * len(amps)) + "---|---|---|---|"]
    for p in points:
        cost = f"{p.seconds_per_tap:.3g}" if math.isfinite(p.seconds_per_tap) else ""
        phis = " | ".join(f"{p.phi[a]:.4f} ± {p.phi_se[a]:.4f}" if a in p.phi else "" for a in amps)
        diffs = " | ".join("" if p.reference or a not in p.difference else
                           f"{p.difference[a]:+.4f} ± {p.difference_se[a]:.4f}" for a in amps)
        dev = "ref" if p.reference else (f"{p.deviation:.4f} ± {p.deviation_se:.4f}"
                                         if math.isfinite(p.deviation) else "")
        uns = sum(v[0] for v in p.unsettled.values()), sum(v[1] for v in p.unsettled.values())
        unsettled = f"{uns[0]} of {uns[1]}" if p.unsettled else ""
        lines.append(f"| {p.name} | {point_label(p, scene)} | {cost} | {phis} | {diffs} | {unsettled} | {dev} | "
                     f"{'yes' if p.pareto else ''} | {(p.error or '')[:90]} |")
    lines += ["", "![sweep](sweep.png)"]
    (out / "sweep.md").write_text("\n".join(lines) + "\n")

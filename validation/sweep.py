"""The speed/accuracy trade, measured: a grid of engine settings, cost per tap against the
deviation of <phi>(A) from the most accurate EDMD result, and the Pareto front.

Grid (every point is a full ensemble run of the scene with one setting changed):

* LAMMPS: ``contact_time`` x ``timestep_fraction`` (the ``[lammps]`` table);
* EDMD: tap ``interval`` (the cap) x settling rule (``[settling] rule``: fixed, converged,
  sleep; docs/settling.md) x restitution law (``[restitution]``).

The reference is the EDMD point with the longest interval, the scene's own settling rule
and law. For every point: wall-clock seconds per tap per replica (one process, measured
by running it), <phi>(A) per amplitude (per replica the mean over the last half of the
taps, then over replicas) with its standard error, and the deviation
max_A |<phi>(A) - <phi>_ref(A)|. A point is on the Pareto front when no other point is
both cheaper and closer to the reference.

:func:`run_sweep` writes ``sweep.json``, ``sweep.md`` and ``sweep.png`` into a directory,
with each point's results file beside them (``points/<name>.h5``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["SweepPoint", "sweep_points", "run_sweep", "pareto_front"]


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
    from edmd.scene import SettlingSpec
    from edmd.scene_variant import scene_variant

    tapping = scene.tapping
    if interval is not None:
        tapping = dataclasses.replace(tapping, interval=float(interval))
    rule = scene.settling
    if settling is not None and settling != rule.rule:  # another rule, with its defaults
        rule = SettlingSpec(rule=settling, params={})
    return scene_variant(scene, name, tapping=tapping, settling=rule,
                         lammps=dict(scene.lammps or {}, **(lammps or {})),
                         restitution=dict(restitution) if restitution is not None else scene.restitution)


def sweep_points(scene, *, contact_times=(1e-2, 3e-3, 1e-3), fractions=(1 / 10, 1 / 20, 1 / 50),
                 intervals=None, rules=None, laws=None):
    """The grid as (SweepPoint, scene variant) pairs; the first is the EDMD reference."""
    from edmd.scene_variant import scene_variant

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
            table = {k: v for k, v in (scene.lammps or {}).items() if k != "stiffness"}
            table.update(contact_time=t_c, timestep_fraction=f)
            try:
                variant = scene_variant(scene, name, lammps=table)
            except Exception as exc:  # noqa: BLE001 - reported on the point
                p = SweepPoint(name, "lammps", settings, error=f"{type(exc).__name__}: {exc}")
                out.append((p, None))
                continue
            out.append((SweepPoint(name, "lammps", settings), variant))
    return out


def _phi(path, tail_frac: float = 0.5):
    from analysis.convergence import mean_se, replica_means
    from analysis.store import open_results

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


def run_sweep(scene, outdir, *, contact_times=(1e-2, 3e-3, 1e-3), fractions=(1 / 10, 1 / 20, 1 / 50),
              intervals=None, rules=None, laws=None, log=print) -> list[SweepPoint]:
    """Run the grid on ``scene`` (use a small ensemble); write the table and figure."""
    from edmd.ensemble import run_ensemble

    from .lammps_adapter import LAMMPS

    out = Path(outdir)
    (out / "points").mkdir(parents=True, exist_ok=True)
    grid = sweep_points(scene, contact_times=contact_times, fractions=fractions,
                        intervals=intervals, rules=rules, laws=laws)
    units = scene.ensemble.replicas * len(scene.tapping.amplitudes) * scene.tapping.taps
    for p, variant in grid:
        if variant is None:
            log(f"tapsuite sweep: {p.name} {p.settings}: {p.error}")
            continue
        path = out / "points" / f"{p.name}.h5"
        t0 = time.perf_counter()
        try:
            if p.engine == "edmd":
                run_ensemble(variant, path, force=True, quiet=True, log=lambda *a: None)
            else:
                run_ensemble(variant, path, engine=LAMMPS, force=True, quiet=True, log=lambda *a: None)
        except Exception as exc:  # noqa: BLE001 - a failed point is a result of the sweep
            p.error = f"{type(exc).__name__}: {str(exc)[:400]}"
            log(f"tapsuite sweep: {p.name} {p.settings}: {p.error}")
            continue
        p.seconds_per_tap = (time.perf_counter() - t0) / units
        p.phi, p.phi_se = _phi(path)
        log(f"tapsuite sweep: {p.name} {p.settings}: {p.seconds_per_tap:.3g} s/tap")
    points = [p for p, _ in grid]
    ref = next(p for p in points if p.reference)
    if ref.error is None:
        for p in points:
            if p.error is None and p.phi:
                p.deviation = max(abs(p.phi[k] - ref.phi[k]) for k in ref.phi)
    pareto_front(points)
    _write(points, scene, out)
    return points


def _write(points, scene, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from analysis.render import json_safe

    doc = {"scene": str(scene.source), "n_particles": scene.system.n_particles,
           "replicas": scene.ensemble.replicas, "taps": scene.tapping.taps,
           "amplitudes": list(scene.tapping.amplitudes),
           "deviation": "max over A of |<phi>(A) - <phi>_ref(A)|",
           "cost": "wall seconds per tap per replica, one process",
           "points": [dataclasses.asdict(p) for p in points]}

    (out / "sweep.json").write_text(json.dumps(json_safe(doc), indent=2) + "\n")
    ok = [p for p in points if p.error is None and math.isfinite(p.deviation)]
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    for eng, mk in (("edmd", "o"), ("lammps", "s")):
        ps = [p for p in ok if p.engine == eng]
        ax.scatter([p.seconds_per_tap for p in ps], [p.deviation for p in ps], marker=mk,
                   label=eng, alpha=0.8)
    front = sorted((p for p in ok if p.pareto), key=lambda p: p.seconds_per_tap)
    ax.plot([p.seconds_per_tap for p in front], [p.deviation for p in front], "k--", lw=1,
            label="Pareto front")
    for p in ok:
        ax.annotate(p.name, (p.seconds_per_tap, p.deviation), fontsize=6)
    ax.set_xscale("log")
    ax.set_xlabel("cost: seconds per tap per replica")
    ax.set_ylabel("max_A |<phi>(A) - <phi>_ref(A)|")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "sweep.png", dpi=110)
    plt.close(fig)
    lines = [f"# Speed/accuracy sweep: {scene.source}", "",
             f"N = {scene.system.n_particles}, {scene.ensemble.replicas} replicas, "
             f"{scene.tapping.taps} taps, A = {list(scene.tapping.amplitudes)}. "
             f"Deviation: {doc['deviation']}; cost: {doc['cost']}.", "",
             "| point | engine | settings | s/tap | deviation | Pareto | note |", "|---|---|---|---|---|---|---|"]
    for p in points:
        s = ", ".join(f"{k}={v}" for k, v in p.settings.items() if k != "restitution")
        if p.engine == "edmd":
            s += f", law={p.settings['restitution'].get('law')}"
        dev = "ref" if p.reference else (f"{p.deviation:.4g}" if math.isfinite(p.deviation) else "")
        cost = f"{p.seconds_per_tap:.3g}" if math.isfinite(p.seconds_per_tap) else ""
        lines.append(f"| {p.name} | {p.engine} | {s} | {cost} | {dev} | {'yes' if p.pareto else ''} | "
                     f"{(p.error or '')[:120]} |")
    lines += ["", "![sweep](sweep.png)"]
    (out / "sweep.md").write_text("\n".join(lines) + "\n")

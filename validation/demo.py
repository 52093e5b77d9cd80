"""The demo's LAMMPS leg: a few replicas of the demo scene through LAMMPS, and a comparison.

:func:`run_lammps_leg` takes the demo scene and the EDMD results file the demo wrote, runs
the first ``replicas`` replicas (the same prepared beds as the EDMD ensemble: same replica
seeds) at ``amplitudes`` for ``taps`` taps through LAMMPS, and writes the engine-vs-engine
report (:func:`validation.compare.write_comparison`) comparing them with the same
replicas' first ``taps`` taps in the EDMD file (the two stores hold different scenes by
design, so the comparison runs with ``allow_different`` and its report lists the
differences as a warning). The demo scene needs no ``[lammps]``
table: without one the leg uses :data:`DEFAULT_LAMMPS` and, for a non-constant law, the
law's high-speed e (``power``: e0; ``threshold``/``tc``: e) as LAMMPS's constant e.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable
from edmd.ensemble import run_ensemble
from edmd.snapshots import snapshot_dir_for

from .compare import write_comparison
from .lammps_adapter import LAMMPS

__all__ = ["DEFAULT_LAMMPS", "lammps_leg_scene", "run_lammps_leg"]

#: [lammps] table of the demo leg when the scene has none
DEFAULT_LAMMPS = {"contact_time": 1e-2, "timestep_fraction": 0.05}


def _high_speed_e(restitution) -> float:
    law = restitution.get("law")
    if law == "power":
        return float(restitution["e0"])
    if law in ("threshold", "tc", "constant"):
        return float(restitution["e"])
    raise ValueError(f"no high-speed restitution for law {law!r}")


def lammps_leg_scene(scene, *, amplitudes=None, replicas: int = 4, taps: int = 10):
    """The demo scene cut down to the LAMMPS leg (and given a [lammps] table if it has none):
    :meth:`edmd.scene.Scene.varied`, the one way to vary a scene."""
    table = dict(scene.lammps) if scene.lammps else dict(DEFAULT_LAMMPS)
    if scene.restitution.get("law") != "constant" and "restitution" not in table:
        table["restitution"] = _high_speed_e(scene.restitution)
    amps = tuple(float(a) for a in (amplitudes or scene.tapping.amplitudes))
    missing = [a for a in amps if a not in scene.tapping.amplitudes]
    if missing:
        raise ValueError(f"amplitudes {missing} are not in the scene's [tapping] amplitudes")
    changes = {"tapping": {"amplitudes": list(amps), "taps": int(taps)},
               "ensemble": {"replicas": int(replicas)}, "trajectory": None}
    if scene.snapshots is not None:
        # LAMMPS snapshots only where the EDMD store has them too (the comparison pairs them)
        keep_r = [r for r in scene.snapshots.replicas if r < replicas]
        keep_a = [a for a in scene.snapshot_amplitudes() if a in amps]
        changes["snapshots"] = {"replicas": keep_r, "amplitudes": keep_a} if keep_r and keep_a else None
    return scene.varied(changes, replace={"lammps": table}, source=f"{scene.source} [LAMMPS leg]")


def run_lammps_leg(scene, edmd_results, outdir, *, amplitudes=None, replicas: int = 4,
                   taps: int = 10, executor=None, log: Callable = print) -> dict:
    """Run the LAMMPS leg into ``outdir/lammps.h5`` and compare it with ``edmd_results``.

    Returns the comparison results (see :class:`validation.compare.EngineComparison`);
    the report is in ``outdir/comparison/``.
    """

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    leg = lammps_leg_scene(scene, amplitudes=amplitudes, replicas=replicas, taps=taps)
    store = out / "lammps.h5"
    log(f"tapsuite demo: LAMMPS leg: {replicas} replicas x {len(leg.tapping.amplitudes)} "
        f"amplitudes x {taps} taps (contact_time {leg.lammps.get('contact_time')})")
    run_ensemble(leg, store, engine=LAMMPS, executor=executor, force=True, quiet=True, log=log)
    edmd_snaps, lammps_snaps = snapshot_dir_for(edmd_results), snapshot_dir_for(store)
    snapshots = (edmd_snaps, lammps_snaps) if edmd_snaps.is_dir() and lammps_snaps.is_dir() else None
    # the leg is the EDMD scene cut down (fewer replicas, taps, amplitudes): the scenes differ by
    # design, so the comparison is allowed and says so (a warning at the top of its report)
    res = write_comparison(edmd_results, store, out / "comparison", tail=max(1, taps // 2),
                           snapshots=snapshots, allow_different=True)
    for w in res.get("warnings", ()):
        log(f"tapsuite demo: LAMMPS leg: {w}")
    return res

"""The LAMMPS engine: one replica through LAMMPS, as an :class:`edmd.engines.Engine` (:data:`LAMMPS`).

Each work unit is a pure function of (scene, amplitude, replica, seed): it prepares the
replica's bed with the EDMD engine exactly as the EDMD ensemble does
(:func:`edmd.ensemble.prepare_scene_bed` with the scene's replica seed), writes it as a
LAMMPS data file and taps it in LAMMPS (:func:`validation.lammps_engine.run_lammps_taps`).
So the two ensembles are paired replica by replica, and tap 0 is the same bed.

Run by the one runner, ``edmd.ensemble.run_ensemble(scene, out, engine=LAMMPS)``, on any
executor (serial, process pool, Dask: one LAMMPS instance per process; or W units at a time
as ``-partition`` worlds of one ``mpirun``, :class:`validation.lammps_partition.PartitionExecutor`).
The store gets ``engine = "lammps"``, the LAMMPS version, the effective scene, the same
replica seeds, ``events`` = timesteps per interval, and two extra per-tap fields:
``max_overlap`` (largest overlap in the interval, diameters) and ``tapped`` (spheres tapped).
The validated ``[lammps]`` parameters (stiffness, timestep, contact time, guard, restitution
used) are in the file's metadata under ``"lammps"``. The timestep guard runs before any work
(``check``); an overlap-guard error in any unit stops the run (``fatal``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from edmd.engines import Engine
from edmd.ensemble import prepare_scene_bed
from edmd.scene import Scene

from .lammps_engine import OverlapGuardError, export_bed, run_lammps_taps
from .lammps_runtime import lammps_version
from .lammps_scene import LammpsSceneError, lammps_setup

__all__ = ["LAMMPS", "EXTRA_PER_TAP", "run_lammps_unit", "soft_sphere_metadata"]

EXTRA_PER_TAP = ("max_overlap", "tapped")


def unit_result(s, t0: float) -> dict:
    """A soft-sphere leg's tap series (LAMMPS or LIGGGHTS) as the runner's per-tap arrays:
    ``events`` counts timesteps; ``t0``: the unit's perf_counter start."""
    return {
        "frames": s.frames,
        "volumes": s.volumes, "bulk_volumes": s.bulk_volumes,
        "kinetic_energy": s.kinetic_energy, "events": s.steps.astype(np.int64),
        "max_overlap": s.max_overlap, "tapped": s.tapped.astype(np.float64),
        "wall_seconds": time.perf_counter() - t0,
    }


def run_lammps_unit(scene_text: str, amplitude: float, replica: int, seed: int, snapshot_every: int = 0,
                    source: str = "<lammps work unit scene>") -> dict:
    """One replica at one amplitude through LAMMPS: the per-tap arrays (``frames`` with
    ``snapshot_every`` > 0, as :func:`edmd.ensemble.run_unit`)."""
    t0 = time.perf_counter()
    scene = Scene.loads(scene_text, source=source)
    setup = lammps_setup(scene)
    sim = prepare_scene_bed(scene, seed)
    with tempfile.TemporaryDirectory(prefix="tapsuite-lammps-") as d:
        data = export_bed(sim, Path(d) / f"A{amplitude!r}-r{replica}.data")
        s = run_lammps_taps(data, float(amplitude), params=setup.params,
                            restitution=setup.restitution, taps=setup.taps,
                            interval=setup.interval, layer_height=setup.layer_height,
                            gravity=setup.gravity, snapshot_every=snapshot_every)
    return unit_result(s, t0)


def soft_sphere_metadata(scene, table: str = "lammps", *, setup=None, **more) -> dict:
    """The store metadata of a soft-sphere engine: how its beds were made, what ``events``
    counts, and the validated parameters (``setup``, a :class:`validation.lammps_scene.LammpsSetup`;
    by default the scene's ``[lammps]`` one) under ``table``."""
    setup = lammps_setup(scene) if setup is None else setup
    return {"beds": "edmd.ensemble.prepare_scene_bed(scene, replica seed), exported with %.17g",
            "events": "timesteps per interval", table: dict(setup.to_dict(), **more)}


def _extra_fields(scene) -> tuple[str, ...]:
    return EXTRA_PER_TAP


#: The LAMMPS engine (the soft-sphere cross-check through LAMMPS' Python module).
LAMMPS = Engine(name="lammps", version=lammps_version, run_unit=run_lammps_unit, extra_fields=_extra_fields,
                fatal=(OverlapGuardError, LammpsSceneError), check=lammps_setup,
                metadata=soft_sphere_metadata, counts="timesteps")

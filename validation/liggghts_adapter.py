"""The LIGGGHTS engine: one replica through LIGGGHTS 3.8, as an :class:`edmd.engines.Engine` (:data:`LIGGGHTS`).

The LAMMPS leg's work unit in the granular community's DEM code
(:func:`validation.liggghts_engine.run_liggghts_taps`): the same EDMD-prepared bed of the
replica seed (so LIGGGHTS, LAMMPS and EDMD stores are paired replica by replica), the same
tap and measurements, the same Hertz contact (LIGGGHTS' Young's modulus from the LAMMPS
stiffness).

Its scene table is, for now, the LAMMPS leg's ``[lammps]`` (:func:`liggghts_setup`: the
same validation and timestep guard, plus the Hertz-only rule), so one scene runs in both
soft-sphere codes with the same contact time, timestep and overlap guard. The store gets
``engine = "liggghts"``, the LIGGGHTS version, ``events`` = timesteps per interval, the
per-tap ``max_overlap`` (diameters) and ``tapped``, and in its metadata under
``"liggghts"`` the validated parameters, Young's modulus, Poisson's ratio and the per-replica
timeout. Each replica is one ``liggghts`` process under that timeout (default
:data:`TIMEOUT` seconds; ``$TAPSUITE_LIGGGHTS_TIMEOUT`` overrides it). A missing binary or
an overlap beyond ``max_overlap_fraction`` stops the run (``fatal``); a replica that times out
or fails is reported and the others go on.
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from edmd.engines import Engine
from edmd.ensemble import prepare_scene_bed
from edmd.scene import Scene

from .lammps_adapter import EXTRA_PER_TAP, soft_sphere_metadata
from .lammps_engine import export_bed
from .lammps_scene import LammpsSceneError, lammps_setup
from .liggghts_engine import (POISSON_RATIO, LiggghtsMissing, LiggghtsOverlapError, find_liggghts,
                              liggghts_version, run_liggghts_taps, youngs_modulus)

__all__ = ["LIGGGHTS", "TIMEOUT", "liggghts_setup", "run_liggghts_unit", "unit_timeout"]

#: Seconds one replica may take before its LIGGGHTS process is killed (and the unit reported failed).
TIMEOUT = 3600.0


def unit_timeout() -> float:
    """The per-replica timeout: ``$TAPSUITE_LIGGGHTS_TIMEOUT`` seconds, else :data:`TIMEOUT`."""
    text = os.environ.get("TAPSUITE_LIGGGHTS_TIMEOUT")
    if not text:
        return TIMEOUT
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise ValueError(f"$TAPSUITE_LIGGGHTS_TIMEOUT must be a number of seconds > 0, not {text!r}")
    return value


def liggghts_setup(scene):
    """The LAMMPS leg's validated setup (:func:`validation.lammps_scene.lammps_setup`) for
    LIGGGHTS: Hertz only, and the binary must be installed (errors before any work)."""
    setup = lammps_setup(scene)
    if setup.params.contact_model != "hertz":
        raise LammpsSceneError(
            f"[lammps].contact_model = {setup.params.contact_model!r} in {setup.params.source}: the LIGGGHTS "
            "leg offers the Hertz contact only (LIGGGHTS' Hooke stiffness depends on a characteristic "
            "velocity, another parametrisation than LAMMPS' hooke k); use contact_model = 'hertz'")
    find_liggghts()
    unit_timeout()
    return setup


def run_liggghts_unit(scene_text: str, amplitude: float, replica: int, seed: int, snapshot_every: int = 0,
                      source: str = "<liggghts work unit scene>") -> dict:
    """One replica at one amplitude through LIGGGHTS: the per-tap arrays (``frames`` with
    ``snapshot_every`` > 0, as :func:`edmd.ensemble.run_unit`)."""
    t0 = time.perf_counter()
    scene = Scene.loads(scene_text, source=source)
    setup = liggghts_setup(scene)
    sim = prepare_scene_bed(scene, seed)
    with tempfile.TemporaryDirectory(prefix="tapsuite-liggghts-") as d:
        data = export_bed(sim, Path(d) / f"A{amplitude!r}-r{replica}.data")
        s = run_liggghts_taps(data, float(amplitude), params=setup.params, restitution=setup.restitution,
                              taps=setup.taps, interval=setup.interval, layer_height=setup.layer_height,
                              gravity=setup.gravity, timeout=unit_timeout(), snapshot_every=snapshot_every)
    return {
        "frames": s.frames,
        "volumes": s.volumes, "bulk_volumes": s.bulk_volumes,
        "kinetic_energy": s.kinetic_energy, "events": s.steps.astype(np.int64),
        "max_overlap": s.max_overlap, "tapped": s.tapped.astype(np.float64),
        "wall_seconds": time.perf_counter() - t0,
    }


def _extra_fields(scene) -> tuple[str, ...]:
    return EXTRA_PER_TAP


def _metadata(scene) -> dict:
    setup = liggghts_setup(scene)
    return soft_sphere_metadata(scene, "liggghts", youngs_modulus=youngs_modulus(setup.params),
                                poisson_ratio=POISSON_RATIO, timeout_seconds=unit_timeout(),
                                scene_table="[lammps]")


#: The LIGGGHTS engine (the soft-sphere leg through the ``liggghts`` binary).
LIGGGHTS = Engine(name="liggghts", version=liggghts_version, run_unit=run_liggghts_unit,
                  extra_fields=_extra_fields, fatal=(LiggghtsOverlapError, LiggghtsMissing, LammpsSceneError),
                  check=liggghts_setup, metadata=_metadata, counts="timesteps")

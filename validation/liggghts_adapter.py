"""The LIGGGHTS engine: one replica through LIGGGHTS 3.8, as an :class:`edmd.engines.Engine` (:data:`LIGGGHTS`).

The LAMMPS leg's work unit in the granular community's DEM code
(:func:`validation.liggghts_engine.run_liggghts_taps`): the same EDMD-prepared bed of the
replica seed (so LIGGGHTS, LAMMPS and EDMD stores are paired replica by replica), the same
tap and measurements, the same Hertz contact (LIGGGHTS' Young's modulus from the LAMMPS
stiffness).

Its scene table is ``[liggghts]`` (:mod:`validation.liggghts_scene`: ``[lammps]``'s contact
keys, Poisson's ratio and the per-replica ``timeout``), or, in a scene without one, the LAMMPS
leg's ``[lammps]`` (the fallback: one scene runs in both soft-sphere codes with the same
contact time, timestep and overlap guard). The store gets ``engine = "liggghts"``, the
LIGGGHTS version, ``events`` = timesteps per interval, the per-tap ``max_overlap``
(diameters) and ``tapped``, and in its metadata under ``"liggghts"`` the validated
parameters, Young's modulus, Poisson's ratio, the per-replica timeout and the table read
(``scene_table``). Each replica is one ``liggghts`` process under that timeout
(``[liggghts] timeout``, default :data:`TIMEOUT` seconds; ``$TAPSUITE_LIGGGHTS_TIMEOUT``, if
set, overrides the scene). A missing binary or an overlap beyond ``max_overlap_fraction``
stops the run (``fatal``); a replica that times out or fails is reported and the others go on.
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path


from edmd.engines import Engine
from edmd.ensemble import prepare_scene_bed
from edmd.scene import Scene

from .lammps_adapter import EXTRA_PER_TAP, soft_sphere_metadata, unit_result
from .lammps_engine import export_bed
from .lammps_scene import LammpsSceneError
from .liggghts_engine import (LiggghtsMissing, LiggghtsOverlapError, find_liggghts, liggghts_version,
                              run_liggghts_taps, youngs_modulus)
from .liggghts_scene import TIMEOUT, LiggghtsSetup, liggghts_setup

__all__ = ["LIGGGHTS", "TIMEOUT", "check_scene", "liggghts_setup", "run_liggghts_unit", "unit_timeout"]

def unit_timeout(setup: LiggghtsSetup | None = None) -> float:
    """The per-replica timeout: ``$TAPSUITE_LIGGGHTS_TIMEOUT`` seconds if set (an override),
    else the scene's ``[liggghts] timeout`` (``setup``), else :data:`TIMEOUT`."""
    text = os.environ.get("TAPSUITE_LIGGGHTS_TIMEOUT")
    if not text:
        return TIMEOUT if setup is None else setup.timeout
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise ValueError(f"$TAPSUITE_LIGGGHTS_TIMEOUT must be a number of seconds > 0, not {text!r}")
    return value


def check_scene(scene) -> LiggghtsSetup:
    """The engine's check before any file or work: the scene's table
    (:func:`validation.liggghts_scene.liggghts_setup`), the binary, the timeout override."""
    setup = liggghts_setup(scene)
    find_liggghts()
    unit_timeout(setup)
    return setup


def run_liggghts_unit(scene_text: str, amplitude: float, replica: int, seed: int, snapshot_every: int = 0,
                      source: str = "<liggghts work unit scene>") -> dict:
    """One replica at one amplitude through LIGGGHTS: the per-tap arrays (``frames`` with
    ``snapshot_every`` > 0, as :func:`edmd.ensemble.run_unit`)."""
    t0 = time.perf_counter()
    scene = Scene.loads(scene_text, source=source)
    setup = check_scene(scene)
    soft = setup.soft
    sim = prepare_scene_bed(scene, seed)
    with tempfile.TemporaryDirectory(prefix="tapsuite-liggghts-") as d:
        data = export_bed(sim, Path(d) / f"A{amplitude!r}-r{replica}.data")
        s = run_liggghts_taps(data, float(amplitude), params=soft.params, restitution=soft.restitution,
                              taps=soft.taps, interval=soft.interval, layer_height=soft.layer_height,
                              gravity=soft.gravity, timeout=unit_timeout(setup), snapshot_every=snapshot_every,
                              poisson=setup.poisson_ratio)
    return unit_result(s, t0)


def _extra_fields(scene) -> tuple[str, ...]:
    return EXTRA_PER_TAP


def _metadata(scene) -> dict:
    setup = liggghts_setup(scene)
    return soft_sphere_metadata(scene, "liggghts", setup=setup.soft,
                                youngs_modulus=youngs_modulus(setup.params, setup.poisson_ratio),
                                poisson_ratio=setup.poisson_ratio, timeout_seconds=unit_timeout(setup),
                                scene_table=f"[{setup.table}]")


#: The LIGGGHTS engine (the soft-sphere leg through the ``liggghts`` binary).
LIGGGHTS = Engine(name="liggghts", version=liggghts_version, run_unit=run_liggghts_unit,
                  extra_fields=_extra_fields, fatal=(LiggghtsOverlapError, LiggghtsMissing, LammpsSceneError),
                  check=check_scene, metadata=_metadata, counts="timesteps")

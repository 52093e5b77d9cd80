"""The engine interface: what the one ensemble runner needs of a simulation code.

An :class:`Engine` is an adapter, a frozen record of plain functions, so the runner
(:func:`edmd.ensemble.run_ensemble`) knows nothing of any code in particular::

    Engine(name="lammps", version=lammps_version, run_unit=run_lammps_unit,
           extra_fields=lambda scene: ("max_overlap", "tapped"), fatal=(OverlapGuardError,),
           check=lammps_setup, metadata=lambda scene: {"lammps": ...})

* ``name``: the results store's ``engine`` attribute and ``tapsuite run NAME``. A store is
  resumed only by the engine that created it.
* ``version()``: the store's ``engine_version``.
* ``run_unit(scene_text, amplitude, replica, seed, snapshot_every, source)``: one replica at
  one amplitude, from the prepared bed of ``seed`` (every engine taps the EDMD-prepared bed
  of :func:`edmd.ensemble.prepare_scene_bed`, so engines are paired replica by replica). A
  top-level (picklable) function of plain data, so it runs the same in this process, a
  process pool or on a Dask cluster; ``source`` names the scene file in its errors. Returns
  the per-tap arrays :data:`PER_TAP` plus ``extra_fields(scene)`` (length taps + 1; index 0
  the prepared bed; ``events`` int64, what the engine counts per interval) and, when
  ``snapshot_every`` = K > 0, ``frames``: ``(tap, positions, velocities, box)`` at taps 0, K,
  2K, ... and the last.
* ``extra_fields(scene)``: the engine's extra per-tap arrays for this scene (stored under
  ``extra/``; a resume checks that the file holds the same ones).
* ``fatal``: unit errors that stop the run at once because they concern every unit (a guard
  the scene violates). :class:`edmd.scene.SceneError` is always fatal; any other unit error
  is recorded and the run goes on (:class:`edmd.ensemble.UnitsFailed` at the end).
* ``check(scene)``: validates the engine's own scene table before any file or work (errors
  name the file and key); ``metadata(scene)``: the store metadata the engine adds (its
  validated contact parameters, ...).
* ``trajectories``: whether the engine runs ``tapsuite trajectory`` (its stores preallocate
  the scene's trajectories).
* ``counts``: the word for what ``events`` counts ("events", "timesteps"), in the progress
  bar and summary.

Adding an engine is one adapter module defining such a record, its scene table, and the
conformance suite (tests/test_engine_conformance.py) passing: docs/architecture.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from analysis.store import PER_TAP_FIELDS as PER_TAP  # the schema's: what every engine returns

__all__ = ["Engine", "PER_TAP"]


def _no_extras(scene) -> tuple[str, ...]:
    return ()


@dataclass(frozen=True)
class Engine:
    """One simulation code, as the ensemble runner sees it (the module docstring)."""

    name: str
    version: Callable[[], str]
    run_unit: Callable[..., dict]
    extra_fields: Callable[[Any], tuple[str, ...]] = _no_extras
    fatal: tuple[type[BaseException], ...] = ()
    check: Callable[[Any], Any] | None = None
    metadata: Callable[[Any], dict] | None = None
    trajectories: bool = False
    counts: str = "events"

    def fields(self, scene) -> tuple[str, ...]:
        """Every per-tap array of this engine's units and stores for ``scene``."""
        return PER_TAP + tuple(self.extra_fields(scene))

"""Ensembles: the EDMD work unit, the one runner of every engine, and a results file that loses nothing.

A *work unit* is one replica at one amplitude: prepare the bed from the
replica's seed, tap it ``[tapping] taps`` times, return the per-tap arrays.
:func:`run_unit` (the EDMD engine's, :data:`EDMD`) is a top-level function of plain
data (the scene's canonical TOML text, the amplitude, the replica index and its seed),
so it runs the same in this process, in a local process pool and on a Dask cluster,
and its result is a pure function of its arguments: the same scene gives bitwise the
same numbers whatever the executor, worker count or completion order.

:func:`run_ensemble` runs the units of any engine (:class:`edmd.engines.Engine`: EDMD
here, LAMMPS and LIGGGHTS in ``validation/``) on any executor (:mod:`edmd.executors`,
or the LAMMPS ``-partition`` one), with one store-opening and resume check
(:func:`open_store`: the scene, the engine and its per-tap fields must be the file's),
one progress bar and one interrupt path.

Prepared beds depend on (scene, replica seed) only, never on the amplitude, so
every amplitude of an ensemble starts from the same rho_0.

The parent process is the only writer of the results file
(:mod:`analysis.store`): each finished unit is written, and flagged complete,
as soon as it arrives. A run killed at any moment leaves a readable file, and
``resume=True`` computes only the missing units, giving a file bitwise equal to
an uninterrupted run. ``reuse=OTHER.h5`` grows an ensemble: the units another run of the
same scene (but for its replica count, name and description) has finished are copied
instead of computed (:func:`reuse_units`); each unit being a pure function of its
arguments, the copy is what the run would have computed.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
from tqdm.auto import tqdm

from analysis.store import ResultsStore, StoreError, open_results
from edmd import __version__, budget
from edmd import schema as _schema
from edmd.engines import PER_TAP, Engine
from edmd.executors import SerialExecutor
from edmd.interrupts import sigint_flag
from edmd.protocol import prepare_bed, run_taps
from edmd.scene import Scene, SceneError, replica_seed
from edmd.settling import FixedInterval
from edmd.snapshots import snapshot_dir_for, snapshot_path, write_frames

__all__ = [
    "EDMD",
    "ENGINE",
    "EnsembleError",
    "OutputExistsError",
    "Interrupted",
    "UnitsFailed",
    "RunSummary",
    "run_unit",
    "prepare_scene_bed",
    "open_store",
    "close_store",
    "run_ensemble",
    "check_snapshot_dir",
]

ENGINE = "edmd"


def extra_fields(scene: Scene) -> tuple[str, ...]:
    """Extra per-tap arrays stored for this scene: unless ``[settling] rule = "fixed"``,
    ``settle_times`` (time from the tap to the measurement) and ``settled`` (1: the rule saw
    the packing settle; 0: the interval cap came first and the bed was measured unsettled)."""
    return () if scene.settling.rule == "fixed" else ("settle_times", "settled")


def unsettled_taps(settled: np.ndarray) -> int:
    """Measurements (tap 0, the prepared bed, included) that reached the cap unsettled."""
    return int(np.count_nonzero(np.asarray(settled) == 0))


class EnsembleError(RuntimeError):
    """A run could not start or a work unit failed; the message says which and why."""


class OutputExistsError(EnsembleError):
    """The output file exists and neither resume nor force was asked for."""


class ReuseError(EnsembleError, ValueError):
    """``reuse`` names a file whose units are not this run's (bad input)."""


class UnitsFailed(EnsembleError):
    """Some work units raised; every other unit was run and written.

    ``failures`` lists ``(amplitude, replica, "ErrorType: message")``. The failed
    units stay incomplete in the file; the reader masks them.
    """

    def __init__(self, message: str, failures: list):
        super().__init__(message)
        self.failures = failures


class Interrupted(EnsembleError):
    """The run was interrupted (Ctrl-C); everything finished so far is on disk."""

    def __init__(self, message: str, done: int, total: int):
        super().__init__(message)
        self.done = done
        self.total = total


@dataclass
class RunSummary:
    output: str
    units_total: int
    units_done_before: int
    units_run: int
    wall_seconds: float
    events: int
    taps: int
    executor: str
    snapshot_files: list = field(default_factory=list)
    failures: list = field(default_factory=list)  # (amplitude, replica, message) of units that raised
    unsettled: int = 0      # measurements that reached the interval cap with spheres awake
    measured: int = 0       # measurements made (taps + prepared beds)
    engine: str = ENGINE
    counts: str = "events"  # what ``events`` counts: the engine's word (LAMMPS: timesteps)
    max_overlap: float = math.nan  # largest overlap of the run, diameters (soft-sphere engines)
    units_reused: int = 0   # copied from another run of the scene (``reuse``), not computed

    @property
    def events_per_second(self) -> float:
        return self.events / self.wall_seconds if self.wall_seconds > 0 else math.nan

    @property
    def taps_per_second(self) -> float:
        return self.taps / self.wall_seconds if self.wall_seconds > 0 else math.nan


# =========================================================================== the work unit
def engine_version() -> str:
    return str(__version__)


def prepare_scene_bed(scene: Scene, seed: int, **overrides):
    """The prepared bed of one replica: ``edmd.protocol.prepare_bed`` with the scene's values.

    An engine ValueError (e.g. a ``phi_initial`` that insertion cannot reach) is
    re-raised as :class:`SceneError` naming the scene file.
    """
    sy, pr = scene.system, scene.preparation
    kwargs = dict(
        restitution=scene.make_restitution(),
        gravity=sy.gravity,
        equilibration_collisions_per_particle=pr.equilibration_collisions_per_particle,
        settle_time=pr.settle_time,
        method=pr.method,
        seed=int(seed),
        settling=scene.make_settling(),
    )
    kwargs.update(overrides)
    try:
        return prepare_bed(sy.n_particles, sy.phi_initial, **kwargs)
    except ValueError as exc:
        msg = str(exc)
        key = next((k for n, k in (("phi_initial", "[system] phi_initial"), ("n_particles", "[system] n_particles"),
                                   ("method", "[preparation] method"), ("settle_time", "[preparation] settle_time"),
                                   ("gravity", "[system] gravity")) if n in msg), "[system]/[preparation]")
        raise SceneError(f"{scene.source}: {key}: the engine cannot prepare this scene: {msg}") from exc


def _tap_kwargs(scene: Scene) -> dict:
    t = scene.tapping
    return dict(interval=t.interval, layer_height=t.bottom_layer_height, settling=scene.make_settling())


def run_unit(scene_text: str, amplitude: float, replica: int, seed: int,
             snapshot_every: int = 0, source: str = "<work unit scene>") -> dict[str, Any]:
    """One replica at one amplitude: prepared bed -> all taps.

    Returns ``volumes, bulk_volumes, kinetic_energy`` (float64 [taps+1]),
    ``events`` (int64 [taps+1]), ``wall_seconds`` and, when ``snapshot_every``
    > 0, ``frames``: a list of ``(tap, positions, velocities, box)`` at taps
    0, K, 2K, ... and the last tap. ``source`` names the scene file in errors.
    """
    t0 = time.perf_counter()
    scene = Scene.loads(scene_text, source=source)
    sim = prepare_scene_bed(scene, seed)
    taps = scene.tapping.taps
    kw = _tap_kwargs(scene)
    fields = PER_TAP + extra_fields(scene)
    out: dict[str, Any] = {}
    if snapshot_every > 0:
        frames = [(0, np.array(sim.positions), np.array(sim.velocities), tuple(sim.box))]
        parts: dict[str, list] = {k: [] for k in fields}
        done = 0
        while done < taps:
            n = min(snapshot_every, taps - done)
            s = run_taps(sim, float(amplitude), taps=n, **kw)
            for k in fields:
                a = np.asarray(getattr(s, k))
                parts[k].append(a if done == 0 else a[1:])  # a chunk's index 0 repeats the previous end
            done += n
            frames.append((done, np.array(sim.positions), np.array(sim.velocities), tuple(sim.box)))
        for k in fields:
            out[k] = np.concatenate(parts[k])
        out["frames"] = frames
    else:
        s = run_taps(sim, float(amplitude), taps=taps, **kw)
        for k in fields:
            out[k] = np.array(getattr(s, k))
    out["volumes"] = out["volumes"].astype(np.float64, copy=False)
    out["events"] = out["events"].astype(np.int64, copy=False)
    out["wall_seconds"] = time.perf_counter() - t0
    return out


#: The EDMD engine: the event-driven hard-sphere code of this package.
EDMD = Engine(name=ENGINE, version=engine_version, run_unit=run_unit, extra_fields=extra_fields,
              trajectories=True, counts="events")


# =========================================================================== the store
def preflight(scene: Scene) -> dict:
    """Ask the engine whether it can prepare ``scene`` before any file is created.

    Prepares replica 0's bed with no equilibration and no settling (cheap: the
    insertion only), so an impossible ``phi_initial`` etc. is a :class:`SceneError`
    naming the file and key while the output is still untouched. Returns the
    checkpoint fields (names, shapes with "N", dtypes) of the engine state plus
    ``box`` (3,), which :meth:`Simulation.from_state` needs: shapes do not
    depend on the skipped stages.
    """
    rule = scene.make_settling()
    sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, 0),
                            equilibration_collisions_per_particle=0, settle_time=0.0, settling=FixedInterval())
    if rule.sleep is not None:  # the checkpoint also holds the sleep flags
        sim = type(sim).from_state(sim.state(), box=sim.box, wall=True, gravity=sim.gravity,
                                   restitution=sim.restitution, sleep=rule.sleep)
    return state_fields(checkpoint_state(sim), scene.system.n_particles)


def checkpoint_state(sim) -> dict[str, np.ndarray]:
    """``sim.state()`` plus the box, as numpy arrays: what a trajectory checkpoint stores."""
    state = {k: np.asarray(v) for k, v in sim.state().items()}
    box = [np.nan if x is None else float(x) for x in sim.box]
    state["box"] = np.asarray((box + [np.nan] * 3)[:3], dtype=np.float64)
    return state


def state_fields(state: dict[str, np.ndarray], n: int) -> dict[str, tuple[tuple, str]]:
    out = {}
    for k, a in state.items():
        shape = tuple("N" if (i == 0 and s == n) else int(s) for i, s in enumerate(a.shape))
        out[k] = (shape, str(a.dtype))
    return out


def open_store(scene: Scene, output: str | os.PathLike, *, resume: bool = False, force: bool = False,
               layout: str = "ensemble", metadata: dict | None = None, log: Callable = print,
               trajectory_amplitude: float | None = None, engine: Engine = EDMD):
    """Open the results file of ``scene`` run by ``engine`` for writing (taking its writer lock).

    * exists, ``resume``: reopened; a :class:`StoreError` if it holds another engine's run,
      another scene, or other per-tap fields than ``engine`` writes for this scene (checked
      read-only first, so a refusal leaves the file untouched); rows that fail
      verification are logged and will be recomputed.
    * exists, ``force``: a new file is built beside it and replaces it when the writer
      is closed with ``close()`` (the runners do so only when the run has succeeded;
      ``abandon()`` keeps the old file). With ``trajectory_amplitude`` (a trajectory
      ``--force``) on a file of the same scene and engine, only that trajectory is replaced.
    * exists, neither: :class:`OutputExistsError`, the file untouched.
    * missing: created (``resume`` on a missing file starts the run).

    ``layout="ensemble"`` preallocates every amplitude's ensemble and, if the engine runs
    trajectories and the scene has a ``[trajectory]`` table, its trajectories;
    ``"trajectory"`` preallocates only the trajectories (a 1x1 placeholder ensemble), for a
    trajectory-only file.
    """
    output = Path(output)
    text = scene.to_toml()
    if resume and force:
        raise EnsembleError("--resume and --force exclude each other")
    fields = preflight(scene)  # the scene first: an engine rejection names the scene, not the file
    extras = tuple(engine.extra_fields(scene))
    if output.exists():
        if resume:
            text = _check_resumable(output, text, engine, extras, log)  # read-only: a refusal leaves the file
            store = ResultsStore.open_for_resume(output, scene_text=text)
            for msg in store.repaired:
                log(f"tapsuite: warning: {msg}")
            return store, True
        if not force:
            raise OutputExistsError(
                f"{output} already exists; pass --resume to continue it or --force to replace it")
        if trajectory_amplitude is not None and not output.is_dir():
            store = _replace_trajectory(output, float(trajectory_amplitude), text, engine)
            if store is not None:
                return store, False
    elif resume:
        log(f"tapsuite: {output} does not exist yet; starting a new run")
    if output.is_dir():
        raise OutputExistsError(f"{output} is a directory: -o names the results file (HDF5); choose a file name")
    trajectories = ({a: scene.trajectory.taps for a in scene.trajectory_amplitudes()} or None
                    if engine.trajectories else None)
    meta = {"created_by": "tapsuite", "engine": engine.name, "layout": layout,
            "replica_seed_rule": "SeedSequence(seed, spawn_key=(replica,)).generate_state(1, uint64)[0]"}
    if engine.trajectories:
        meta["trajectory_replica"] = scene.trajectory.replica if scene.trajectory else None
    meta.update(engine.metadata(scene) if engine.metadata else {})
    meta.update(metadata or {})
    if layout == "ensemble":
        amps, reps, taps, seeds = list(scene.tapping.amplitudes), scene.ensemble.replicas, scene.tapping.taps, scene.replica_seeds()
    elif layout == "trajectory":
        if not trajectories:
            raise EnsembleError(f"{scene.source}: the scene has no [trajectory] table" if engine.trajectories
                                else f"the {engine.name} engine runs no trajectories")
        amps, reps, taps = list(trajectories), 1, 0
        seeds = np.array([replica_seed(scene.ensemble.seed, scene.trajectory.replica)], dtype=np.uint64)
    else:
        raise ValueError(f"layout must be 'ensemble' or 'trajectory', got {layout!r}")
    store = ResultsStore.create(
        output, scene_text=text, engine=engine.name, engine_version=engine.version(),
        amplitudes=amps, replicas=reps, taps=taps, seeds=seeds,
        n_particles=scene.system.n_particles, box_lengths=scene.box_lengths,
        trajectories=trajectories, force=force, metadata=meta, extra_per_tap=extras,
        checkpoint_fields=fields if trajectories else None,
    )
    return store, False


def _replace_trajectory(output: Path, amplitude: float, text: str, engine: Engine):
    """A trajectory ``--force``: a writer replacing only that trajectory of ``output``, or
    None when ``output`` is a trajectory-only file of another scene (replaced whole)."""
    try:
        old = open_results(output)
    except StoreError:  # not a readable results file: there is no ensemble to keep
        return None
    if old.scene_text == text and old.engine == engine.name:
        return ResultsStore.replace_trajectory(output, amplitude, scene_text=text)
    if (old.metadata or {}).get("layout") == "trajectory":
        return None
    raise StoreError(f"{output} holds an ensemble of another scene or engine; a trajectory --force replaces only "
                     "the trajectory and never removes an ensemble: use the same scene and overrides, "
                     "another -o, or delete the file")


def close_store(store, complete: bool) -> None:
    """End a runner's use of its store: ``close()`` (which publishes a ``--force``
    replacement) when the run completed, else ``abandon()`` (which keeps the old file)."""
    if complete:
        store.close()
    else:
        store.abandon()


def _first_difference(text_a: str, text_b: str) -> tuple[int, str, str] | None:
    """(line number, line of a, line of b) where two scene texts first differ (a missing
    line reads ``<end>``); None when they are equal."""
    x, y = text_a.splitlines(), text_b.splitlines()
    return next(((i + 1, p, q) for i, (p, q) in enumerate(zip(x + ["<end>"] * len(y), y + ["<end>"] * len(x)))
                 if p != q), None)


def _check_resumable(output: Path, text: str, engine: Engine, extras: tuple[str, ...], log: Callable) -> str:
    """The one resume check: the file holds ``engine``'s run of this scene, with the per-tap
    fields ``engine`` writes for it (a newer engine version is only a warning). A scene that
    differs only in tables another engine reads (an EDMD run after a ``[lammps]`` edit) is the
    same run for ``engine``: resumed, with a note, under the stored text. Returns the scene
    text the store keeps."""
    stored = open_results(output)
    if stored.engine != engine.name:
        raise StoreError(f"cannot resume {output}: it holds a {stored.engine} run, not {engine.name}; "
                         f"continue it with `tapsuite run {stored.engine} ...`, choose another -o, or pass "
                         "--force to replace it")
    foreign = (_schema.differs_only_in_foreign_tables(stored.scene_text, text, engine.name)
               if stored.scene_text != text else None)
    if foreign:
        log(f"tapsuite: {output}: the scene differs from the stored one only in "
            f"{', '.join(f'[{t}]' for t in foreign)}, which {engine.name} does not read; continuing the stored run")
        text = stored.scene_text
    if stored.scene_text != text:
        first = _first_difference(stored.scene_text, text)
        diff = f"line {first[0]}: stored {first[1]!r}, given {first[2]!r}" if first else ""
        raise StoreError(f"cannot resume {output}: it holds a different scene ({diff}); "
                         "use the same scene and overrides, or --force to replace it")
    if tuple(stored.extra_names) != extras:
        raise StoreError(f"cannot resume {output}: it holds the per-tap fields "
                         f"{', '.join(stored.extra_names) or '(none)'} beyond {', '.join(PER_TAP)}, but "
                         f"{engine.name} writes {', '.join(extras) or '(none)'} for this scene; "
                         "choose another -o, or pass --force to replace it")
    version = engine.version()
    if stored.engine_version != version:
        log(f"tapsuite: warning: {output} was started by {engine.name} {stored.engine_version}; "
            f"continuing it with {engine.name} {version}")
    return text


def check_snapshot_dir(scene: Scene, output: str | os.PathLike) -> None:
    """Before the store is created: a scene with snapshots needs ``OUT.snapshots`` to be a
    folder (or absent); a file of that name is bad input, and no empty OUT.h5 is left."""
    d = snapshot_dir_for(output)
    if scene.snapshots is not None and (d.exists() or d.is_symlink()) and not d.is_dir():
        raise OutputExistsError(
            f"{d} exists and is not a directory, but the scene's [snapshots] table writes this run's "
            f"snapshots into it; remove or rename that file, or choose another -o")


# =========================================================================== the runner
def _progress_bar(total: int, initial: int, quiet: bool, desc: str, unit: str):
    disable = quiet or not sys.stderr.isatty()
    return tqdm(total=total, initial=initial, desc=desc, unit=unit, disable=disable,
                dynamic_ncols=True, smoothing=0.05)


def pending_units(scene: Scene, completed: dict[float, np.ndarray]) -> Iterator[tuple[float, int, int, int]]:
    """Missing units as (amplitude, replica, replica seed, snapshot every K taps or 0),
    replica-major, so an interrupted run has every amplitude equally far."""
    snap = scene.snapshots
    snap_amps = set(scene.snapshot_amplitudes())
    for r in range(scene.ensemble.replicas):
        seed = replica_seed(scene.ensemble.seed, r)
        for a in scene.tapping.amplitudes:
            if completed[a][r]:
                continue
            every = snap.every if (snap is not None and r in snap.replicas and a in snap_amps) else 0
            yield a, r, seed, every


def unit_tasks(scene: Scene, completed: dict[float, np.ndarray]) -> Iterator[tuple[tuple[float, int], tuple]]:
    """The executor tasks of the missing units: ``((A, replica), (scene_text, A, replica, seed,
    snapshot_every, source))``, the arguments of every engine's ``run_unit``."""
    text, source = scene.to_toml(), str(scene.source)
    for a, r, seed, every in pending_units(scene, completed):
        yield (a, r), (text, a, r, int(seed), every, source)


#: Scene keys a reused run may differ in: they name the run or size it, never change a unit.
_REUSE_FREE = ("name", "description")


def _reusable(scene: Scene, source: Path, output: Path, engine: Engine, extras: tuple[str, ...]):
    """The results of ``source`` if its units can be this run's: another file, the same engine
    and per-tap fields, and the same scene but for ``[ensemble] replicas``, name, description
    and the tables this engine does not read (as a resume allows: an EDMD run's ``[lammps]``),
    so the same ``[ensemble] seed`` (replica r has the same seed in both); else a
    :class:`ReuseError` naming the difference. Checked before the output is opened, so a
    refusal leaves nothing behind. (Whether this code computes the same units is checked by
    :func:`reuse_units`, which recomputes one.)"""
    if not source.exists():
        raise ReuseError(f"--reuse {source}: no such results file")
    if output.exists() and source.resolve() == output.resolve():
        raise ReuseError(f"--reuse {source}: that is the output file itself (-o); name another run's file")
    src = open_results(source)
    why = None
    if src.engine != engine.name:
        why = f"it holds a {src.engine} run, not {engine.name}"
    elif tuple(src.extra_names) != extras:
        why = f"it holds the per-tap fields {', '.join(src.extra_names) or '(none)'}, not {', '.join(extras) or '(none)'}"
    else:
        theirs = Scene.loads(src.scene_text, source=str(source)).varied({"ensemble": {"replicas": scene.ensemble.replicas}})
        a, b = (dict(x.to_dict()) for x in (theirs, scene))
        for key in (*_REUSE_FREE, *_schema.foreign_tables(engine.name)):   # what no unit of this engine reads
            a.pop(key, None)
            b.pop(key, None)
        if a != b:
            first = _first_difference(_schema.dump_toml(a), _schema.dump_toml(b))
            line = f"{first[1]!r} there, {first[2]!r} here" if first else ""
            why = f"it holds another scene (besides [ensemble] replicas, name and description: {line})"
    if why is not None:
        raise ReuseError(f"--reuse {source}: cannot reuse its units: {why}")
    return src


def reuse_units(store, scene: Scene, src, engine: Engine, fields: tuple[str, ...], output: Path,
                log: Callable) -> int:
    """Copy into ``store`` (the results file ``output``) the units ``src`` (:func:`_reusable`)
    finished that ``store`` lacks, for the replicas both have with the same seed, with their
    snapshot file where the scene writes one (a unit whose file is missing is left to run).
    The first of them is recomputed here and must equal ``src``'s bitwise, else nothing is
    copied (:class:`ReuseError`): the engine's version string does not see every change of
    this package's code. Returns how many units were copied (the recomputed one included)."""
    every = {(a, r): k for a, r, _, k in pending_units(scene, {a: np.zeros(scene.ensemble.replicas, bool)
                                                               for a in scene.tapping.amplitudes})}
    frames_dir = snapshot_dir_for(src.path)
    plan, rows = [], {}
    try:
        for a in scene.tapping.amplitudes:
            if a not in src.amplitudes:
                continue
            done, have = store.completed(a), src.completed(a)
            for r in range(min(scene.ensemble.replicas, src.replicas)):
                if done[r] or not have[r] or int(src.seeds[r]) != replica_seed(scene.ensemble.seed, r):
                    continue
                if every[(a, r)] and not Path(snapshot_path(frames_dir, a, r)).is_file():
                    continue
                if a not in rows:
                    rows[a] = {name: (src.extra(a, name) if name in src.extra_names else getattr(src, name)(a))
                               for name in fields}
                plan.append((a, r))
    except StoreError as exc:
        raise ReuseError(f"--reuse {src.path}: cannot reuse its units: {exc}; nothing was copied "
                         f"(`tapsuite verify {src.path}` lists what fails)") from None
    if not plan:
        log(f"tapsuite: --reuse {src.path}: no finished unit of it is missing here")
        return 0
    a, r = plan[0]
    res = engine.run_unit(scene.to_toml(), a, r, int(replica_seed(scene.ensemble.seed, r)), every[(a, r)],
                          str(scene.source))
    off = [k for k in fields if not np.array_equal(np.asarray(res[k]), rows[a][k][r], equal_nan=True)]
    if off:
        raise ReuseError(f"--reuse {src.path}: cannot reuse its units: its unit A={a:g} replica {r}, recomputed "
                         f"here, differs in {', '.join(off)} (another version of the code or engine); "
                         "nothing was copied")
    target = snapshot_dir_for(output)
    for a, r in plan:
        if every[(a, r)]:
            target.mkdir(parents=True, exist_ok=True)
            tmp = Path(snapshot_path(target, a, r) + ".part")
            shutil.copyfile(snapshot_path(frames_dir, a, r), tmp)
            os.replace(tmp, snapshot_path(target, a, r))
        store.write_replica(a, r, **{k: rows[a][k][r] for k in fields})
    log(f"tapsuite: reused {len(plan)} finished units of {src.path} (unit A={plan[0][0]:g} replica {plan[0][1]} "
        "recomputed: bitwise the same)")
    return len(plan)


def run_ensemble(scene: Scene, output: str | os.PathLike, *, engine: Engine = EDMD, executor=None,
                 resume: bool = False, force: bool = False, quiet: bool = False, log: Callable = print,
                 resume_hint: str | None = None, stop_after: int | None = None,
                 reuse: str | os.PathLike | None = None) -> RunSummary:
    """Run every missing unit of ``scene`` through ``engine`` into ``output``; see the module docstring.

    ``executor`` defaults to a serial one. ``stop_after`` (tests, benchmarks)
    ends the run after that many newly written units, as an interruption would.
    ``reuse``: another results file of this scene (:func:`reuse_units`) whose finished
    units are copied first.
    Raises :class:`Interrupted` on Ctrl-C after closing the file cleanly, the engine's
    ``fatal`` errors (and :class:`SceneError`) at once, and :class:`UnitsFailed` at the end
    when other unit errors occurred (every other unit was run and written).
    """
    if engine.check is not None:
        engine.check(scene)  # the engine's own scene table, before any file or work
    own = executor is None
    executor = executor or SerialExecutor()
    check_snapshot_dir(scene, output)
    budget.check_run(scene, output, engine=engine.name, resume=resume)  # absurd sizes refused before any file
    source = (_reusable(scene, Path(reuse), Path(output), engine, tuple(engine.extra_fields(scene)))
              if reuse is not None else None)   # before any file is written
    store, resumed = open_store(scene, output, resume=resume, force=force, log=log, engine=engine)
    complete = refused_new = False
    fields = engine.fields(scene)
    try:
        if resumed and (store.replicas != scene.ensemble.replicas or store.taps != scene.tapping.taps):
            raise OutputExistsError(  # bad input (exit 2): the file holds something else
                f"{output} holds no ensemble for this scene (a trajectory-only file?); run the "
                "ensemble into another file, or start this one with --force")
        try:
            reused = reuse_units(store, scene, source, engine, fields, Path(output), log) if source is not None else 0
        except ReuseError:
            refused_new = not resumed and not store.replacing   # a file this call created: leave nothing
            raise
        completed = {a: store.completed(a) for a in scene.tapping.amplitudes}
        total = scene.ensemble.replicas * len(scene.tapping.amplitudes)
        before = int(sum(int(c.sum()) for c in completed.values()))
        snapdir = snapshot_dir_for(output) if scene.snapshots is not None else None
        if snapdir is not None:
            snapdir.mkdir(parents=True, exist_ok=True)
        summary = RunSummary(output=str(output), units_total=total, units_done_before=before, units_run=0,
                             wall_seconds=0.0, events=0, taps=0, executor=executor.description,
                             engine=engine.name, counts=engine.counts, units_reused=reused)
        if before == total:
            log(f"tapsuite: {output}: all {total} units already complete")
            complete = True
            return summary
        who = "" if engine is EDMD else f"{engine.name}, "
        log(f"tapsuite: {total - before} of {total} units to run ({who}"
            f"{len(scene.tapping.amplitudes)} amplitudes x {scene.ensemble.replicas} replicas, "
            f"{scene.tapping.taps} taps, N = {scene.system.n_particles}) on {executor.description}")
        if snapdir is not None and not getattr(executor, "writes_snapshots", True):
            log(f"tapsuite: {executor.description} writes no snapshots; run on another executor for "
                "the [snapshots] of this scene")
        bar = _progress_bar(total, before, quiet, "replicas", "unit")
        failures: list = []
        stops = (SceneError,) + tuple(engine.fatal)
        t0 = time.perf_counter()
        with sigint_flag() as stop:
            try:
                for (a, r), res, err in executor.imap_unordered(engine.run_unit, unit_tasks(scene, completed)):
                    if err is not None:
                        if isinstance(err, stops):  # the scene itself is wrong for every unit: stop now
                            raise err
                        failures.append((a, r, f"{type(err).__name__}: {err}"))
                        msg = (f"tapsuite: {engine.name} unit A={a:g} replica {r} failed: "
                               f"{type(err).__name__}: {str(err)[:300]}")
                        if bar.disable:
                            log(msg)
                        else:
                            bar.write(msg, file=sys.stderr)
                        if stop.is_set():
                            raise KeyboardInterrupt
                        continue
                    frames = res.pop("frames", None)
                    if frames and snapdir is not None:
                        summary.snapshot_files.append(write_frames(snapdir, a, r, frames))
                    store.write_replica(a, r, **{k: res[k] for k in fields})
                    summary.units_run += 1
                    if "settled" in res:
                        summary.unsettled += unsettled_taps(res["settled"])
                        summary.measured += len(res["settled"])
                    if "max_overlap" in res:
                        summary.max_overlap = float(np.nanmax([summary.max_overlap, *np.asarray(res["max_overlap"])]))
                    summary.events += int(np.sum(res["events"][1:]))
                    summary.taps += scene.tapping.taps
                    summary.wall_seconds = time.perf_counter() - t0
                    bar.update(1)
                    bar.set_postfix_str(f"{summary.events_per_second:.3g} {engine.counts}/s", refresh=False)
                    if stop_after is not None and summary.units_run >= stop_after:
                        break
                    if stop.is_set():  # the KeyboardInterrupt itself may have been swallowed
                        raise KeyboardInterrupt
            except KeyboardInterrupt:
                bar.close()
                executor.close(cancel=True)
                done = before + summary.units_run
                hint = resume_hint or "rerun with resume=True"
                if store.replacing:
                    raise Interrupted(f"interrupted: the --force run is discarded and {output} is unchanged "
                                      "(it is replaced only when the new run completes); run the --force "
                                      "command again to replace it", 0, total) from None
                raise Interrupted(f"interrupted: {done} of {total} units are safely in {output}; "
                                  f"to finish: {hint}", done, total) from None
            except Exception as exc:
                bar.close()
                executor.close(cancel=True)
                if isinstance(exc, stops + (EnsembleError, StoreError)):
                    raise
                raise EnsembleError(f"a work unit failed ({type(exc).__name__}: {exc}); "
                                    f"{before + summary.units_run} of {total} units are in {output}") from exc
        bar.close()
        summary.wall_seconds = time.perf_counter() - t0
        summary.failures = failures
        if failures:
            shown = "; ".join(f"A={a:g} replica {r}: {m[:200]}" for a, r, m in failures[:3])
            where = (f"{output} is unchanged: a --force run replaces it only when every unit succeeds"
                     if store.replacing else
                     f"the other {summary.units_run} were written to {output} and the failed ones stay "
                     "incomplete")
            raise UnitsFailed(
                f"{len(failures)} of {total - before} units failed (the engine raised; {where}): "
                f"{shown}{' ...' if len(failures) > 3 else ''}", failures)
        complete = before + summary.units_run == total
        return summary
    finally:
        if own:
            executor.close()
        close_store(store, complete)
        if refused_new:
            Path(output).unlink(missing_ok=True)

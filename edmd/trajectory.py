"""The long single trajectory of the ergodicity test, streamed to disk and resumable.

One system (the prepared bed of ensemble replica ``[trajectory] replica``,
default 0, with that replica's seed) is tapped ``[trajectory] taps`` times at
one amplitude. The ``burn_in`` taps are stored like every other tap; the
analysis skips them.

The run proceeds in chunks of ``[trajectory] chunk_taps`` taps. After each
chunk its rows and a checkpoint (``sim.state()`` plus the box) are committed
to the results file (crash-safely, see ``docs/results-store.md``), and the
simulation is **rebuilt from that checkpoint** with
:meth:`edmd.Simulation.from_state` before the next chunk. An uninterrupted run
and a run resumed from any checkpoint therefore do exactly the same thing at
every chunk boundary, which makes them bitwise equal.

Row 0 is the prepared bed (its ``events`` entry the preparation events); row
``i`` is the state after tap ``i``.

Each chunk is :func:`run_chunk`, a pure function of plain data (the scene's text, the
amplitude, the prepared bed's seed or the last checkpoint, the tap count): run here, or
handed to an executor (``executor=``, e.g. a Dask cluster's: ``tapsuite trajectory
--scheduler-file``), one chunk at a time, since each starts from the previous one's end.
Either way the parent writes the store, and the numbers are bitwise the same.
"""

from __future__ import annotations

import math
import os
import time
from typing import Callable

import numpy as np

from edmd.engines import PER_TAP
from edmd.ensemble import (EnsembleError, Interrupted, RunSummary, _progress_bar, _tap_kwargs,
                           checkpoint_state, close_store, open_store, prepare_scene_bed, unsettled_taps)
from edmd import budget
from edmd.interrupts import sigint_flag
from edmd.scene import Scene, SceneError, replica_seed
from edmd import Simulation
from edmd.protocol import run_taps

__all__ = ["run_trajectory", "run_chunk", "restore"]


def restore(scene: Scene, checkpoint: dict[str, np.ndarray]):
    """Rebuild the trajectory's simulation from a stored checkpoint."""

    state = {k: np.asarray(v) for k, v in checkpoint.items()}
    box_arr = state.pop("box")
    box = tuple(None if not math.isfinite(x) else float(x) for x in box_arr)
    return Simulation.from_state(state, box=box, wall=True, gravity=scene.system.gravity,
                                 restitution=scene.make_restitution(), sleep=scene.make_settling().sleep)


def run_chunk(scene_text: str, amplitude: float, taps: int, seed: int | None = None,
              checkpoint: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """One chunk of the long trajectory: from the prepared bed of ``seed`` (no checkpoint) or
    from ``checkpoint``, ``taps`` taps at ``amplitude``.

    Returns the per-tap arrays (``edmd.ensemble.PER_TAP``; index 0 is the state the chunk
    started from), ``settled`` and ``checkpoint``, the end state to store and to start the
    next chunk from.
    """
    scene = Scene.loads(scene_text, source="<trajectory chunk scene>")
    sim = prepare_scene_bed(scene, seed) if checkpoint is None else restore(scene, checkpoint)
    series = run_taps(sim, float(amplitude), taps=int(taps), **_tap_kwargs(scene))
    out = {k: np.asarray(getattr(series, k)) for k in PER_TAP}
    out["settled"] = np.asarray(series.settled)
    out["checkpoint"] = checkpoint_state(sim)
    return out


def _amplitude(scene: Scene, amplitude: float) -> float:
    if scene.trajectory is None:
        raise SceneError(f"{scene.source}: the scene has no [trajectory] table "
                            "(add one, or pass --trajectory-taps)")
    a = float(amplitude)
    amps = scene.trajectory_amplitudes()
    if a not in amps:
        raise SceneError(f"{scene.source}: amplitude {a:g} is not a trajectory amplitude of the scene "
                            f"({', '.join(f'{x:g}' for x in amps)})")
    return a


def run_trajectory(scene: Scene, output: str | os.PathLike, amplitude: float, *, resume: bool = False,
                   force: bool = False, quiet: bool = False, log: Callable = print,
                   resume_hint: str | None = None, layout: str = "trajectory",
                   stop_after_chunks: int | None = None, executor=None) -> RunSummary:
    """Run (or continue) the long trajectory of ``scene`` at ``amplitude`` into ``output``.

    A new ``output`` is a trajectory-only file (``layout="trajectory"``); with
    ``resume`` it may also be an ensemble run's file of the same scene, whose
    trajectory groups were preallocated by ``tapsuite run``. ``executor`` (edmd.executors)
    runs the chunks, one at a time; by default they run in this process.
    """
    a = _amplitude(scene, amplitude)
    spec = scene.trajectory
    budget.check_run(scene, output, layout=layout, resume=resume)  # sizes refused before any file
    store, _ = open_store(scene, output, resume=resume, force=force, layout=layout, log=log,
                          trajectory_amplitude=a)
    complete = False
    try:
        if a not in store.trajectory_amplitudes:
            raise EnsembleError(f"{output} has no trajectory for amplitude {a:g}")
        total_rows = spec.taps + 1
        rows = store.trajectory_rows(a)
        summary = RunSummary(output=str(output), units_total=spec.taps, units_done_before=max(rows - 1, 0),
                             units_run=0, wall_seconds=0.0, events=0, taps=0,
                             executor="this process (one trajectory)")
        if rows >= total_rows:
            log(f"tapsuite: {output}: trajectory A={a:g} already complete ({spec.taps} taps)")
            complete = True
            return summary
        ckpt = store.trajectory_checkpoint(a)
        text = scene.to_toml()
        seed = replica_seed(scene.ensemble.seed, spec.replica)

        def chunk(n, checkpoint):
            args = (text, a, n, seed if checkpoint is None else None, checkpoint)
            if executor is None:
                return run_chunk(*args)
            for _, result, exc in executor.imap_unordered(run_chunk, [(rows, args)]):
                if exc is not None:
                    raise exc
                return result
            raise EnsembleError(f"{executor.description}: the trajectory chunk returned nothing")

        t0 = time.perf_counter()
        log(f"tapsuite: trajectory A={a:g}: {spec.taps - max(rows - 1, 0)} of {spec.taps} taps to run "
            f"(N = {scene.system.n_particles}, chunks of {spec.chunk_taps})")
        bar = _progress_bar(spec.taps, max(rows - 1, 0), quiet, f"trajectory A={a:g}", "tap")
        if executor is not None:
            log(f"tapsuite: trajectory chunks run on {executor.description}")
        chunks = 0
        with sigint_flag() as stop:
            try:
                if ckpt is None:
                    rows = 0
                state = ckpt
                while rows < total_rows:
                    done_taps = max(rows - 1, 0)
                    n = min(spec.chunk_taps, spec.taps - done_taps)
                    # Every chunk starts from the stored checkpoint (the first from the prepared
                    # bed), exactly as a resumed run does: what makes the two bitwise equal.
                    out = chunk(n, state)
                    arrays = {k: out[k] for k in PER_TAP}
                    if rows > 0:  # index 0 repeats the last committed row
                        arrays = {k: v[1:] for k, v in arrays.items()}
                    state = out["checkpoint"]
                    store.write_trajectory_chunk(a, rows, checkpoint=state, **arrays)
                    rows += len(arrays["volumes"])
                    summary.units_run += n
                    summary.taps += n
                    if scene.settling.rule != "fixed":
                        settled = np.asarray(out["settled"])[1:]
                        summary.unsettled += unsettled_taps(settled)
                        summary.measured += len(settled)
                    summary.events += int(np.sum(arrays["events"][1:] if done_taps == 0 else arrays["events"]))
                    summary.wall_seconds = time.perf_counter() - t0
                    bar.update(n)
                    bar.set_postfix_str(f"{summary.events_per_second:.3g} events/s", refresh=False)
                    chunks += 1
                    if stop_after_chunks is not None and chunks >= stop_after_chunks:
                        break
                    if stop.is_set():  # the KeyboardInterrupt itself may have been swallowed
                        raise KeyboardInterrupt
            except KeyboardInterrupt:
                bar.close()
                if store.replacing:
                    raise Interrupted(f"interrupted: the --force trajectory is discarded and {output} is "
                                      "unchanged (it is replaced only when the trajectory completes); run "
                                      "the --force command again to replace it", 0, spec.taps) from None
                raise Interrupted(f"interrupted: {max(store.trajectory_rows(a) - 1, 0)} of {spec.taps} taps are "
                                  f"safely in {output}; to finish: {resume_hint or 'rerun with resume=True'}",
                                  max(store.trajectory_rows(a) - 1, 0), spec.taps) from None
        bar.close()
        summary.wall_seconds = time.perf_counter() - t0
        complete = rows >= total_rows
        return summary
    finally:
        close_store(store, complete)

"""Replicas as LAMMPS ``-partition`` worlds under the MPICH wheel's ``mpirun``.

``mpirun -np W lmp -partition Wx1 -in <top> -plog <log> -pscreen none`` runs W independent
LAMMPS worlds of one process each in one MPI job. The top input sets the shared variables
of ``lammps_inputs/bed.in`` as strings and the per-world ones (data file, tap velocity) as
``world`` variables, then includes ``run_taps.in``; each world prints one ``tapsuite-tap``
line per tap into its own log, which is parsed here.

A LAMMPS error in any world aborts the MPI job; the error is raised as a Python error
with the failing world's LAMMPS message. A ``timeout`` bounds the job, so a stuck MPI
launch can never hang the caller.

:class:`PartitionExecutor` makes this an executor of the one ensemble runner
(``run_ensemble(scene, out, engine=LAMMPS, executor=PartitionExecutor(W))``,
``tapsuite run lammps ... --partitions W``): the LAMMPS engine's units W at a time, each
batch one ``mpirun -np W`` job. It writes no snapshots (the runner says so).
"""

from __future__ import annotations

import itertools
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edmd.simulation import tap_velocity
from edmd.ensemble import prepare_scene_bed
from edmd.executors import Executor
from edmd.scene import Scene

from .lammps_adapter import run_lammps_unit
from .lammps_engine import driver_variables, export_bed, inputs_dir, lammps_failure
from .lammps_runtime import LammpsError, lmp_executable, mpirun_executable
from .lammps_scene import LammpsParams, lammps_setup

__all__ = ["WorldSpec", "run_partitioned", "PartitionExecutor"]


@dataclass(frozen=True)
class WorldSpec:
    """One world: a bed (data file) and the amplitude to tap it with."""

    data_file: Path
    amplitude: float


def _top_input(path: Path, variables: dict[str, str], worlds: list[WorldSpec], gravity: float) -> None:
    lines = ["# tapsuite: replicas as -partition worlds (validation/lammps_partition.py)"]
    lines += [f"variable {k} string {v}" for k, v in variables.items()]
    lines.append("variable data_file world " + " ".join(os.fspath(w.data_file) for w in worlds))
    lines.append("variable tap_velocity world "
                 + " ".join(repr(tap_velocity(float(w.amplitude), gravity)) for w in worlds))
    lines.append(f"include {variables['inputs']}/run_taps.in")
    path.write_text("\n".join(lines) + "\n")


def _parse(log: Path, taps: int) -> dict[str, np.ndarray]:
    rows = [ln.split() for ln in log.read_text().splitlines() if ln.startswith("tapsuite-tap ")]
    if len(rows) != taps + 1:
        raise LammpsError(f"{log}: expected {taps + 1} tapsuite-tap lines, found {len(rows)}")
    a = np.array([[float(x) for x in r[1:]] for r in rows])
    return {
        "volumes": a[:, 1], "bulk_volumes": a[:, 2], "kinetic_energy": a[:, 3],
        "max_overlap": np.maximum(a[:, 4], 0.0),
        "events": np.diff(a[:, 5], prepend=0.0).astype(np.int64),
        "tapped": a[:, 6],
    }


def run_partitioned(worlds: list[WorldSpec], *, params: LammpsParams, restitution: float,
                    taps: int, interval: float, layer_height: float = 1.0, gravity: float = 1.0,
                    workdir: str | os.PathLike, timeout: float = 3600.0) -> list[dict[str, np.ndarray]]:
    """Run ``worlds`` as one ``mpirun -np len(worlds)`` job; per-world per-tap arrays.

    The arrays are those of :class:`validation.lammps_engine.LammpsTapSeries` (``events`` =
    timesteps per interval), for the same inputs and hence the same numbers to the 17
    digits printed.
    """
    if not worlds:
        return []
    mpirun, lmp = mpirun_executable(), lmp_executable()
    if mpirun is None or lmp is None:
        raise LammpsError("the -partition mode needs the wheels' mpirun and lmp beside this "
                          "Python (pip install 'tapsuite[lammps]')")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    var = driver_variables(params, restitution=restitution, gravity=gravity,
                           layer_height=layer_height)
    var["taps"] = str(int(taps))
    var["interval_steps"] = str(max(1, round(interval / params.timestep)))
    top = workdir / "partitions.in"
    _top_input(top, var, worlds, gravity)
    n = len(worlds)
    log = workdir / "world.log"
    cmd = [os.fspath(mpirun), "-np", str(n), os.fspath(lmp), "-partition", f"{n}x1",
           "-in", os.fspath(top), "-plog", os.fspath(log), "-pscreen", "none", "-nocite",
           "-log", os.fspath(workdir / "universe.log")]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=workdir)
    except subprocess.TimeoutExpired as exc:
        raise LammpsError(f"the -partition job ({n} worlds) did not finish in {timeout:g} s") from exc
    logs = [Path(f"{log}.{i}") for i in range(n)]
    if out.returncode != 0:
        for lg in logs:
            text = lg.read_text() if lg.is_file() else ""
            err = [ln for ln in text.splitlines() if ln.startswith("ERROR")]
            if err:
                raise lammps_failure(err[0], f"-partition world {lg.suffix[1:]}", params)
        raise LammpsError(f"the -partition job failed (exit {out.returncode}): "
                          f"{(out.stdout + out.stderr)[-1500:]}")
    return [_parse(lg, taps) for lg in logs]


class PartitionExecutor(Executor):
    """An executor (``edmd.executors`` protocol) of the LAMMPS engine's units as ``-partition``
    worlds: W units at a time, one ``mpirun -np W`` job per batch. Same numbers as the
    in-process units to a few ulp (the measures come from LAMMPS' variable parser)."""

    writes_snapshots = False

    def __init__(self, partitions: int, *, timeout: float = 3600.0):
        if isinstance(partitions, bool) or not isinstance(partitions, int) or partitions < 1:
            raise ValueError(f"partitions must be an integer >= 1, not {partitions!r}")
        self.workers = self.partitions = partitions
        self.timeout = float(timeout)
        self.description = f"{partitions} LAMMPS -partition world{'s' if partitions != 1 else ''} (mpirun)"

    def imap_unordered(self, fn, tasks):
        if fn is not run_lammps_unit:
            raise ValueError("the -partition executor runs the lammps engine's units only "
                             f"(asked to run {getattr(fn, '__qualname__', fn)!r})")
        tasks = iter(tasks)
        with tempfile.TemporaryDirectory(prefix="tapsuite-partitions-") as tmp:
            for i in itertools.count():
                batch = list(itertools.islice(tasks, self.partitions))
                if not batch:
                    return
                try:
                    results = self._batch([args for _, args in batch], Path(tmp) / f"batch{i}")
                except Exception as exc:  # noqa: BLE001 - the MPI job failed: every world of it
                    for key, _ in batch:
                        yield key, None, exc
                    continue
                for (key, _), res in zip(batch, results):
                    yield key, res, None

    def _batch(self, units: list[tuple], workdir: Path) -> list[dict]:
        text, *_, source = units[0]
        scene = Scene.loads(text, source=source)
        setup = lammps_setup(scene)
        workdir.mkdir(parents=True, exist_ok=True)
        worlds = []
        for _, a, r, seed, _, _ in units:
            sim = prepare_scene_bed(scene, seed)
            worlds.append(WorldSpec(export_bed(sim, workdir / f"A{a!r}-r{r}.data"), a))
        return run_partitioned(worlds, params=setup.params, restitution=setup.restitution,
                               taps=setup.taps, interval=setup.interval, layer_height=setup.layer_height,
                               gravity=setup.gravity, workdir=workdir, timeout=self.timeout)


"""Estimates before work: the one place the size and cost of a run are estimated.

Everything here is O(1) arithmetic on the inputs (no seeds computed, nothing allocated),
so an absurd request is refused before it starts, with the estimate
(docs/running.md, "Estimates before work"). The limits are the machine's, not arbitrary:

* **memory**: an estimate above the memory available (``analysis.resources``) is refused;
* **disk**: a results file whose finished size exceeds the whole disk of its folder is refused
  (one that only exceeds its free space fails at creation, where the store reserves it);
* **engine limits**: the C++ engine numbers spheres and cells with 32-bit ints, so more
  than 2**31 - 1 of either is refused;
* **events**: one advance stops at the event cap (``DEFAULT_EVENT_CAP``, 2e9) with a
  ``CollapseError``; a stage estimated to need more events than that in one advance
  (equilibration, settling, one tap interval) is refused up front rather than stopped
  after ~15 minutes. Estimated total CPU time is reported (and warned about above
  ``WARN_CPU_SECONDS``), never refused: long runs are legitimate.

The constants are measured (docs/running.md): ``BYTES_PER_SPHERE`` from the resident size of
a 2e5-sphere bed with neighbour lists (~500 B, doubled for the façade's copies);
``SETTLED_EVENT_RATE``, the pair + wall + cell events per sphere per time unit sqrt(a/g) of
a settled 120-sphere bed under the shipped power law (41; a chattering law such as "tc"
has 10^4, so the event estimates are lower bounds); ``EVENTS_PER_SECOND`` the engine's
speed on one core (2.3e6 for that bed).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

from analysis.resources import ResourceError, available_memory, format_bytes, free_disk
from edmd.limits import BED_SKIN, DEFAULT_EVENT_CAP, DENSE_BULK_PHI, DENSE_BULK_SKIN
from edmd.schema import SceneError

__all__ = ["ResourceError", "RunEstimate", "estimate_run", "check_run", "check_fluid",
           "check_simulation", "check_flight", "check_series_memory", "grid_cells", "flight_height",
           "MAX_INDEX", "BYTES_PER_SPHERE", "SETTLED_EVENT_RATE", "EVENTS_PER_SECOND"]

MAX_INDEX = 2**31 - 1          # spheres and cells are int32-indexed in the C++ core
BYTES_PER_SPHERE = 1024        # engine + façade, per sphere (measured ~500 B with lists)
CELL_BYTES = 4                 # one int32 list head per cell
CELL_MIN = 1.0 + 1e-9          # kCellMin of edmd/src/engine.cpp: cells at least one diameter wide
SETTLED_EVENT_RATE = 40.0      # events per sphere per time unit sqrt(a/g), settled bed (lower bound)
EVENTS_PER_SECOND = 2.0e6      # engine events per CPU-second (one core)
WARN_CPU_SECONDS = 3600.0      # the CLI warns, even with --quiet, above one CPU-hour
SMALL_BYTES = 64 * 2**20       # grids below this are never worth measuring the machine for
FLIGHT_ENERGY_FACTOR = 4.0     # a sphere may end up with a few times the largest kinetic energy


def _ncells(length: float, skin: float) -> float:
    c = math.floor(length / (CELL_MIN * (1.0 + skin)))
    return 1.0 if c < 3 else float(c)


def grid_cells(lx: float, ly: float, height: float, *, skin: float, wall: bool = True) -> float:
    """Cells of the engine's grid: a periodic box Lx x Ly x height, or a bed up to ``height``."""
    if not wall:
        return _ncells(lx, skin) * _ncells(ly, skin) * _ncells(height, skin)
    return _ncells(lx, skin) * _ncells(ly, skin) * (max(height, 0.0) / (CELL_MIN * (1.0 + skin)) + 2.0)


def flight_height(z_max: float, v2_max: float, gravity: float, dt: float | None = None) -> float:
    """The highest centre a bed may reach: ``z_max`` plus a few times the largest kinetic
    energy's rise (under gravity), or the fastest straight flight over ``dt`` (without)."""
    if gravity > 0:
        return z_max + FLIGHT_ENERGY_FACTOR * v2_max / (2.0 * gravity)
    return z_max + 2.0 * math.sqrt(v2_max) * (dt if dt is not None else math.inf)


def _grid_problem(cells: float) -> str | None:
    if not cells <= MAX_INDEX:
        return (f"about {cells:.3g} cells, beyond the engine's limit of {MAX_INDEX} (32-bit cell "
                f"indices)")
    need = cells * CELL_BYTES
    if need <= SMALL_BYTES:  # the common case, without reading /proc at every advance
        return None
    have = available_memory()
    if not need <= have:
        return f"about {format_bytes(need)} for its cell grid, {format_bytes(have)} available"
    return None


def check_fluid(n: int, box_side: float, skin: float = 0.0) -> None:
    """Before insertion: N spheres in a periodic cube of side ``box_side``."""
    if n > MAX_INDEX:
        raise ResourceError(f"n_particles = {n} is beyond the engine's limit of {MAX_INDEX} spheres "
                            "(32-bit sphere indices)")
    mem = n * BYTES_PER_SPHERE
    if not mem <= available_memory():
        raise ResourceError(f"{n} spheres need about {format_bytes(mem)} of memory for the engine alone "
                            f"({BYTES_PER_SPHERE} B per sphere); {format_bytes(available_memory())} "
                            "available; use fewer spheres (n_particles)")
    cells = grid_cells(box_side, box_side, box_side, skin=skin, wall=False) if math.isfinite(box_side) else math.inf
    prob = _grid_problem(cells)
    if prob:
        raise ResourceError(f"a fluid of {n} spheres in a periodic cube of side {box_side:.4g} needs {prob}; "
                            "a larger phi_initial (a smaller box) or fewer spheres needs less")
    have = available_memory()
    if not mem + cells * CELL_BYTES <= have:
        raise ResourceError(f"{n} spheres need about {format_bytes(mem + cells * CELL_BYTES)} of memory "
                            f"({BYTES_PER_SPHERE} B per sphere plus the cell grid); {format_bytes(have)} "
                            "available; use fewer spheres")


def check_simulation(n: int, lx: float, ly: float, height: float, *, wall: bool, skin: float) -> None:
    """Before building the engine: N spheres, the box, the highest centre (bed) or Lz (bulk)."""
    if n > MAX_INDEX:
        raise ResourceError(f"{n} spheres are beyond the engine's limit of {MAX_INDEX}")
    cells = grid_cells(lx, ly, height, skin=skin, wall=wall)
    prob = _grid_problem(cells)
    if prob:
        where = f"its highest centre at z = {height:.4g}" if wall else f"a box {lx:g} x {ly:g} x {height:g}"
        raise ResourceError(f"a simulation with {where} needs {prob}; bring the spheres into a "
                            "bed of sensible height (or a smaller box)")


def check_flight(sim_desc: str, lx: float, ly: float, z_max: float, v2_max: float, gravity: float,
                 dt: float | None, skin: float) -> None:
    """Before an advance of a bed: the cell grid must hold the highest centre it can reach."""
    h = flight_height(z_max, v2_max, gravity, dt)
    cells = grid_cells(lx, ly, h, skin=skin, wall=True) if math.isfinite(h) else math.inf
    prob = _grid_problem(cells)
    if prob:
        raise ResourceError(
            f"{sim_desc}: the fastest sphere (|v| = {math.sqrt(v2_max):.3g}) may rise to z ~ {h:.3g}, and "
            f"the engine's grid up there needs {prob}; refused before advancing (reduce the velocities, "
            f"or the time step dt without gravity)")


def check_series_memory(taps: int, arrays: int = 5, what: str = "run_taps") -> None:
    need = 8.0 * (taps + 1) * arrays
    have = available_memory()
    if not need <= have:
        raise ResourceError(f"{what}: {taps} taps need {arrays} per-tap arrays of {format_bytes(need / arrays)} "
                            f"each ({format_bytes(need)}); {format_bytes(have)} available; run fewer taps "
                            "(a long trajectory is streamed in chunks: use `tapsuite trajectory`)")


@dataclass
class RunEstimate:
    """What a run will need; ``problems`` are (scene key, message) pairs that refuse it."""

    worker_bytes: float
    parent_bytes: float
    file_bytes: float
    events_per_unit: float
    units: int
    cpu_seconds: float
    problems: list = field(default_factory=list)

    def describe(self, events: bool = True) -> str:
        """``events=False``: sizes only (the event count is the EDMD engine's: a DEM leg's cost is
        its timesteps', measured by benchmarks/bench_engines.py)."""
        sizes = (f"estimated: results file ~{format_bytes(self.file_bytes)}, memory ~"
                 f"{format_bytes(self.worker_bytes)} per worker")
        if not events:
            return sizes
        cpu = (f"{self.cpu_seconds / 3600.0:.3g} CPU-hours" if self.cpu_seconds >= 360
               else f"{self.cpu_seconds:.2g} CPU-seconds")
        return sizes + f", >= {self.events_per_unit * self.units:.3g} events (~{cpu} at {EVENTS_PER_SECOND:.2g} events/s)"


def estimate_run(scene, *, layout: str = "ensemble", engine: str = "edmd", output=None,
                 resume: bool = False) -> RunEstimate:
    """The estimate of running ``scene`` (``layout`` "ensemble" or "trajectory") into ``output``."""
    sy, pr, tp = scene.system, scene.preparation, scene.tapping
    n, g, phi = int(sy.n_particles), float(sy.gravity), float(sy.phi_initial)
    side = (n * math.pi / (6.0 * phi)) ** (1.0 / 3.0) if phi > 0 else math.inf
    problems: list = []
    if g == 0 and max(scene.tapping.amplitudes) > 0:
        problems.append(("[system] gravity", "gravity = 0: a tap adds A sqrt(g a) to v_z "
                         "(edmd.simulation.tap_velocity), which is 0 without gravity, and the bed "
                         "never settles; give the scene gravity > 0"))
    if n > MAX_INDEX:
        problems.append(("[system] n_particles", f"n_particles = {n} is beyond the engine's limit of "
                         f"{MAX_INDEX} spheres (32-bit sphere indices)"))
    have = available_memory()
    if not problems and not n * BYTES_PER_SPHERE <= have:
        problems.append(("[system] n_particles", f"n_particles = {n} needs about "
                         f"{format_bytes(n * BYTES_PER_SPHERE)} of memory for the engine alone "
                         f"({BYTES_PER_SPHERE} B per sphere); {format_bytes(have)} available"))
    bulk_skin = DENSE_BULK_SKIN if phi > DENSE_BULK_PHI else 0.0
    bulk_cells = grid_cells(side, side, side, skin=bulk_skin, wall=False) if math.isfinite(side) else math.inf
    prob = _grid_problem(bulk_cells)
    if prob and not problems:
        problems.append(("[system] phi_initial", f"phi_initial = {phi:g} puts {n} spheres in a periodic "
                         f"cube of side {side:.3g}, which needs {prob}; raise phi_initial"))
    amp_max = max(tp.amplitudes)
    apex = float(tp.bottom_layer_height) + FLIGHT_ENERGY_FACTOR * amp_max ** 2 / 2.0  # (A sqrt g)^2 / 2g
    height = max(side + 0.5, apex) if math.isfinite(side) else math.inf
    bed_cells = grid_cells(side, side, height, skin=BED_SKIN) if math.isfinite(height) else math.inf
    p2 = _grid_problem(bed_cells) if engine == "edmd" and not prob else None
    if not problems:
        if p2:
            problems.append(("[tapping] amplitudes", f"a tap of A = {amp_max:g} launches spheres up to "
                             f"z ~ {apex:.3g} diameters, and the engine's grid up there needs {p2}; "
                             "use smaller amplitudes"))
    taps = int(tp.taps)
    traj_taps = int(scene.trajectory.taps) if scene.trajectory is not None else 0
    series = taps if layout == "ensemble" else min(traj_taps, int(scene.trajectory.chunk_taps))
    cells = 0.0 if (prob or p2) else max(bulk_cells, bed_cells if engine == "edmd" else 0.0)
    worker = n * BYTES_PER_SPHERE + cells * CELL_BYTES + 8.0 * (series + 1) * 12
    if not worker <= have and not problems:
        key = ("[tapping] taps" if 8.0 * (series + 1) * 12 > n * BYTES_PER_SPHERE + cells * CELL_BYTES
               else "[system] n_particles")
        problems.append((key, f"one work unit needs about {format_bytes(worker)} of memory ({n} spheres, "
                         f"{series} taps of per-tap arrays); {format_bytes(have)} available"))
    amps = len(tp.amplitudes)
    reps = int(scene.ensemble.replicas)
    n_fields = 5 + (0 if scene.settling.rule == "fixed" else 2)  # + settle_times, settled
    n_traj = len(scene.trajectory_amplitudes())
    traj_bytes = n_traj * (traj_taps + 1) * 8.0 * n_fields + n_traj * n * 8.0 * 7
    if layout == "ensemble":
        file_bytes = amps * reps * (taps + 1) * 8.0 * n_fields + reps * (8.0 + amps) + traj_bytes
        parent = reps * (8.0 + amps) + 8.0 * (taps + 1) * 12
        units = amps * reps
    else:
        file_bytes, parent, units = traj_bytes, 0.0, 1
    if not parent <= have and not problems:
        problems.append(("[ensemble] replicas", f"replicas = {reps} x {amps} amplitudes: the seeds and "
                         f"completion flags alone need {format_bytes(parent)} of memory; "
                         f"{format_bytes(have)} available"))
    if output is not None:
        need = file_bytes
        if resume and os.path.exists(output):
            need = max(0.0, file_bytes - os.path.getsize(output))
        # A file larger than the whole disk can never be written: the scene asks too much
        # (bad input). One that fits the disk but not its free space is left to the store,
        # which reserves the space at creation and fails cleanly (exit 1, "no space left").
        free = free_disk(output, field="total")
        if not need <= free and not problems:
            key = ("[ensemble] replicas" if layout == "ensemble" and amps * reps * (taps + 1) * 8.0 >= traj_bytes
                   else "[trajectory] taps")
            problems.append((key, f"the results file {output} would grow to about {format_bytes(file_bytes)} "
                             f"({amps} amplitudes x {reps} replicas x {taps + 1} taps"
                             + (f", {n_traj} trajectories of {traj_taps + 1} taps" if n_traj else "")
                             + f"); its disk holds only {format_bytes(free)} in all"))
    # events (EDMD): preparation and every interval are one advance each, capped at DEFAULT_EVENT_CAP
    unit_time = math.sqrt(g) if g > 0 else 1.0  # engine time per unit sqrt(a/g) is 1/sqrt(g)
    equil_pairs = n * int(pr.equilibration_collisions_per_particle) / 2.0
    # a dilute fluid crosses many cells per free path (lambda = 1 / (sqrt 2 6 phi) diameters,
    # cells >= 1 wide): phi_initial 1e-6 makes ~1e5 cell events per collision
    mean_free_path = 1.0 / (math.sqrt(2.0) * 6.0 * phi) if phi > 0 else math.inf
    equil_events = equil_pairs * (1.0 + 3.0 * mean_free_path)
    settle_events = n * SETTLED_EVENT_RATE * float(pr.settle_time) * unit_time
    interval_events = n * SETTLED_EVENT_RATE * float(tp.interval) * unit_time
    for key, ev, what in (("[preparation] equilibration_collisions_per_particle", equil_pairs,
                           "the equilibration's pair collisions"),
                          ("[preparation] settle_time", settle_events, "settling the bed"),
                          ("[tapping] interval", interval_events if engine == "edmd" else 0.0,
                           "one tap interval of a settled bed")):
        if ev > DEFAULT_EVENT_CAP and not problems:
            problems.append((key, f"{what} needs at least ~{ev:.3g} events in one advance (N = {n}, "
                             f"g = {g:g}; >= {SETTLED_EVENT_RATE:g} events per sphere per time unit "
                             f"sqrt(a/g)), beyond the engine's cap of {DEFAULT_EVENT_CAP:.2g} events per "
                             "advance: the run would stop there; lower it"))
    tap_count = taps if layout == "ensemble" else traj_taps
    per_unit = equil_events + settle_events + (interval_events if engine == "edmd" else 0.0) * tap_count
    return RunEstimate(worker_bytes=worker, parent_bytes=parent, file_bytes=file_bytes,
                       events_per_unit=per_unit, units=units,
                       cpu_seconds=per_unit * units / EVENTS_PER_SECOND, problems=problems)


def check_run(scene, output=None, *, layout: str = "ensemble", engine: str = "edmd",
              resume: bool = False) -> RunEstimate:
    """:func:`estimate_run`, refused as a :class:`SceneError` naming the scene file and key."""
    est = estimate_run(scene, layout=layout, engine=engine, output=output, resume=resume)
    if est.problems:
        key, msg = est.problems[0]  # the first cause found; the others follow from it or wait their turn
        raise SceneError(f"{scene.source}: {key}: refused before starting: {msg}")
    return est

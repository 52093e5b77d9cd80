"""The paper's protocol on one system: bulk fluid, preparation of the bed, taps.

Everything random is drawn from ``numpy.random.default_rng(seed)`` (PCG64, portable)
and the C++ insertion's own portable generator seeded from it, so a prepared bed is a
bitwise-reproducible function of its arguments and seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import _core, budget
from .restitution import Restitution
from .schema import default as _default
from .settling import FixedInterval, Settled, measurement
from .simulation import DEFAULT_EVENT_CAP, Simulation

#: Random sequential insertion jams near phi = 0.38 (3D RSA); below this limit it places
#: 1000 spheres in well under a second. Above it, use method="lattice".
INSERTION_LIMIT = 0.30
#: A simple-cubic lattice fits spheres of unit diameter up to pi/6; we stop below the
#: hard-sphere freezing point so the melted lattice is an equilibrium fluid.
LATTICE_LIMIT = 0.49
_INSERTION_ATTEMPTS_PER_SPHERE = 20_000


def box_length(n_particles: int, phi: float) -> float:
    """Side of the cube holding n unit spheres at packing fraction phi."""
    return (n_particles * math.pi / 6.0 / phi) ** (1.0 / 3.0)


def _check_count(n_particles) -> int:
    if isinstance(n_particles, bool) or not isinstance(n_particles, (int, np.integer)):
        raise ValueError(f"n_particles must be an integer, got {n_particles!r}")
    if n_particles < 1:
        raise ValueError(f"n_particles must be >= 1, got {n_particles}")
    return int(n_particles)


def random_positions(n_particles: int, phi: float, seed: int) -> np.ndarray:
    """Random sequential insertion at packing fraction phi in a periodic cube."""
    n = _check_count(n_particles)
    if not (0 < phi <= INSERTION_LIMIT):
        raise ValueError(f"phi_initial = {phi!r} is out of reach of random insertion: it must be in "
                         f"(0, {INSERTION_LIMIT}] (the insertion limit); use method = 'lattice' for "
                         f"denser fluids, up to {LATTICE_LIMIT}")
    L = box_length(n, phi)
    budget.check_fluid(n, L)  # before the core allocates: n_particles 1e9 or phi 1e-300 are refused here
    return _core.random_insertion(n, L, int(seed) % 2**64, _INSERTION_ATTEMPTS_PER_SPHERE * n)


def lattice_positions(n_particles: int, phi: float, rng: np.random.Generator) -> np.ndarray:
    """n spheres on randomly chosen sites of the coarsest simple-cubic lattice that holds them."""
    n = _check_count(n_particles)
    if not (0 < phi <= LATTICE_LIMIT):
        raise ValueError(f"phi_initial = {phi!r} is out of reach of the lattice preparation: it must be "
                         f"in (0, {LATTICE_LIMIT}] (below hard-sphere freezing)")
    L = box_length(n, phi)
    budget.check_fluid(n, L)
    m = math.ceil(round(n ** (1.0 / 3.0), 9))
    spacing = L / m
    if spacing < 1.0:
        raise ValueError(f"phi_initial = {phi} with N = {n}: a {m}^3 lattice in a box of side {L:.4g} "
                         f"has spacing {spacing:.4g} < 1")
    sites = np.stack(np.meshgrid(*(np.arange(m),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    chosen = np.sort(rng.choice(len(sites), size=n, replace=False))
    return (sites[chosen] + 0.5) * spacing


def maxwell_boltzmann(n: int, rng: np.random.Generator, kT: float = 1.0) -> np.ndarray:
    """Velocities with zero total momentum (N > 1) and kinetic energy exactly (3N - 3) kT / 2."""
    v = rng.normal(size=(n, 3))
    if n > 1:
        v -= v.mean(axis=0)
        dof = 3 * n - 3
        v *= math.sqrt(dof * kT / np.sum(v * v))
    return v


# The keyword defaults are the scene's (edmd.schema declares each once).
_GRAVITY = _default("system", "gravity")
_METHOD = _default("preparation", "method")
_COLLISIONS = _default("preparation", "equilibration_collisions_per_particle")
_LAYER = _default("tapping", "bottom_layer_height")


def bulk_fluid(n_particles: int, phi: float, *, seed: int, method: str = _METHOD,
               equilibration_collisions_per_particle: int = _COLLISIONS,
               event_cap: int | None = None) -> Simulation:
    """An equilibrated elastic hard-sphere fluid in a periodic cube (kT = 1)."""
    n = _check_count(n_particles)
    rng = np.random.default_rng(seed)
    if method == "insertion":
        pos = random_positions(n, phi, int(rng.integers(2**63)))
    elif method == "lattice":
        pos = lattice_positions(n, phi, rng)
    else:
        raise ValueError(f"preparation method {method!r} is unknown; choose 'insertion' or 'lattice'")
    if equilibration_collisions_per_particle < 0:
        raise ValueError("equilibration_collisions_per_particle must be >= 0, got "
                         f"{equilibration_collisions_per_particle!r}")
    L = box_length(n, phi)
    cap = DEFAULT_EVENT_CAP if event_cap is None else int(event_cap)
    if n * equilibration_collisions_per_particle // 2 > cap:
        raise budget.ResourceError(
            f"equilibration_collisions_per_particle = {equilibration_collisions_per_particle} means "
            f"{n * equilibration_collisions_per_particle // 2:.3g} pair collisions for {n} spheres, beyond "
            f"the event cap of {cap:.3g} events per advance: it would stop at the cap; ask for fewer")
    sim = Simulation(pos, maxwell_boltzmann(n, rng), (L, L, L), event_cap=event_cap, check_overlaps=False)
    if n > 1:
        # a pair collision involves two spheres: N c / 2 collisions give c per sphere
        sim.advance_collisions(n * equilibration_collisions_per_particle // 2)
    return sim


def open_bed(fluid: Simulation, *, restitution: Restitution, gravity: float = _GRAVITY,
             event_cap: int | None = None, sleep=None) -> Simulation:
    """Cut z open: wall at z = 0, every centre lifted by 1/2 (so z >= 1/2), spheres at rest.

    Lifting by 1/2 rather than onto the wall keeps the lowest sphere strictly above it: a
    sphere at rest exactly on the wall would need a resting contact, which EDMD cannot do.
    """
    pos = np.array(fluid.positions)
    pos[:, 2] += 0.5
    lx, ly, _ = fluid.box
    return Simulation(pos, np.zeros_like(pos), (lx, ly, None), wall=True, gravity=gravity,
                      restitution=restitution, event_cap=event_cap, check_overlaps=False, sleep=sleep)


def prepare_bed(n_particles: int, phi_initial: float, *, restitution: Restitution, gravity: float = _GRAVITY,
                equilibration_collisions_per_particle: int = _COLLISIONS, settle_time: float = 50.0,
                method: str = _METHOD, seed: int, event_cap: int | None = None,
                settling=None) -> Simulation:
    """The preparation stage: an equilibrated fluid at phi_initial, cut open, settled under gravity.

    The bed settles by ``settling`` (an edmd.settling rule; default: the fixed interval), at
    most ``settle_time``, so tap 0 is measured as every later tap is. The returned bed is
    tap 0 (the paper's rho_0 sample), a deterministic function of the arguments and
    ``seed``; ``bed.preparation`` holds what the rule saw (edmd.settling.Settled).
    """
    if not isinstance(restitution, Restitution):
        raise TypeError(f"restitution must be an edmd.Restitution, got {type(restitution).__name__}")
    if not math.isfinite(gravity) or gravity < 0:
        raise ValueError(f"gravity must be >= 0, got {gravity!r}")
    if not math.isfinite(settle_time) or settle_time < 0:
        raise ValueError(f"settle_time must be >= 0, got {settle_time!r}")
    fluid = bulk_fluid(n_particles, phi_initial, seed=seed, method=method,
                       equilibration_collisions_per_particle=equilibration_collisions_per_particle,
                       event_cap=event_cap)
    settling = settling if settling is not None else FixedInterval()
    if settling.sleep is not None and gravity == 0:
        raise ValueError("sleeping spheres need gravity > 0")
    bed = open_bed(fluid, restitution=restitution, gravity=gravity, event_cap=event_cap, sleep=settling.sleep)
    bed.preparation = settling.settle(bed, settle_time)
    bed.preparation_events = sum(fluid.event_counts[k] for k in ("pair", "cell", "stale")) + bed.preparation.events
    return bed


@dataclass
class TapSeries:
    """Measurements after every tap; index 0 is the state before the first tap."""

    volumes: np.ndarray         # the paper's V = Lx Ly (max z + 1/2)
    bulk_volumes: np.ndarray    # Lx Ly 2 <z>
    kinetic_energy: np.ndarray  # total kinetic energy at the measurement
    events: np.ndarray          # events in the interval that ended at the measurement
    settle_times: np.ndarray    # time from the tap to the measurement (the rule's, at most the interval)
    settled: np.ndarray         # 1: the rule saw the packing settle; 0: the interval cap came first


def run_taps(sim: Simulation, amplitude: float, *, taps: int, interval: float, layer_height: float = _LAYER,
             settling=None, progress: Callable[[int, int], None] | None = None) -> TapSeries:
    """Tap ``taps`` times and measure the bed after each, once ``settling`` says it settled.

    ``settling`` is an edmd.settling rule (default: the fixed interval, the plain reference);
    ``interval`` is its cap: a tap with ``settled == 0`` reached it unsettled. The default
    law has no residual floor: after a tap its kinetic energy keeps falling (about as 1/t^2),
    its cost grows as t^2 and the bed keeps compacting for tens of time units at N = 1000
    (docs/settling.md), so a fixed interval may measure a bed that is still settling.
    ``progress(taps_done, events_in_last_interval)`` is called after each tap.
    """
    if isinstance(taps, bool) or not isinstance(taps, (int, np.integer)) or taps < 0:
        raise ValueError(f"taps must be an integer >= 0, got {taps!r}")
    if not math.isfinite(interval) or interval <= 0:
        raise ValueError(f"interval must be > 0, got {interval!r}")
    if not sim.wall:
        raise ValueError("run_taps needs a bed (a Simulation with wall=True)")
    budget.check_series_memory(taps)  # before allocating: taps = 1e10 is refused with the estimate
    shape = taps + 1
    series = TapSeries(np.empty(shape), np.empty(shape), np.empty(shape), np.zeros(shape, np.int64),
                       np.zeros(shape), np.zeros(shape))

    def measure(k: int, events: int, seen: Settled) -> None:
        series.volumes[k], series.bulk_volumes[k], series.kinetic_energy[k] = measurement(sim, seen)
        series.events[k] = events
        series.settle_times[k] = seen.elapsed
        series.settled[k] = 1.0 if seen.settled else 0.0

    settling = settling if settling is not None else FixedInterval()
    prep = getattr(sim, "preparation", None)
    measure(0, getattr(sim, "preparation_events", 0), prep if prep is not None else Settled(0, 0.0, True))
    for k in range(1, shape):
        sim.tap(amplitude, layer_height)
        seen = settling.settle(sim, interval)
        measure(k, seen.events, seen)
        if progress is not None:
            progress(k, seen.events)
    return series

"""Simulation: the Python façade over the C++ core, and its one validation gate."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from . import _core, budget
from .restitution import Restitution
from .settling import SleepRule

from .limits import BED_SKIN, DEFAULT_EVENT_CAP, DENSE_BULK_PHI, DENSE_BULK_SKIN  # noqa: E402,F401 - re-exported


def tap_velocity(amplitude: float, gravity: float) -> float:
    """The tap rule, in one place for both engines: a tap of amplitude A adds A sqrt(g a) to v_z.

    A is dimensionless (docs/scenes.md, the paper); the sphere diameter a is the length unit
    (a = 1), so the velocity added is ``A * sqrt(gravity)``. Gravity 0 has no velocity scale:
    a tap with A > 0 is then an error rather than a silent no-op.
    """
    if not math.isfinite(amplitude) or amplitude < 0:
        raise ValueError(f"tap amplitude A must be >= 0, got {amplitude!r}")
    if not math.isfinite(gravity) or gravity < 0:
        raise ValueError(f"gravity must be >= 0, got {gravity!r}")
    if gravity == 0 and amplitude > 0:
        raise ValueError("a tap adds A sqrt(g a) to v_z: with gravity 0 that velocity scale is 0, "
                         "so a tap of A > 0 would do nothing; give the bed gravity > 0")
    return float(amplitude) * math.sqrt(gravity)


def as_state_array(value, name: str, n: int | None = None, cols: int | None = 3,
                   allow_minus_inf: bool = False) -> np.ndarray:
    """The one gate for arrays: float64, C-contiguous, the right shape, finite."""
    arr = np.ascontiguousarray(value, dtype=np.float64)
    shape = (n if n is not None else arr.shape[0] if arr.ndim else -1,) + ((cols,) if cols else ())
    if arr.shape != shape:
        want = "(N, 3)" if cols else "(N,)"
        raise ValueError(f"{name} must have shape {want}" + (f" with N = {n}" if n is not None else "")
                         + f", got {arr.shape}")
    ok = np.isfinite(arr) | (allow_minus_inf & (arr == -np.inf))
    if not np.all(ok):
        bad = np.argwhere(~ok)[0]
        raise ValueError(f"{name} has a non-finite value at index {tuple(int(i) for i in bad)}")
    return arr


def _first_overlap(pos: np.ndarray, lengths: tuple, tol: float) -> tuple[int, int, float] | None:
    """The first pair closer than 1 - tol under the box's periodicity, via a k-d tree."""
    from scipy.spatial import cKDTree

    if len(pos) < 2:
        return None
    periodic = [L for L in lengths if L is not None]
    if len(periodic) == 3:
        tree = cKDTree(np.mod(pos, periodic), boxsize=periodic)
    else:  # x, y periodic only: replicate by hand through a large z box
        span = pos[:, 2].max() - pos[:, 2].min() + 10.0
        shifted = np.column_stack([np.mod(pos[:, 0], lengths[0]), np.mod(pos[:, 1], lengths[1]),
                                   pos[:, 2] - pos[:, 2].min()])
        tree = cKDTree(shifted, boxsize=[lengths[0], lengths[1], 2.0 * span])
    pairs = tree.query_pairs(1.0 - tol, output_type="ndarray")
    if len(pairs) == 0:
        return None
    i, j = sorted(pairs[0])
    d = pos[j] - pos[i]
    for k, L in enumerate(lengths):
        if L is not None:
            d[k] -= L * np.rint(d[k] / L)
    return int(i), int(j), float(np.linalg.norm(d))


class Simulation:
    """Smooth dissipative hard spheres (diameter 1, mass 1) under gravity along -z.

    ``box = (Lx, Ly, Lz)``; x and y are periodic. ``wall=False``: z is periodic with
    length Lz (bulk fluid; gravity must be 0). ``wall=True``: a hard wall at z = 0 (centres
    at z >= 1/2) and an open top; Lz is ignored (pass None).
    """

    def __init__(self, positions, velocities, box, *, wall: bool = False, gravity: float = 0.0,
                 restitution: Restitution | None = None, time: float = 0.0,
                 last_collision=None, event_cap: int | None = None, all_pairs: bool = False,
                 neighbour_skin: float | None = None, check_overlaps: bool = True,
                 sleep: SleepRule | None = None, asleep=None):
        restitution = restitution if restitution is not None else Restitution.elastic()
        if not isinstance(restitution, Restitution):
            raise TypeError(f"restitution must be an edmd.Restitution, got {type(restitution).__name__}")
        pos = as_state_array(positions, "positions")
        n = pos.shape[0]
        if n < 1:
            raise ValueError("a simulation needs at least one sphere (N >= 1), got N = 0")
        vel = as_state_array(velocities, "velocities", n)
        if len(box) != 3:
            raise ValueError(f"box must be (Lx, Ly, Lz), got {box!r}")
        lx, ly, lz = box
        lz = None if wall else lz
        for name, L in (("Lx", lx), ("Ly", ly)) + ((() if wall else (("Lz", lz),))):
            if L is None or not math.isfinite(L) or L <= 0:
                raise ValueError(f"box length {name} must be a positive number, got {L!r}")
            if L < 1.0:
                raise ValueError(f"box length {name} = {L} is below one diameter: a sphere would "
                                 "overlap its own periodic image")
        if not math.isfinite(gravity) or gravity < 0:
            raise ValueError(f"gravity must be >= 0, got {gravity!r}")
        try:
            time = float(np.asarray(time))
        except (TypeError, ValueError):
            raise ValueError(f"time must be a finite number, got {time!r}") from None
        if not math.isfinite(time):
            raise ValueError(f"time must be finite, got {time!r}")
        if neighbour_skin is None:
            dense = not wall and n * math.pi / 6 / (lx * ly * lz) > DENSE_BULK_PHI
            neighbour_skin = BED_SKIN if wall else DENSE_BULK_SKIN if dense else 0.0
        if not math.isfinite(neighbour_skin) or not 0 <= neighbour_skin <= 1:
            raise ValueError(f"neighbour_skin must be in [0, 1] diameters, got {neighbour_skin!r}")
        if gravity > 0 and not wall:
            raise ValueError("gravity needs the wall (wall=True): a periodic z with gravity has no ground")
        if wall:
            low = int(np.argmin(pos[:, 2]))
            if pos[low, 2] < 0.5 - 1e-9:
                raise ValueError(f"sphere {low} has its centre at z = {pos[low, 2]!r}, below the wall "
                                 "(centres must be at z >= 0.5)")
        if check_overlaps:
            hit = _first_overlap(pos, (lx, ly, lz), 1e-9)
            if hit:
                i, j, d = hit
                raise ValueError(f"spheres {i} and {j} overlap: centre distance {d:.12g} < 1")
        # estimates before work (edmd/budget.py): a box or a height whose cell grid the machine
        # cannot hold is refused here, not as std::bad_alloc / max_size() from the core
        budget.check_simulation(n, lx, ly, float(pos[:, 2].max()) if wall else lz, wall=bool(wall),
                                skin=float(neighbour_skin))
        last = (np.full(n, -np.inf) if last_collision is None
                else as_state_array(last_collision, "last_collision", n, cols=None, allow_minus_inf=True))
        self._box = (float(lx), float(ly), None if wall else float(lz))
        self._wall = bool(wall)
        self._gravity = float(gravity)
        self._restitution = restitution
        self.event_cap = DEFAULT_EVENT_CAP if event_cap is None else int(event_cap)
        if self.event_cap < 1:
            raise ValueError(f"event_cap must be >= 1, got {event_cap!r}")
        self._core = _core.Engine(pos, vel, lx=lx, ly=ly, lz=lz if lz is not None else 0.0, wall=wall,
                                  gravity=gravity, time=float(time), last_collision=last,
                                  all_pairs=all_pairs, skin=float(neighbour_skin),
                                  restitution=restitution.core())
        self._skin = float(neighbour_skin)
        self._cache: dict = {}
        if sleep is not None and not isinstance(sleep, SleepRule):
            raise TypeError(f"sleep must be an edmd.SleepRule, got {type(sleep).__name__}")
        if sleep is not None:
            if not (wall and gravity > 0):
                raise ValueError("sleeping spheres need a bed (wall=True) under gravity > 0")
            if self._core.neighbour_lists and sleep.gap > neighbour_skin / 2:
                raise ValueError(f"sleep gap {sleep.gap} must be at most half the neighbour skin "
                                 f"({neighbour_skin})")
            self._core.set_sleep(**sleep.core_args())
        self._sleep = sleep
        if asleep is not None:
            if sleep is None:
                raise ValueError("asleep flags need a sleep rule (sleep=SleepRule(...))")
            flags = np.ascontiguousarray(asleep, dtype=np.uint8)
            if flags.shape != (n,):
                raise ValueError(f"asleep must have shape (N,) with N = {n}, got {flags.shape}")
            self._core.set_asleep(flags)

    # ---- construction from / to state ----
    def state(self) -> dict:
        """The full state: everything needed to continue bitwise identically."""
        state = {"positions": self._core.positions(), "velocities": self._core.velocities(),
                 "time": np.array(self._core.time), "last_collision": self._core.last_collision()}
        if self._sleep is not None:
            state["asleep"] = self._core.asleep()
        return state

    @classmethod
    def from_state(cls, state: Mapping, *, box, wall: bool, gravity: float, restitution: Restitution,
                   event_cap: int | None = None, neighbour_skin: float | None = None,
                   sleep: SleepRule | None = None) -> "Simulation":
        """Rebuild from :meth:`state`; validated exactly as the constructor validates (finite
        positions, velocities and time, no sphere below the wall, no overlap beyond 1e-9)."""
        return cls(state["positions"], state["velocities"], box, wall=wall, gravity=gravity,
                   restitution=restitution, time=state["time"],
                   last_collision=state.get("last_collision"), event_cap=event_cap,
                   neighbour_skin=neighbour_skin, sleep=sleep,
                   asleep=state.get("asleep") if sleep is not None else None)

    def copy(self) -> "Simulation":
        """An independent continuation from this state, with the same box, wall, gravity,
        law, event cap, neighbour skin, sleep rule and kernel: advancing it leaves this one
        untouched (edmd.settling.rest_measure measures on one)."""
        twin = Simulation.from_state(self.state(), box=self.box, wall=self.wall, gravity=self.gravity,
                                     restitution=self.restitution, event_cap=self.event_cap,
                                     neighbour_skin=self.neighbour_skin, sleep=self.sleep)
        if twin.paired_kernel != self.paired_kernel:
            twin.paired_kernel = self.paired_kernel
        return twin

    # ---- dynamics ----
    def advance(self, dt: float, *, until_asleep: bool = False) -> int:
        """Advance by dt (>= 0); returns the number of events processed.

        ``until_asleep`` (with a sleep rule): stop as soon as every sphere sleeps; ``time``
        then tells when that was.
        """
        if not math.isfinite(dt) or dt < 0:
            raise ValueError(f"advance needs a finite dt >= 0, got {dt!r}")
        if until_asleep and self._sleep is None:
            raise ValueError("advance(until_asleep=True) needs a sleep rule (sleep=SleepRule(...))")
        self._check_flight(dt)
        self._cache.clear()
        return self._core.advance(float(dt), self.event_cap, bool(until_asleep))

    def advance_observed(self, dt: float, k: int) -> tuple[int, np.ndarray, np.ndarray]:
        """Advance by k steps of dt in one event loop, reading the spheres at the end of each step
        without stopping there; returns (events, lowest, samples): each sphere's lowest height over
        now and the k samples (its order), and per sample (k x 3) the highest height, the mean
        height and the kinetic energy. The bed ends where ``advance(dt * k)`` leaves it, bitwise:
        k separate advances would each synchronise and round the state (another trajectory) and
        rebuild every cache (in a settled bed, more work than the step's events)."""
        if not math.isfinite(dt) or not dt > 0:
            raise ValueError(f"advance_observed needs a finite dt > 0, got {dt!r}")
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"advance_observed needs a whole number of steps k >= 1, got {k!r}")
        self._check_flight(dt * k)
        start = np.ascontiguousarray(self.positions[:, 2], dtype=float)
        self._cache.clear()
        events, lowest, samples = self._core.advance_observed(float(dt), int(k), self.event_cap, start)
        return int(events), lowest, samples

    def advance_collisions(self, n_pair: int) -> int:
        """Advance until n_pair more pair collisions happened; returns events processed."""
        if n_pair < 0:
            raise ValueError(f"advance_collisions needs n_pair >= 0, got {n_pair!r}")
        if n_pair > self.event_cap:
            raise budget.ResourceError(
                f"advance_collisions({n_pair}) asks for more pair collisions than the event cap of "
                f"{self.event_cap} events per advance allows: it would stop at the cap; ask for fewer")
        self._check_flight(None)
        self._cache.clear()
        return self._core.advance_collisions(int(n_pair), self.event_cap)

    def _check_flight(self, dt: float | None) -> None:
        """A bed's cell grid grows with its highest sphere: refuse an advance whose fastest sphere
        could rise beyond what the machine can hold (edmd/budget.py), before it runs."""
        if not self._wall:
            return
        v = self._core.velocities()
        v2 = float(np.max(np.einsum("ij,ij->i", v, v))) if len(v) else 0.0
        budget.check_flight(f"advance{'' if dt is None else f'({dt:g})'}", self._box[0], self._box[1],
                            self._core.max_z, v2, self._gravity, dt, self._skin)

    def tap(self, amplitude: float, layer_height: float = 1.0) -> int:
        """Add A sqrt(g a) (:func:`tap_velocity`) to v_z of every sphere with centre
        z < layer_height; returns how many."""
        dv = tap_velocity(amplitude, self._gravity)
        if not math.isfinite(layer_height) or layer_height <= 0:
            raise ValueError(f"bottom_layer_height must be > 0, got {layer_height!r}")
        self._cache.clear()
        return self._core.tap(dv, float(layer_height))

    # ---- observables (read-only arrays the user may keep) ----
    def _frozen(self, key: str, make):
        if key not in self._cache:
            arr = make()
            arr.setflags(write=False)
            self._cache[key] = arr
        return self._cache[key]

    @property
    def positions(self) -> np.ndarray:
        return self._frozen("positions", self._core.positions)

    @property
    def velocities(self) -> np.ndarray:
        return self._frozen("velocities", self._core.velocities)

    @property
    def n(self) -> int:
        return self._core.n

    @property
    def box(self) -> tuple:
        return self._box

    @property
    def wall(self) -> bool:
        return self._wall

    @property
    def gravity(self) -> float:
        return self._gravity

    @property
    def neighbour_skin(self) -> float:
        """0: cell stencil; > 0: neighbour lists with this skin (if the box is large enough)."""
        return self._skin if self._core.neighbour_lists else 0.0

    @property
    def paired_kernel(self) -> bool:
        """Whether the neighbour-list pair kernel takes two partners at once (SSE2 on x86-64: the
        default there; False on builds without it). Off, the scalar kernel runs: the same
        trajectories bitwise, slower (a diagnostic switch, for the benchmark's baseline and the
        tests that check the two agree). Runs with a sleep rule always use the scalar kernel."""
        return self._core.paired_kernel

    @paired_kernel.setter
    def paired_kernel(self, on: bool) -> None:
        if on and not _core.Engine.paired_available():
            raise ValueError("paired_kernel: this build has no paired kernel (it needs SSE2 double "
                             "arithmetic, x86-64); the scalar kernel is the one it runs")
        self._core.paired_kernel = bool(on)

    @property
    def sleep(self) -> SleepRule | None:
        return self._sleep

    @property
    def awake(self) -> int:
        """Spheres not asleep (N without a sleep rule)."""
        return self._core.awake

    @property
    def restitution(self) -> Restitution:
        return self._restitution

    @property
    def time(self) -> float:
        return self._core.time

    @property
    def kinetic_energy(self) -> float:
        return self._core.kinetic_energy

    @property
    def potential_energy(self) -> float:
        return self._core.potential_energy

    @property
    def energy(self) -> float:
        return self._core.kinetic_energy + self._core.potential_energy

    @property
    def area(self) -> float:
        return self._box[0] * self._box[1]

    @property
    def volume(self) -> float:
        """The paper's V = Lx Ly (max z + 1/2) for a bed; Lx Ly Lz in bulk."""
        if not self._wall:
            return self.area * self._box[2]
        return self.area * (self._core.max_z + 0.5)

    @property
    def bulk_volume(self) -> float:
        """A volume measure insensitive to the single highest sphere: Lx Ly 2<z>."""
        if not self._wall:
            return self.volume
        return self.area * 2.0 * self._core.mean_z

    @property
    def packing_fraction(self) -> float:
        return self.n * math.pi / 6.0 / self.volume

    @property
    def event_counts(self) -> dict:
        return self._core.counts()

    @property
    def max_overlap(self) -> float:
        """Largest overlap (1 - r for pairs, 1/2 - z for the wall) met at a collision."""
        return self._core.max_overlap

    def reset_virial(self) -> None:
        self._core.reset_virial()

    def pressure(self) -> float:
        """Collision-virial pressure since the last reset_virial(), bulk mode only:
        P = (2 K / 3 + W / (3 t)) / V with W = sum over collisions of r_ij . dp_i."""
        if self._wall:
            raise ValueError("pressure() is defined for the bulk (periodic z) mode only")
        t = self._core.virial_time
        if t <= 0:
            raise ValueError("pressure() needs time to have passed since reset_virial()")
        return (2.0 * self.kinetic_energy / 3.0 + self._core.virial / (3.0 * t)) / self.volume

    def record_events(self, max_records: int) -> None:
        """Keep the first max_records pair and wall events of later advances (for tests)."""
        self._core.record_events(int(max_records))

    def event_log(self) -> tuple[np.ndarray, np.ndarray]:
        """(times, [kind, i, j]) of recorded events; kind 1 = pair, 2 = wall."""
        t, kij = self._core.event_log()
        return t, kij.astype(np.int64)

    def __repr__(self) -> str:
        mode = "bed" if self._wall else "bulk"
        return (f"Simulation(N={self.n}, {mode}, box={self._box}, g={self._gravity}, "
                f"{self._restitution!r}, t={self.time:.6g})")

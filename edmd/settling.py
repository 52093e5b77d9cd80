"""When a tapped packing counts as settled: the rules, and sleeping spheres.

Three rules end the interval after a tap (the scene's ``[settling]`` table picks one):
``Converged`` (the default) runs the plain engine until V and the bulk volume stop
changing; ``FixedInterval`` runs it for the whole interval (the no-shortcut reference);
``Sleeping`` ends the interval once every sphere sleeps (below). Each returns what it saw
(:class:`Settled`), which the runners store per tap. Evidence for the default and the
cost and bias of each: docs/settling.md.

Sleeping spheres (after DynamO's idea):

A sphere falls asleep when, just after touching a static support (the wall or a sleeping
sphere), its speed is below ``speed`` and the static contacts within ``gap`` hold it
against gravity: the wall, or three contact normals whose cone contains the vertical (the
condition for non-negative normal forces to carry the weight of a frictionless sphere).
A sleeper is static (no velocity, no gravity) and an infinite mass for impacts slower than
``wake``; a harder impact wakes it and, recursively, every sleeper resting on a woken
sphere. A moving sphere leaves a static support at no less than ``hop`` (a sphere woken in
contact would otherwise be a resting contact, which event-driven dynamics cannot
represent). A tap wakes the whole bed; the interval ends the moment the last sphere sleeps.
The default values and their measured cost and accuracy: docs/settling.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Default sleep rule: a sleeping sphere's bounce height (speed^2 / 2g ~ 1e-3 a) well below
#: the support gap. Its cost and its bias against the plain dynamics: docs/settling.md.
SLEEP_SPEED = 0.05
WAKE_SPEED = 0.1
SUPPORT_GAP = 0.01
#: The hop is a fixed fraction of the sleep speed: small enough to add no measurable energy,
#: large enough that a woken sphere leaves its support in a few events.
HOP_FRACTION = 0.1
#: The gap must stay below half the bed's neighbour-list skin (edmd.simulation.BED_SKIN):
#: a sleeper sits on its list centre, a moving sphere within skin/2 of its own.
MAX_SUPPORT_GAP = 0.1


@dataclass(frozen=True)
class SleepRule:
    """When a sphere sleeps and wakes (units of a = 1, g = 1: speeds in sqrt(g a))."""

    speed: float = SLEEP_SPEED
    wake: float = WAKE_SPEED
    gap: float = SUPPORT_GAP

    def __post_init__(self):
        for name, value in (("speed", self.speed), ("wake", self.wake), ("gap", self.gap)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"sleep rule {name} must be a finite number, got {value!r}")
        if not self.speed > 0:
            raise ValueError(f"sleep rule speed must be > 0, got {self.speed!r}")
        if self.wake < self.speed:
            raise ValueError(f"sleep rule wake = {self.wake!r} must be >= speed = {self.speed!r}: a sphere "
                             "woken by an impact slower than the sleep speed would fall asleep again at once")
        if not 0 < self.gap <= MAX_SUPPORT_GAP:
            raise ValueError(f"sleep rule gap must be in (0, {MAX_SUPPORT_GAP}] diameters, got {self.gap!r}")

    @property
    def hop(self) -> float:
        return HOP_FRACTION * self.speed

    def core_args(self) -> dict:
        return dict(speed=float(self.speed), wake=float(self.wake), gap=float(self.gap), hop=float(self.hop))


# =========================================================================== settling rules
#: The rest window's sampling step (time units sqrt(a/g)). A settled bed's top bounces ~4e-3 a
#: high under the default law (V's range over 2 time units after the converged rule stops:
#: median 0.28-0.30 a^3 over L^2 = 75 a^2 at N = 250, docs/settling.md), a bounce of ~0.18
#: time units at ~0.09 sqrt(g a), so a sample every 0.01 comes within ~5e-4 a (~0.04 a^3 in V)
#: of a sphere's lowest point; most bounces are smaller and slower, and so missed by less.
REST_STEP = 0.01


@dataclass(frozen=True)
class Settled:
    """What a rule saw after one tap."""

    events: int
    elapsed: float     # time from the tap to the rule's stop
    settled: bool      # False: the interval cap came first
    #: (V, bulk volume, kinetic energy) when the rule measures over a rest window after its
    #: stop (:func:`rest_measure`); None: the bed's state at the stop is the measurement.
    measured: tuple[float, float, float] | None = None


def measurement(sim, seen: Settled) -> tuple[float, float, float]:
    """(V, bulk volume, total kinetic energy) of a tap as the rule measured it: the one place
    the runners read a settled bed's measures."""
    return seen.measured if seen.measured is not None else (sim.volume, sim.bulk_volume, sim.kinetic_energy)


def rest_measure(sim, window: float) -> tuple[tuple[float, float, float], int]:
    """V of the bed at rest over ``window`` after now, sampled every :data:`REST_STEP`: every
    sphere at the lowest height it reaches there (the bottom of its own bounce), V = Lx Ly
    (the highest of those + 1/2); with the bulk volume and the kinetic energy of the sampled
    instant at which the bed's top is lowest; and the events it took.

    Measured on a copy of the bed (``sim.copy()``), so ``sim`` goes on from now unperturbed:
    the run's trajectory is the same with the window as without it, only what it records
    differs. Why: the plain dynamics never stop, and a settled bed's spheres keep bouncing on
    their supports, so V at one instant catches the top sphere somewhere in its bounce (on
    average +0.05 % in V at N = 250), and a longer wait, colder, catches it lower. Why each
    sphere's own lowest point and not the lowest V: a flat top layer has many spheres at
    nearly one height, bouncing out of phase, and the top of the bed is seldom at all their
    bottoms at once (docs/settling.md, "The rest window")."""
    copy = sim.copy()
    area = copy.area
    at_stop = (copy.volume, copy.bulk_volume, copy.kinetic_energy)
    # one event loop read every REST_STEP (Simulation.advance_observed): stopping at each sample
    # would round the copy's state there and rebuild its caches, three times the window's own
    # events in a settled N = 250 bed (docs/settling.md, "The rest window")
    events, lowest, samples = copy.advance_observed(REST_STEP, max(1, int(round(window / REST_STEP))))
    tops = np.concatenate(([at_stop[0]], area * (samples[:, 0] + 0.5)))
    k = int(np.argmin(tops))  # the first lowest top, the stop itself included
    at = at_stop[1:] if k == 0 else (area * 2.0 * float(samples[k - 1, 1]), float(samples[k - 1, 2]))
    return (area * (float(lowest.max()) + 0.5), *at), events


@dataclass(frozen=True)
class FixedInterval:
    """The plain engine for the whole interval: no check, the no-shortcut reference."""

    name = "fixed"
    sleep = None

    def settle(self, sim, cap: float) -> Settled:
        return Settled(sim.advance(cap), cap, True)


@dataclass(frozen=True)
class Converged:
    """The plain engine until the packing has stopped changing (the default definition).

    Settled at the first check (every ``check_every`` after the tap) at which V and the bulk
    volume both differ by less than ``tolerance`` (relative) from their values ``window``
    earlier and the kinetic energy per sphere is below ``kinetic_energy``; at most ``cap``.
    With ``volume_window``, the tap is then measured over that rest window
    (:func:`rest_measure`: every sphere at the bottom of its own bounce), else at the stop.
    """

    check_every: float = 5.0
    window: float = 20.0
    tolerance: float = 1e-3
    kinetic_energy: float = 5e-3
    volume_window: float | None = None
    name = "converged"
    sleep = None

    def __post_init__(self):
        for key in ("check_every", "window", "tolerance", "kinetic_energy", "volume_window"):
            v = getattr(self, key)
            if v is None and key == "volume_window":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not v > 0:
                raise ValueError(f"converged rule {key} must be a finite number > 0, got {v!r}")
        ratio = self.window / self.check_every
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"converged rule window = {self.window!r} must be a whole number of "
                             f"check_every = {self.check_every!r}")

    def check_cap(self, cap: float) -> None:
        if self.window > cap:
            raise ValueError(f"converged rule window = {self.window!r} is longer than the interval cap {cap!r}: "
                             "the rule could never see the packing settle")

    def settled_at(self, checks) -> bool:
        """Whether the last of ``checks`` (one (V, bulk volume, kinetic energy per sphere) per
        ``check_every`` after the tap, oldest first; extra items are ignored) satisfies the rule. The one place the rule
        is decided: the live rule (:meth:`settle`) and the replay of a recorded trajectory
        (edmd.settle_study.tune) both call it."""
        lag = int(round(self.window / self.check_every))
        if len(checks) <= lag or not checks[-1][2] < self.kinetic_energy:
            return False
        (v0, b0), (v1, b1) = checks[-1 - lag][:2], checks[-1][:2]
        return abs(v1 - v0) < self.tolerance * v1 and abs(b1 - b0) < self.tolerance * b1

    def settle(self, sim, cap: float) -> Settled:
        self.check_cap(cap)
        checks: list[tuple[float, float, float]] = []
        events, elapsed = 0, 0.0
        while elapsed < cap:
            dt = min(self.check_every, cap - elapsed)
            events += sim.advance(dt)
            elapsed += dt
            checks.append((sim.volume, sim.bulk_volume, sim.kinetic_energy / sim.n))
            if self.settled_at(checks):
                return self._measured(sim, events, elapsed, True)
        return self._measured(sim, events, elapsed, False)

    def _measured(self, sim, events: int, elapsed: float, settled: bool) -> Settled:
        if self.volume_window is None:
            return Settled(events, elapsed, settled)
        measured, more = rest_measure(sim, self.volume_window)
        return Settled(events + more, elapsed, settled, measured)


@dataclass(frozen=True)
class Sleeping:
    """Sleeping spheres: the interval ends the moment every sphere sleeps (a fast option whose
    bias against the plain dynamics is measured in docs/settling.md)."""

    rule: SleepRule = SleepRule()
    name = "sleep"

    @property
    def sleep(self) -> SleepRule:
        return self.rule

    def settle(self, sim, cap: float) -> Settled:
        if sim.sleep != self.rule:
            raise ValueError(f"the sleep rule needs a Simulation built with sleep={self.rule!r}, "
                             f"got sleep={sim.sleep!r}")
        t0 = sim.time
        events = sim.advance(cap, until_asleep=True)
        return Settled(events, sim.time - t0, sim.awake == 0)

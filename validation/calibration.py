"""Restitution calibration: single collisions in LAMMPS, and bounce heights in both engines.

* :func:`lammps_collision`: one head-on collision, gravity off, on the wall (a sphere
  falling onto z = 0) or between two spheres; measures the restitution e = v_out / v_in,
  the contact duration and the largest overlap.
* :func:`lammps_bounces` / :func:`edmd_bounces`: a sphere dropped from rest under gravity;
  the apex height after each of the first bounces. :func:`bounce_comparison` pairs them
  and gives the bound within which they must agree (see its docstring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import contact as _contact
from .lammps_engine import inputs_dir, lammps_command
from .lammps_runtime import open_lammps
from edmd import Restitution, Simulation  # validation may import edmd

__all__ = [
    "CollisionResult",
    "lammps_collision",
    "BounceResult",
    "lammps_bounces",
    "edmd_bounces",
    "BounceComparison",
    "bounce_comparison",
]


@dataclass(frozen=True)
class CollisionResult:
    geometry: str                 # "wall" | "pair"
    contact_model: str
    stiffness: float
    speed: float                  # relative normal impact speed
    restitution_requested: float
    restitution_measured: float
    contact_time: float           # measured: time with overlap > 0
    contact_time_elastic: float   # closed form, undamped (validation.contact)
    max_overlap: float            # measured
    max_overlap_elastic: float    # closed form, undamped: an upper bound
    timestep: float

    @property
    def relative_error(self) -> float:
        return self.restitution_measured / self.restitution_requested - 1.0


def _setup(lmp, variables: dict) -> None:
    for k, v in variables.items():
        lammps_command(lmp, f"variable {k} string {v}")
    lammps_command(lmp, f"include {inputs_dir()}/collision.in")


def _record(lmp, names: list[str], steps: int) -> np.ndarray:
    """Run ``steps`` steps sampling the equal-style variables ``names`` every step."""
    lammps_command(lmp, f"fix calib_record all vector 1 {' '.join('v_' + n for n in names)}")
    lammps_command(lmp, f"run {steps}")
    mod_style_global, mod_type_vector, mod_type_array = 0, 1, 2
    out = np.empty((steps, len(names)))
    for i in range(steps):
        for j in range(len(names)):
            if len(names) == 1:
                out[i, j] = lmp.extract_fix("calib_record", mod_style_global, mod_type_vector, i)
            else:
                out[i, j] = lmp.extract_fix("calib_record", mod_style_global, mod_type_array, i, j)
    lammps_command(lmp, "unfix calib_record")
    return out


def lammps_collision(geometry: str, *, contact_model: str = "hertz", stiffness: float,
                     restitution: float, speed: float, timestep: float,
                     gap: float = 0.02) -> CollisionResult:
    """One head-on collision at relative normal ``speed``, gravity off.

    The spheres start ``gap`` apart (surface to surface) and are followed until they have
    separated by ``gap`` again; e is the ratio of the outgoing to the incoming normal speed.
    """
    if geometry not in ("wall", "pair"):
        raise ValueError(f"geometry must be 'wall' or 'pair', not {geometry!r}")
    contact = geometry
    t_el = _contact.contact_time(contact_model, stiffness, speed=speed, contact=contact)
    d_el = _contact.max_overlap(contact_model, stiffness, speed=speed, contact=contact)
    lmp = open_lammps()
    try:
        _setup(lmp, {
            "inputs": inputs_dir(), "geometry": geometry, "contact_model": contact_model,
            "stiffness": repr(float(stiffness)), "restitution": repr(float(restitution)),
            "dt": repr(float(timestep)), "gravity": "0", "speed": repr(float(speed)),
            "gap": repr(float(gap)), "height": repr(0.5 + gap),
        })
        if geometry == "wall":
            lammps_command(lmp, "variable calib_overlap equal 0.5-z[1]")
            lammps_command(lmp, "variable calib_vn equal vz[1]")
        else:
            lammps_command(lmp, "variable calib_overlap equal 1.0-(x[2]-x[1])")
            lammps_command(lmp, "variable calib_vn equal vx[2]-vx[1]")
        steps = int(math.ceil((2.0 * gap / speed + 3.0 * t_el) / timestep)) + 10
        rec = _record(lmp, ["calib_overlap", "calib_vn"], steps)
    finally:
        lmp.close()
    overlap, vn = rec[:, 0], rec[:, 1]
    in_contact = overlap > 0
    if not in_contact.any() or in_contact[-1]:
        raise RuntimeError(f"the {geometry} collision did not complete in {steps} steps")
    return CollisionResult(
        geometry=geometry, contact_model=contact_model, stiffness=float(stiffness),
        speed=float(speed), restitution_requested=float(restitution),
        restitution_measured=float(vn[-1] / speed), contact_time=float(in_contact.sum() * timestep),
        contact_time_elastic=t_el, max_overlap=float(overlap.max()), max_overlap_elastic=d_el,
        timestep=float(timestep),
    )


@dataclass(frozen=True)
class BounceResult:
    apex_heights: np.ndarray   # centre height at the apex after bounce 1, 2, ...
    impact_speeds: np.ndarray  # speed at contact for bounce 1, 2, ... (LAMMPS: at z = 1/2)
    max_overlaps: np.ndarray   # per bounce (EDMD: zeros)
    contact_times: np.ndarray  # per bounce (EDMD: zeros)


def lammps_bounces(*, height: float, restitution: float, stiffness: float, timestep: float,
                   bounces: int = 3, contact_model: str = "hertz",
                   gravity: float = 1.0) -> BounceResult:
    """A sphere dropped from rest at centre height ``height`` onto the LAMMPS wall."""
    v0 = math.sqrt(2.0 * gravity * (height - 0.5))
    t_total = v0 / gravity * (1.0 + 2.0 * sum(restitution ** k for k in range(1, bounces + 1)))
    steps = int(math.ceil(t_total / timestep)) + 10
    lmp = open_lammps()
    try:
        _setup(lmp, {
            "inputs": inputs_dir(), "geometry": "wall", "contact_model": contact_model,
            "stiffness": repr(float(stiffness)), "restitution": repr(float(restitution)),
            "dt": repr(float(timestep)), "gravity": repr(float(gravity)), "speed": "0",
            "gap": "0", "height": repr(float(height)),
        })
        lammps_command(lmp, "variable calib_z equal z[1]")
        lammps_command(lmp, "variable calib_vz equal vz[1]")
        rec = _record(lmp, ["calib_z", "calib_vz"], steps)
    finally:
        lmp.close()
    z, vz = rec[:, 0], rec[:, 1]
    contact = z < 0.5
    # contact spells: runs of True
    edges = np.flatnonzero(np.diff(contact.astype(np.int8)))
    starts, ends = edges[0::2] + 1, edges[1::2] + 1
    apexes, speeds, overlaps, times = [], [], [], []
    for k in range(min(bounces, len(ends))):
        s, e = starts[k], ends[k]
        nxt = starts[k + 1] if k + 1 < len(starts) else len(z)
        free = slice(e, nxt)
        if nxt - e < 3:
            break
        # apex of the free flight: the parabola through the exit state (exact under gravity)
        apexes.append(float(z[e] + vz[e] ** 2 / (2.0 * gravity)))
        # impact speed at z = 1/2, from the last free state before contact
        speeds.append(float(math.sqrt(vz[s - 1] ** 2 + 2.0 * gravity * (z[s - 1] - 0.5))))
        overlaps.append(float(0.5 - z[s:e].min()))
        times.append(float((e - s) * timestep))
        del free
    return BounceResult(np.array(apexes), np.array(speeds), np.array(overlaps), np.array(times))


def edmd_bounces(*, height: float, restitution: float, bounces: int = 3,
                 gravity: float = 1.0) -> BounceResult:
    """The same drop in the EDMD engine (constant restitution law, hard wall at z = 1/2).

    The engine is advanced to each apex time t_k (known in closed form for a hard sphere)
    and its height read there; the heights are the engine's, not the formula's.
    """

    sim = Simulation(np.array([[1.0, 1.0, float(height)]]), np.zeros((1, 3)),
                     box=(2.0, 2.0, None), wall=True, gravity=float(gravity),
                     restitution=Restitution(law="constant", e=float(restitution)))
    v = math.sqrt(2.0 * gravity * (height - 0.5))
    t_next, now = v / gravity, 0.0  # time of the first impact
    apexes, speeds = [], []
    for _ in range(bounces):
        speeds.append(v)
        v *= restitution
        t_apex = t_next + v / gravity
        sim.advance(t_apex - now)
        now = t_apex
        apexes.append(float(np.asarray(sim.positions)[0, 2]))
        t_next = t_apex + v / gravity
    zeros = np.zeros(bounces)
    return BounceResult(np.array(apexes), np.array(speeds), zeros, zeros.copy())


@dataclass(frozen=True)
class BounceComparison:
    lammps: BounceResult
    edmd: BounceResult
    difference: np.ndarray  # LAMMPS apex - EDMD apex, per bounce
    bound: np.ndarray       # the overlap correction, per bounce

    @property
    def within_bound(self) -> bool:
        return bool(np.all(np.abs(self.difference) <= self.bound))


def bounce_comparison(lammps: BounceResult, edmd: BounceResult, *, restitution: float) -> BounceComparison:
    """Pair the apex heights of the two engines and bound their difference.

    A soft contact differs from the hard one in two ways, both set by the overlap: the
    centre dips delta_j below 1/2, and gravity acts during the contact time t_j, changing
    the exit speed by at most g t_j and so the apex by at most v_j t_j (v_j the impact
    speed). The bound on bounce k accumulates these over the bounces so far, each earlier
    one carried forward by the restitution of the later bounces:

        |h_k^LAMMPS - h_k^EDMD| <= sum_{j<=k} e^(2(k-j)) (delta_j + v_j t_j).

    With t_j ~ 3 delta_j / v_j (Hertz), this is about four times the overlap per bounce.
    """
    n = min(len(lammps.apex_heights), len(edmd.apex_heights))
    per = lammps.max_overlaps[:n] + lammps.impact_speeds[:n] * lammps.contact_times[:n]
    bound = np.array([sum(restitution ** (2 * (k - j)) * per[j] for j in range(k + 1))
                      for k in range(n)])
    diff = lammps.apex_heights[:n] - edmd.apex_heights[:n]
    return BounceComparison(lammps, edmd, diff, bound)

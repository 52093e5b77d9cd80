"""Restitution calibration: single collisions in LAMMPS, and bounce heights in both engines.

* :func:`lammps_collision`: one head-on collision, gravity off, on the wall (a sphere
  falling onto z = 0) or between two spheres; measures the restitution e = v_out / v_in,
  the contact duration and the largest overlap.
* :func:`lammps_bounces` / :func:`edmd_bounces`: a sphere dropped from rest under gravity;
  the apex height after each of the first bounces. :func:`bounce_comparison` pairs them
  and gives the bound within which they must agree (see its docstring).
* :func:`lammps_chain` / :func:`edmd_chain`: k touching spheres in a line struck at one end,
  gravity off: where a calibrated binary law stops describing the DEM contact (several
  contacts at once; docs/lammps.md, "Soft towards hard").
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import contact as _contact
from .lammps_engine import damping_variables, inputs_dir, lammps_command
from .lammps_runtime import open_lammps
from .lammps_scene import lammps_setup
from edmd import Restitution, Simulation  # validation may import edmd
from edmd.schema import dump_toml

__all__ = [
    "CollisionResult",
    "lammps_collision",
    "BounceResult",
    "lammps_bounces",
    "edmd_bounces",
    "BounceComparison",
    "bounce_comparison",
    "lammps_chain",
    "edmd_chain",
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
                     gap: float = 0.02, damping: str = "coeff_restitution",
                     damping_coefficient: float | None = None,
                     wall_damping_coefficient: float | None = None) -> CollisionResult:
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
            "gap": repr(float(gap)), "height": repr(0.5 + gap), "damping": damping,
            "normal_damping": repr(float(damping_coefficient if damping == "viscoelastic" else restitution)),
            "wall_damping": repr(float(restitution if damping != "viscoelastic" else
                                       wall_damping_coefficient if wall_damping_coefficient is not None
                                       else damping_coefficient)),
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


def _check_chain(k: int, speed: float) -> None:
    if k < 2:
        raise ValueError(f"a chain needs k >= 2 spheres, got {k}")
    if not speed > 0:
        raise ValueError(f"the impact speed must be > 0, got {speed!r}")


def lammps_chain(params, k: int, speed: float) -> np.ndarray:
    """Final x velocities, in line order, of ``k`` spheres whose centres start 1 apart (touching,
    no overlap) after the first moves onto the others at ``speed``; gravity off.
    ``params``: a :class:`validation.lammps_scene.LammpsParams` (its contact and timestep).

    Hertz contacts with no preload have no length scale but the overlap, so with the viscoelastic
    coefficient scaled as ``t_c^(-3/2)`` (``damping_contact_time``) and ``dt / t_c`` fixed, the
    outcome is the same at every contact time, to rounding."""
    _check_chain(k, speed)
    lmp = open_lammps()
    try:
        def cmd(c):
            lammps_command(lmp, c, params=params)
        for name, v in {"contact_model": params.contact_model, "stiffness": repr(float(params.stiffness)),
                        "restitution": "1.0", **damping_variables(params, 1.0)}.items():
            cmd(f"variable {name} string {v}")
        for c in ("units lj", "atom_style sphere", "atom_modify map array", "dimension 3",
                  "boundary f p p", "comm_modify vel yes",
                  f"region box block -20 {k + 40} 0 2 0 2 units box", "create_box 1 box"):
            cmd(c)
        for i in range(k):
            cmd(f"create_atoms 1 single {float(i)!r} 1.0 1.0 units box")
        for c in ("set group all diameter 1.0", "set group all mass 1.0",
                  f"include {inputs_dir()}/contact.in", "group first id 1",
                  f"velocity first set {float(speed)!r} 0 0 units box", "fix integrate all nve",
                  "neighbor 0.3 bin", "neigh_modify delay 0 every 1 check yes",
                  f"timestep {params.timestep!r}", "thermo 0"):
            cmd(c)
        chunk = max(10, round(params.contact_time_at(speed, "pair") / params.timestep))
        for _ in range(10000):
            cmd(f"run {chunk} post no")
            order = np.argsort(np.array(lmp.numpy.extract_atom("id")[:k]))
            x = np.array(lmp.numpy.extract_atom("x")[:k, 0])[order]
            v = np.array(lmp.numpy.extract_atom("v")[:k, 0])[order]
            # over once no two neighbours touch and none approaches the next
            if np.all(np.diff(x) > 1.0) and np.all(np.diff(v) >= 0.0):
                return v
        raise RuntimeError(f"the chain of {k} struck at {speed} did not separate in {10000 * chunk} steps")
    finally:
        lmp.close()


def edmd_chain(law: Restitution, k: int, speed: float) -> np.ndarray:
    """:func:`lammps_chain` in the EDMD engine: the same line under ``law``, resolved as the
    sequence of binary collisions an event-driven engine makes of it."""
    _check_chain(k, speed)
    pos = np.zeros((k, 3))
    pos[:, 0] = np.arange(k, dtype=float) + 1.0
    pos[:, 1:] = 1.0
    vel = np.zeros((k, 3))
    vel[0, 0] = speed
    length = 8.0 * k + 40.0
    sim = Simulation(pos, vel, (length, 2.0, 2.0), wall=False, gravity=0.0, restitution=law, all_pairs=True)
    # no law adds speed, so no sphere is faster than ``speed``: within this time every pair that
    # meets has met, and none has come round the periodic box onto another
    sim.advance(0.9 * (length / 2.0 - k) / speed)
    order = np.argsort(sim.positions[:, 0])
    return sim.velocities[order, 0].copy()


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


# =========================================================================== e(u) curves
#: Impact speeds of a calibration (sqrt(g a)): from a settling bed's rattle to the fastest
#: relative speed a tap produces (two spheres launched at A sqrt(g a) towards each other).
def calibration_speeds(amplitude_max: float, points: int = 13, slowest: float = 0.01) -> np.ndarray:
    return np.geomspace(slowest, max(2.0 * float(amplitude_max), 10.0 * slowest), points)


def check_elastic_below(elastic_below: float, speeds) -> None:
    """``--elastic-below U`` must be a positive speed below at least two of ``speeds``."""
    speeds = np.asarray(speeds, dtype=np.float64)
    if not (math.isfinite(elastic_below) and elastic_below > 0 and (speeds > elastic_below).sum() >= 2):
        raise ValueError(f"--elastic-below {elastic_below!r}: must be a positive speed below at least two of the "
                         f"measured speeds ({speeds[0]:g} to {speeds[-1]:g})")


@dataclass(frozen=True)
class RestitutionCurve:
    """e(u) of one DEM contact, measured by single head-on collisions (gravity off)."""

    contact_model: str
    stiffness: float
    restitution_requested: float   # coeff_restitution's e (viscoelastic: the scene's nominal e, unused)
    timestep: float
    speeds: np.ndarray         # impact speeds u
    pair: np.ndarray           # e(u), two spheres
    wall: np.ndarray           # e(u), a sphere on the wall
    pair_err: np.ndarray       # the timestep's share of the error: the larger of |e(dt) - e(dt/2)| and
    wall_err: np.ndarray       # |e(dt) - e(dt, grid shifted by half a step)| (the step grid's phase)
    contact_times: np.ndarray  # pair, measured
    max_overlaps: np.ndarray   # pair, measured
    damping: str = "coeff_restitution"
    damping_coefficient: float | None = None
    wall_damping_coefficient: float | None = None
    pair_phase: np.ndarray | None = None   # e(dt) with the contact's start half a step later on the grid
    wall_phase: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}

    def table(self, elastic_below: float | None = None) -> dict:
        """The scene's ``[restitution]`` table of the pair e(u) (the EDMD engine has one law for
        pairs and the wall; the wall's curve is reported beside it). With ``elastic_below`` = U:
        e = 1 at U (and, the table being constant beyond its ends, below it), then the measured
        points above U."""
        e = np.minimum(self.pair, 1.0)
        u = self.speeds
        if elastic_below is not None:
            check_elastic_below(elastic_below, u)
            above = u > elastic_below
            u, e = np.concatenate([[elastic_below], u[above]]), np.concatenate([[1.0], e[above]])
        return {"law": "table", "u": [float(x) for x in u], "e": [float(x) for x in e]}


def restitution_curve(params, restitution: float, speeds) -> RestitutionCurve:
    """Measure e(u) for ``params`` (a :class:`validation.lammps_scene.LammpsParams`) at each
    speed, for pairs and the wall, at the leg's timestep, at half of it, and at the leg's
    timestep with the gap lengthened by half a step's flight (u dt / 2), which moves the step
    grid's phase against the contact by half a step: a short fast contact's e depends on that
    phase by more than halving dt shows (up to 7e-3 at u = 8, t_c = 1e-2, dt = t_c / 20), and a
    bed's collisions meet the grid at every phase, so the error is the larger of the two."""
    speeds = np.asarray(speeds, dtype=np.float64)
    if speeds.ndim != 1 or speeds.size < 2 or not np.all(np.diff(speeds) > 0) or speeds[0] <= 0:
        raise ValueError(f"calibration speeds must be >= 2 increasing positive values, got {speeds.tolist()}")
    dt = params.timestep
    out = {k: [] for k in ("pair", "wall", "pair_err", "wall_err", "pair_phase", "wall_phase", "tc", "ov")}
    for u in speeds:
        for geom in ("pair", "wall"):
            # the gap scales with the speed so that a slow collision does not spend its steps in flight
            gap = float(min(0.02, 2.0 * u * params.contact_time_at(u, geom)))
            kw = dict(contact_model=params.contact_model, stiffness=params.stiffness,
                      restitution=restitution, speed=float(u), gap=gap, damping=params.damping,
                      damping_coefficient=params.damping_coefficient,
                      wall_damping_coefficient=params.wall_damping_coefficient)
            full = lammps_collision(geom, timestep=dt, **kw)
            half = lammps_collision(geom, timestep=dt / 2.0, **kw)
            shifted = lammps_collision(geom, timestep=dt, **{**kw, "gap": gap + 0.5 * float(u) * dt})
            e = full.restitution_measured
            out[geom].append(e)
            out[geom + "_phase"].append(shifted.restitution_measured)
            out[geom + "_err"].append(max(abs(e - half.restitution_measured), abs(e - shifted.restitution_measured)))
            if geom == "pair":
                out["tc"].append(full.contact_time)
                out["ov"].append(full.max_overlap)
    a = {k: np.asarray(v) for k, v in out.items()}
    return RestitutionCurve(params.contact_model, float(params.stiffness), float(restitution), float(dt), speeds,
                            a["pair"], a["wall"], a["pair_err"], a["wall_err"], a["tc"], a["ov"],
                            params.damping, params.damping_coefficient, params.wall_damping_coefficient,
                            a["pair_phase"], a["wall_phase"])


def plot_restitution_curve(curve: RestitutionCurve, path, *, edmd_law: Restitution | None = None,
                           table: Restitution | None = None, table_label: str = "law.toml (EDMD)") -> None:
    import matplotlib  # optional heavy import: only the figure needs it
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    u = curve.speeds
    ax.errorbar(u, curve.pair, yerr=curve.pair_err, fmt="o-", ms=4, capsize=2, label="DEM pair")
    ax.errorbar(u, curve.wall, yerr=curve.wall_err, fmt="s--", ms=4, capsize=2, label="DEM wall")
    if edmd_law is not None:
        uu = np.geomspace(u[0], u[-1], 200)
        ax.plot(uu, [edmd_law.coefficient(x) for x in uu], color="black", lw=1,
                label=f"the scene's EDMD law ({edmd_law.law})")
    if table is not None:
        uu = np.geomspace(u[0], u[-1], 200)
        ax.plot(uu, [table.coefficient(x) for x in uu], color="tab:red", lw=1.2, ls=":", label=table_label)
    ax.set_xscale("log")
    ax.set_xlabel(r"impact speed u  [$\sqrt{g a}$]")
    ax.set_ylabel("restitution e(u)  [1]")
    damping = (f"viscoelastic, eta_n0 = {curve.damping_coefficient:.4g}, wall {curve.wall_damping_coefficient:.4g}"
               if curve.damping == "viscoelastic"
               else f"coeff_restitution, requested e = {curve.restitution_requested:g}")
    ax.set_title(f"{curve.contact_model} ({damping}), dt = {curve.timestep:.2g} " + r"$\sqrt{a/g}$", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def calibrate(scene, outdir, *, speeds=None, elastic_below: float | None = None) -> dict:
    """The scene's DEM contact (``[lammps]``) measured into an e(u) table: ``outdir/law.toml``
    (a ``[restitution]`` table the EDMD engine runs), ``calibration.json`` and ``calibration.png``.
    ``elastic_below``: see :meth:`RestitutionCurve.table` (checked before any collision runs)."""
    setup = lammps_setup(scene)
    speeds = calibration_speeds(max(setup.amplitudes)) if speeds is None else np.asarray(speeds, dtype=np.float64)
    if elastic_below is not None:
        check_elastic_below(elastic_below, speeds)
    curve = restitution_curve(setup.params, setup.restitution, speeds)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    table = curve.table(elastic_below)
    (out / "law.toml").write_text(
        f"# e(u) of {scene.source}'s [lammps] contact ({curve.contact_model}, damping {curve.damping}"
        + (f" eta_n0 = {curve.damping_coefficient:.6g}, wall {curve.wall_damping_coefficient:.6g}"
           if curve.damping == "viscoelastic"
           else f", requested e = {curve.restitution_requested:g}")
        + f", dt = {curve.timestep:.3g}), measured by head-on pair collisions\n"
        "# (tapsuite calibrate lammps; the wall's e(u) and each value's timestep error, step and phase: "
        "calibration.json)\n"
        + (f"# e = 1 at and below u = {elastic_below:g} (--elastic-below): the closest law an event-driven bed "
           "runs to rest\n" if elastic_below is not None else "")
        + dump_toml({"restitution": table}))
    low = float(table["e"][0])
    edmd_note = ("" if low >= 1.0 - 1e-3 else
                 f"e = {low:.3g} at the slowest speed, and the table keeps it below: a law with e < 1 as u -> 0 "
                 "makes an event-driven bed collapse inelastically (infinitely many collisions in finite time, "
                 "docs/engine.md), so the EDMD engine can run this table only over a tap, not to a settled bed; "
                 "the closest law both engines can run must reach e = 1 at low speed (--elastic-below)")
    doc = {"scene": str(scene.source), "curve": curve.to_dict(), "restitution_table": table, "edmd_note": edmd_note,
           "elastic_below": elastic_below,
           "wall_minus_pair_max": float(np.max(np.abs(curve.wall - curve.pair))),
           "timestep_error_max": float(max(curve.pair_err.max(), curve.wall_err.max()))}
    (out / "calibration.json").write_text(json.dumps(doc, indent=1) + "\n")
    plot_restitution_curve(curve, out / "calibration.png", edmd_law=scene.make_restitution(),
                           table=Restitution.from_mapping(table),
                           table_label="law.toml (EDMD)" + (f", e = 1 below u = {elastic_below:g}"
                                                            if elastic_below is not None else ""))
    return doc

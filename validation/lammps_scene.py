"""The scene's ``[lammps]`` table: validated once, here, into :class:`LammpsParams`.

Keys (all optional except one of ``contact_time`` / ``stiffness``)::

    [lammps]
    contact_model = "hertz"        # "hertz" (default) | "hooke"
    contact_time = 3e-3            # elastic sphere-sphere contact time, sqrt(a/g) ...
    reference_speed = 1.0          # ... at this impact speed, sqrt(g a) (Hertz only)
    # stiffness = 2.5e7            # or the LAMMPS k of pair_coeff directly (exactly one)
    timestep_fraction = 0.05       # dt = contact_time * timestep_fraction
    max_overlap_fraction = 0.05    # a run whose overlap exceeds this * diameter stops
    overlap_check_every = 2        # steps between overlap checks (guard and record); default:
                                   # the steps of a quarter of the fastest impact's contact time
    settle = "interval"            # "interval": run the whole tap interval (as EDMD does)
                                   # "kinetic_energy": end it once KE per sphere < threshold
    settle_kinetic_energy = 1e-8   # threshold per sphere, m g a (settle = "kinetic_energy")
    settle_check_interval = 0.5    # time between settle checks, sqrt(a/g)
    restitution = 0.8              # constant e LAMMPS uses when [restitution] is not constant
    integrator = "nve"             # "nve" (default) | "nve/sphere"; identical when frictionless
    neighbor_skin = 0.3            # neighbour-list skin, a

The table is declared once, below (:data:`LAMMPS_TABLE`, an :class:`edmd.schema.Table`),
and registered with the scene schema when this module is imported (the
``tapsuite.scene_tables`` entry point imports it before the first scene loads): a scene's
``[lammps]`` table is validated when the scene loads, in the scene's one message style
(``<file>: [lammps] key = value: why``), and docs/scenes.md's table of keys lists its keys.
Errors are :class:`LammpsSceneError`, a :class:`edmd.scene.SceneError`. The timestep guard
(:func:`check_timestep`) raises :class:`TimestepGuardError` saying which key to change and to what.

The LIGGGHTS leg's ``[liggghts]`` table (:mod:`validation.liggghts_scene`) shares the contact
keys declared here and goes through the same reading (:func:`params_from_table`) and setup
(:func:`soft_sphere_setup`); :attr:`LammpsParams.table` names the table in every message.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from dataclasses import replace as _replace

from edmd.schema import Key, SceneError, Table, TableContext, register_table, show

from . import contact as _contact

__all__ = [
    "LammpsSceneError",
    "TimestepGuardError",
    "LammpsParams",
    "validate_lammps_table",
    "params_from_table",
    "resolve_restitution",
    "check_timestep",
    "TIMESTEP_GUARD_DIVISOR",
    "LammpsSetup",
    "lammps_setup",
    "soft_sphere_setup",
    "LAMMPS_TABLE",
]

#: The guard: dt <= t_c(v_max) / TIMESTEP_GUARD_DIVISOR.
TIMESTEP_GUARD_DIVISOR = 10.0
#: The code whose parameters a soft-sphere table holds, for messages; and why it has one e.
_CODE = {"lammps": "LAMMPS", "liggghts": "LIGGGHTS"}
_ONE_E = {"lammps": "LAMMPS's coeff_restitution damping gives one constant e",
          "liggghts": "LIGGGHTS' coefficientRestitution gives one constant e"}

class LammpsSceneError(SceneError):
    """A malformed ``[lammps]`` table (or a restitution LAMMPS cannot honour)."""


class TimestepGuardError(LammpsSceneError):
    """The timestep is too long for the fastest impact the scene can produce."""


@dataclass(frozen=True)
class LammpsParams:
    """Validated soft-sphere parameters; see the module docstring for the meaning of each."""

    contact_model: str
    stiffness: float
    contact_time: float
    reference_speed: float
    timestep_fraction: float
    max_overlap_fraction: float = 0.05
    #: None: a scene's setup derives it (:func:`default_overlap_check_every`); bare params
    #: (no scene) check every step (:attr:`overlap_steps`)
    overlap_check_every: int | None = None
    settle: str = "interval"
    settle_kinetic_energy: float = 1e-8
    settle_check_interval: float = 0.5
    restitution: float | None = None
    damping: str = "coeff_restitution"
    damping_coefficient: float | None = None
    #: the wall's eta_n0 (viscoelastic): the pair's x 2^(-4/5) unless the table gives it
    wall_damping_coefficient: float | None = None
    integrator: str = "nve"
    neighbor_skin: float = 0.3
    source: str = "<table>"
    #: the scene table they were read from (messages name it): "lammps", or "liggghts"
    table: str = "lammps"

    @property
    def timestep(self) -> float:
        """dt = contact_time * timestep_fraction, sqrt(a/g)."""
        return self.contact_time * self.timestep_fraction

    @property
    def overlap_steps(self) -> int:
        """Steps between overlap checks: the table's (or its setup's) value, else every step."""
        return 1 if self.overlap_check_every is None else int(self.overlap_check_every)

    def contact_time_at(self, speed: float, contact: str = "pair") -> float:
        """Elastic contact time of ``contact`` at impact ``speed`` for this stiffness."""
        return _contact.contact_time(self.contact_model, self.stiffness, speed=speed, contact=contact)

    def max_overlap_at(self, speed: float) -> float:
        """Largest elastic overlap (pair or wall, whichever is larger) at impact ``speed``."""
        return max(_contact.max_overlap(self.contact_model, self.stiffness, speed=speed, contact=c)
                   for c in ("pair", "wall"))

    def to_dict(self) -> dict:
        d = asdict(self)
        del d["table"]  # the store's metadata names its scene table itself
        d["timestep"] = self.timestep
        return d


def _check_lammps(v: dict, ctx: TableContext) -> None:
    """The keys that depend on each other (the scene loader runs this too)."""
    if v.get("damping") == "viscoelastic":
        if v.get("contact_model") != "hertz":
            raise ctx.error("damping = \"viscoelastic\" is a Hertz damping: needs contact_model = \"hertz\"")
        if v.get("damping_coefficient") is None:
            raise ctx.error("damping = \"viscoelastic\" needs damping_coefficient (LAMMPS's eta_n0)")
    has_tc, has_k = v["contact_time"] is not None, v["stiffness"] is not None
    if has_tc == has_k:
        raise ctx.error("must give exactly one of contact_time and stiffness "
                        f"({'both' if has_tc else 'neither'} given)")


#: The [lammps] table, declared once: parsing, defaults, the docs' keys (edmd.schema).
LAMMPS_TABLE = register_table(Table("lammps", required=False, engine="lammps", read_by=("liggghts",),
                                    canonical="given",
                                    error=LammpsSceneError, check=_check_lammps, keys=(
    Key("contact_model", "choice", "hertz", choices=("hertz", "hooke"), doc="the soft-sphere contact law"),
    Key("contact_time", "float", None, gt=0.0, default_doc="one of these two",
        doc="elastic sphere-sphere contact time, sqrt(a/g), at `reference_speed` (exactly one of "
            "`contact_time`, `stiffness`)"),
    Key("stiffness", "float", None, gt=0.0, default_doc="one of these two",
        doc="or the LAMMPS k of `pair_coeff` directly"),
    Key("reference_speed", "float", 1.0, gt=0.0, when=("contact_model", "hertz"),
        doc="impact speed, sqrt(g a), at which `contact_time` holds (a Hertz contact time falls as v^(-1/5))"),
    Key("timestep_fraction", "float", 0.05, gt=0.0, le=1.0, doc="dt = contact_time * timestep_fraction"),
    Key("max_overlap_fraction", "float", 0.05, gt=0.0, lt=0.5,
        doc="a run whose overlap exceeds this * diameter stops"),
    Key("overlap_check_every", "int", None, ge=1,
        default_doc="the steps of a quarter of the contact time at the fastest impact (2 at A = 8, dt = t_c / 20)",
        doc="steps between overlap checks (guard and record); at the default every contact's peak is "
            "seen at >= cos(pi/8) = 92 % of its height; the trajectory is the same at any value"),
    Key("settle", "choice", "interval", choices=("interval", "kinetic_energy"),
        default_doc="`\"interval\"`, or `\"kinetic_energy\"` under a settling rule",
        doc="`\"interval\"`: run the whole tap interval; `\"kinetic_energy\"`: end it once the kinetic energy "
            "per sphere < `settle_kinetic_energy` (the default when `settling.rule` is not `\"fixed\"`)"),
    Key("settle_kinetic_energy", "float", 1e-8, gt=0.0, when=("settle", "kinetic_energy"),
        doc="threshold per sphere, m g a"),
    Key("settle_check_interval", "float", 0.5, gt=0.0, when=("settle", "kinetic_energy"),
        default_doc="`0.5` (interval / 50 when `settle` is not given)",
        doc="time between settle checks, sqrt(a/g)"),
    Key("restitution", "float", None, gt=0.0, le=1.0, default_doc="`[restitution] e`",
        doc="the constant e LAMMPS uses when `[restitution]` is not constant"),
    Key("integrator", "choice", "nve", choices=("nve", "nve/sphere"), doc="identical when frictionless"),
    Key("neighbor_skin", "float", 0.3, gt=0.0, le=1.0, doc="neighbour-list skin, a"),
    Key("damping", "choice", "coeff_restitution", choices=("coeff_restitution", "viscoelastic"),
        doc="normal damping: `\"coeff_restitution\"`, one e at every speed; `\"viscoelastic\"` (Hertz), "
            "e -> 1 as u -> 0 (Brilliantov et al.), set by `damping_coefficient`; measure its e(u) with "
            "`tapsuite calibrate lammps`"),
    Key("damping_coefficient", "float", None, gt=0.0, when=("damping", "viscoelastic"),
        default_doc="required with `damping = \"viscoelastic\"`",
        doc="LAMMPS's eta_n0 (eta_n = eta_n0 a m_eff, a the contact radius), 1/(time distance), "
            "at `damping_contact_time`"),
    Key("damping_contact_time", "float", None, gt=0.0, when=("damping", "viscoelastic"),
        default_doc="`contact_time`",
        doc="the contact time at which `damping_coefficient` holds; at another `contact_time` it is scaled "
            "by (damping_contact_time / contact_time)^(3/2), which keeps e(u) (a viscoelastic Hertz e "
            "depends on eta_n0 k^(-3/5) u^(1/5) only): one law along a contact-time series"),
    Key("wall_damping_coefficient", "float", None, gt=0.0, when=("damping", "viscoelastic"),
        default_doc="`damping_coefficient` x 2^(-4/5)",
        doc="the wall's eta_n0 (scaled with `damping_coefficient`); the default gives the wall the pairs' "
            "e(u) at every speed (e depends on eta_n0 R_eff^(1/5) m_eff^(3/5), and a sphere on the wall has "
            "twice a pair's R_eff and m_eff)"),
)))

#: Overlap samples per contact by default: a contact's overlap peaks once, so samples a
#: quarter of the shortest contact apart (the fastest impact's, t_c(v_max)) see the peak of a
#: half-sine pulse at >= cos(pi / 8) = 0.92 of its height, at about half the cost of checking
#: every step (the check cost 59 % of a LAMMPS step at N = 250, docs/lammps.md "Overlap").
OVERLAP_SAMPLES_PER_CONTACT = 4


def default_overlap_check_every(params: "LammpsParams", impact_speed_max: float) -> int:
    """Steps between overlap checks when the table does not say: those of a quarter of the
    contact time at the fastest impact, at least 1."""
    t_fast = params.contact_time_at(max(impact_speed_max, 1e-12))
    return max(1, math.floor(t_fast / (OVERLAP_SAMPLES_PER_CONTACT * params.timestep) + 1e-9))


#: eta_wall / eta_pair that gives a sphere on the wall the pair's viscoelastic e(u): e depends
#: on eta R_eff^(1/5) m_eff^(3/5) only, and the wall has R_eff = R, m_eff = m (a pair R/2, m/2).
WALL_DAMPING_RATIO = 2.0 ** -0.8


def validate_lammps_table(table: Mapping | None, *, source: str = "<scene>") -> LammpsParams:
    """Validate a scene's raw ``[lammps]`` table into :class:`LammpsParams`.

    ``source`` names the scene file in every error message.
    """
    if table is None:
        raise LammpsSceneError(
            f"{source}: no [lammps] table; the soft-sphere leg needs at least "
            f"[lammps] contact_time (or [lammps] stiffness)")
    return params_from_table(LAMMPS_TABLE, table, source=source)


def params_from_table(decl: Table, table: Mapping, *, source: str = "<scene>") -> LammpsParams:
    """A soft-sphere table's raw mapping (``decl``: ``[lammps]`` or a table that shares its
    contact keys, ``[liggghts]``) validated into :class:`LammpsParams`; errors name ``decl``."""
    if isinstance(table, Mapping) and not isinstance(table, dict):
        table = dict(table)
    v = decl.read(table, source)
    _check_lammps(v, TableContext(decl, {decl.name: v}, source))
    model, vref = v["contact_model"], v["reference_speed"]
    if v["contact_time"] is not None:
        t_c = v["contact_time"]
        k = _contact.stiffness_from_contact_time(model, t_c, speed=vref)
    else:
        k = v["stiffness"]
        t_c = _contact.contact_time(model, k, speed=vref)
    eta = eta_wall = None
    if v.get("damping") == "viscoelastic":
        # eta k^(-3/5) fixed keeps e(u), and k ~ t_c^(-5/2) at one reference speed
        scale = (v["damping_contact_time"] / t_c) ** 1.5 if v.get("damping_contact_time") else 1.0
        eta = v["damping_coefficient"] * scale
        given = v.get("wall_damping_coefficient")
        eta_wall = given * scale if given is not None else eta * WALL_DAMPING_RATIO
    return LammpsParams(
        contact_model=model, stiffness=k, contact_time=t_c, reference_speed=vref,
        timestep_fraction=v["timestep_fraction"], max_overlap_fraction=v["max_overlap_fraction"],
        overlap_check_every=v["overlap_check_every"], settle=v["settle"],
        settle_kinetic_energy=v["settle_kinetic_energy"], settle_check_interval=v["settle_check_interval"],
        restitution=v["restitution"], integrator=v.get("integrator", "nve"),
        neighbor_skin=v["neighbor_skin"], source=source, table=decl.name,
        damping=v.get("damping", "coeff_restitution"), damping_coefficient=eta,
        wall_damping_coefficient=eta_wall,
    )


def resolve_restitution(restitution_table: Mapping | None, params: LammpsParams) -> float:
    """The constant normal restitution e LAMMPS uses, honest about the scene's law.

    LAMMPS's ``damping coeff_restitution`` gives one velocity-independent e. A scene with
    ``law = "constant"`` maps exactly (``[lammps].restitution``, if given, must agree). Any
    other law has no LAMMPS counterpart: the scene must state the constant e to use as
    ``[lammps].restitution``, and comparisons then test the protocol, not the law.
    """
    src, t = params.source, params.table
    code = _CODE.get(t, t)
    if params.damping == "viscoelastic":
        # e(u) follows from eta_n0 and k (tapsuite calibrate measures it): no constant e is used
        return float(params.restitution) if params.restitution is not None else math.nan
    law = None if restitution_table is None else restitution_table.get("law")
    if law == "constant":
        e = restitution_table.get("e")
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not 0.0 < e <= 1.0:
            raise LammpsSceneError(f"{src}: [restitution] e = {show(e)}: must be a number in (0, 1]")
        if params.restitution is not None and not math.isclose(params.restitution, e, rel_tol=1e-12):
            raise LammpsSceneError(
                f"{src}: [{t}] restitution = {show(params.restitution)}: contradicts "
                f"[restitution] e = {show(e)} of the constant law; drop [{t}] restitution")
        return float(e)
    if params.restitution is None:
        raise LammpsSceneError(
            f"{src}: [restitution] law = {show(law)}: has no {code} counterpart ({_ONE_E[t]}); "
            f"state the constant e {code} "
            f"should use as [{t}] restitution, or use law = \"constant\"")
    return float(params.restitution)


def check_timestep(params: LammpsParams, *, amplitude_max: float, layer_height: float,
                   gravity: float = 1.0) -> float:
    """Raise :class:`TimestepGuardError` unless dt <= t_c(v_max) / 10; returns v_max.

    v_max (:func:`validation.contact.impact_speed_bound`) is the fastest impact the scene's
    largest tap amplitude can produce; t_c(v_max) is the sphere-sphere contact time there
    (the shorter of the two contacts; for Hertz it falls as v^(-1/5)).
    """
    v_max = _contact.impact_speed_bound(amplitude_max, layer_height=layer_height, gravity=gravity)
    t_fast = params.contact_time_at(max(v_max, 1e-12))
    limit = t_fast / TIMESTEP_GUARD_DIVISOR
    dt = params.timestep
    if dt > limit * (1.0 + 1e-12):
        need = limit / params.contact_time
        digits = 2 - math.floor(math.log10(need))  # three significant figures, rounded down
        need = math.floor(need * 10 ** digits) / 10 ** digits
        raise TimestepGuardError(
            f"{params.source}: [{params.table}] timestep_fraction = {params.timestep_fraction:g}: gives "
            f"dt = {dt:.4g}, above the guard t_c(v_max)/{TIMESTEP_GUARD_DIVISOR:g} = {limit:.4g}: "
            f"at the fastest impact the scene can produce (v_max = {v_max:.3g} sqrt(g a), "
            f"A_max = {amplitude_max:g}) the {params.contact_model} contact lasts only "
            f"{t_fast:.4g}. Set [{params.table}] timestep_fraction <= {need:.3g} (changing contact_time alone does "
            f"not help: dt and t_c(v_max) scale together)")
    return v_max


@dataclass(frozen=True)
class LammpsSetup:
    """Everything the LAMMPS leg takes from one scene, validated and guarded."""

    params: LammpsParams
    restitution: float        # the constant e LAMMPS uses
    amplitudes: tuple[float, ...]
    taps: int
    interval: float
    layer_height: float
    gravity: float
    impact_speed_max: float   # v_max of the timestep guard

    def to_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "params"}
        d["amplitudes"] = list(self.amplitudes)
        d.update(self.params.to_dict())
        return d


def lammps_setup(scene) -> LammpsSetup:
    """Validate ``scene`` (an :class:`edmd.scene.Scene`) for the LAMMPS leg.

    Reads ``scene.lammps`` (:func:`validate_lammps_table`), ``scene.restitution``
    (:func:`resolve_restitution`) and ``scene.tapping``; with ``[settling] rule = "sleep"``
    or ``"converged"`` (the default) and no ``[lammps].settle``, LAMMPS also measures settled beds
    (``settle = "kinetic_energy"``: at rest below ``settle_kinetic_energy``, at most the
    interval). Applies the timestep guard at the largest amplitude.
    """
    source = getattr(scene, "source", "<scene>")
    table = scene.lammps
    return soft_sphere_setup(scene, validate_lammps_table(table, source=source), table)


def soft_sphere_setup(scene, params: LammpsParams, table: Mapping) -> LammpsSetup:
    """The setup of a soft-sphere leg from its validated table (``params``, read from the raw
    ``table``) and the rest of ``scene``: the settle default, the restitution, the guard
    (:func:`lammps_setup`; the LIGGGHTS leg's ``[liggghts]`` table goes through here too)."""
    source = params.source
    tapping = scene.tapping
    if "settle" not in table and scene.settling.rule != "fixed":
        # soft spheres come to rest: settled when the kinetic energy is below the table's
        # threshold, checked every interval/50, at most the interval (as the EDMD cap)
        params = _replace(params, settle="kinetic_energy", settle_check_interval=float(tapping.interval) / 50.0)
    e = resolve_restitution(scene.restitution, params)
    gravity = float(scene.system.gravity)
    if not gravity > 0:
        raise LammpsSceneError(f"{source}: [system] gravity = {show(gravity)}: must be > 0 for the "
                               f"{_CODE.get(params.table, params.table)} leg")
    amps = tuple(float(a) for a in tapping.amplitudes)
    v_max = check_timestep(params, amplitude_max=max(amps), layer_height=float(tapping.bottom_layer_height),
                           gravity=gravity)
    if params.overlap_check_every is None:
        params = _replace(params, overlap_check_every=default_overlap_check_every(params, v_max))
    return LammpsSetup(params=params, restitution=e, amplitudes=amps, taps=int(tapping.taps),
                       interval=float(tapping.interval),
                       layer_height=float(tapping.bottom_layer_height), gravity=gravity,
                       impact_speed_max=v_max)

"""The scene's ``[liggghts]`` table: the LIGGGHTS leg's own, declared and registered here.

Keys (all optional except one of ``contact_time`` / ``stiffness``)::

    [liggghts]
    contact_model = "hertz"        # Hertz only (LIGGGHTS' Hooke is another parametrisation)
    contact_time = 1e-2            # elastic sphere-sphere contact time, sqrt(a/g) ...
    reference_speed = 1.0          # ... at this impact speed, sqrt(g a)
    # stiffness = 2.5e7            # or LAMMPS' Hertz k directly (exactly one); E = 3 (1 - nu^2) k / 2
    timestep_fraction = 0.05       # dt = contact_time * timestep_fraction
    max_overlap_fraction = 0.05    # a run whose overlap exceeds this * diameter stops
    overlap_check_every = 2        # steps between overlap samples (default: a quarter of the fastest contact)
    settle = "interval"            # or "kinetic_energy" (the default under a settling rule)
    settle_kinetic_energy = 1e-8   # threshold per sphere, m g a (settle = "kinetic_energy")
    settle_check_interval = 0.5    # time between settle checks, sqrt(a/g)
    restitution = 0.8              # constant e LIGGGHTS uses when [restitution] is not constant
    neighbor_skin = 0.3            # neighbour-list skin, a
    damping = "coeff_restitution"  # or "viscoelastic": LIGGGHTS' hertz/stiffness, LAMMPS' viscoelastic contact
    damping_coefficient = 3000.0   # eta_n0 (gamman), with viscoelastic
    damping_contact_time = 1e-2    # the contact time eta_n0 holds at (scaled to contact_time: one e(u))
    wall_damping_coefficient = ... # the wall's eta_n0 (default eta_n0 2^(-4/5): the pairs' e(u))
    poisson_ratio = 0.3            # of spheres and wall (immaterial without friction)
    timeout = 3600.0               # seconds one replica's liggghts process may take

The contact keys are ``[lammps]``'s (:data:`validation.lammps_scene.LAMMPS_TABLE`: the same
declarations, so the same bounds, defaults and meaning), read by the same code
(:func:`validation.lammps_scene.params_from_table`) into the same
:class:`~validation.lammps_scene.LammpsParams` (``table = "liggghts"``: messages name
``[liggghts]``), and set up with the same settle default, restitution rule and timestep guard
(:func:`validation.lammps_scene.soft_sphere_setup`). ``[lammps]``'s ``integrator`` has no
counterpart (LIGGGHTS integrates with ``nve/sphere``, identical when frictionless).

A scene without ``[liggghts]`` falls back on its ``[lammps]`` table (:func:`liggghts_setup`:
the scenes written before this table, and the engine conformance suite, run unchanged), with
the default Poisson's ratio and timeout. With both tables, ``[liggghts]`` alone is read.
Registered with :mod:`edmd.schema` when imported (the ``tapsuite.scene_tables`` entry point,
pyproject.toml), so a typo in ``[liggghts]`` is refused when the scene loads, in the scene's
one message style (``<file>: [liggghts] key = value: why``, :class:`LiggghtsSceneError`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from dataclasses import replace as _replace

from edmd.schema import Key, Table, register_table, show

from .lammps_scene import (LAMMPS_TABLE, LammpsSceneError, LammpsSetup, _check_lammps, params_from_table,
                           soft_sphere_setup)

__all__ = ["LiggghtsSceneError", "LIGGGHTS_TABLE", "LiggghtsSetup", "liggghts_setup", "POISSON_RATIO",
           "TIMEOUT"]

#: Poisson's ratio of the spheres and the wall. With no friction it enters only through
#: Y* = E / (2 (1 - nu^2)), which the Young's modulus compensates, so its value is immaterial.
POISSON_RATIO = 0.3
#: Seconds one replica may take before its LIGGGHTS process is killed (and the unit reported failed).
TIMEOUT = 3600.0


class LiggghtsSceneError(LammpsSceneError):
    """A malformed ``[liggghts]`` table, or a scene the LIGGGHTS leg cannot run."""


def _shared(name: str, **changes) -> Key:
    """``[lammps]``'s declaration of a contact key (its doc reworded for LIGGGHTS if given)."""
    key = LAMMPS_TABLE.key(name)
    return _replace(key, **changes) if changes else key


#: The [liggghts] table, declared once: parsing, defaults, the docs' keys (edmd.schema).
LIGGGHTS_TABLE = register_table(Table("liggghts", required=False, engine="liggghts", canonical="given",
                                      error=LiggghtsSceneError, check=_check_lammps, keys=(
    Key("contact_model", "choice", "hertz", choices=("hertz",),
        doc="Hertz only: LIGGGHTS' Hooke takes its stiffness from a characteristic velocity, another "
            "parametrisation than LAMMPS' `hooke k`"),
    _shared("contact_time"),
    _shared("stiffness", doc="or LAMMPS' Hertz k directly; LIGGGHTS' Young's modulus is "
                             "E = 3 (1 - nu^2) k / 2 (the same contact)"),
    _shared("reference_speed", when=None),  # every [liggghts] contact is Hertz
    _shared("timestep_fraction"),
    _shared("max_overlap_fraction", doc="a run whose overlap exceeds this * diameter stops (checked when "
                                        "the replica's run ends: LIGGGHTS has no `fix halt`)"),
    _shared("overlap_check_every", doc="steps between overlap samples"),
    _shared("settle"),
    _shared("settle_kinetic_energy"),
    _shared("settle_check_interval"),
    _shared("restitution", doc="the constant e LIGGGHTS uses when `[restitution]` is not constant"),
    _shared("neighbor_skin"),
    _shared("damping", doc="normal damping: `\"coeff_restitution\"`, one e at every speed (LIGGGHTS' `hertz` "
                           "with coefficientRestitution); `\"viscoelastic\"`, e -> 1 as u -> 0 (LIGGGHTS' "
                           "`hertz/stiffness`, whose damping gamma_n M* sqrt(R* delta) is LAMMPS's viscoelastic "
                           "eta_n0 a m_eff: the same contact)"),
    _shared("damping_coefficient", doc="eta_n0 (LIGGGHTS' gamman of hertz/stiffness), 1/(time distance), at "
                                       "`damping_contact_time`"),
    _shared("damping_contact_time"),
    _shared("wall_damping_coefficient"),
    Key("poisson_ratio", "float", POISSON_RATIO, ge=0.0, lt=0.5,
        doc="Poisson's ratio of spheres and wall (frictionless: immaterial, E compensates it)"),
    Key("timeout", "float", TIMEOUT, gt=0.0,
        doc="seconds one replica's `liggghts` process may take; a replica that takes longer is killed "
            "and reported failed, the others go on (`$TAPSUITE_LIGGGHTS_TIMEOUT` overrides it)"),
)))


@dataclass(frozen=True)
class LiggghtsSetup:
    """Everything the LIGGGHTS leg takes from one scene, validated and guarded."""

    soft: LammpsSetup          # the soft-sphere setup shared with the LAMMPS leg (params, e, guard)
    poisson_ratio: float
    timeout: float             # the scene's per-replica timeout, seconds
    table: str                 # the table it was read from: "liggghts", or "lammps" (the fallback)

    @property
    def params(self):
        return self.soft.params

    def to_dict(self) -> dict:
        return {**self.soft.to_dict(), **{k: v for k, v in asdict(self).items() if k != "soft"}}


def liggghts_setup(scene) -> LiggghtsSetup:
    """Validate ``scene`` (an :class:`edmd.scene.Scene`) for the LIGGGHTS leg.

    Reads ``[liggghts]`` when the scene has one, else ``[lammps]`` (the fallback: default
    Poisson's ratio and timeout); Hertz only; the LAMMPS leg's settle default, restitution
    rule and timestep guard (:func:`validation.lammps_scene.soft_sphere_setup`).
    """
    source = getattr(scene, "source", "<scene>")
    own = scene.engine_table("liggghts")
    if own is not None:
        params = params_from_table(LIGGGHTS_TABLE, own, source=source)
        raw = dict(own)
        return LiggghtsSetup(soft=soft_sphere_setup(scene, params, raw),
                             poisson_ratio=float(raw.get("poisson_ratio", POISSON_RATIO)),
                             timeout=float(raw.get("timeout", TIMEOUT)), table="liggghts")
    fallback = scene.lammps
    if fallback is None:
        raise LiggghtsSceneError(
            f"{source}: no [liggghts] table (nor a [lammps] one to fall back on); the LIGGGHTS leg needs "
            f"at least [liggghts] contact_time (or [liggghts] stiffness)")
    params = params_from_table(LAMMPS_TABLE, fallback, source=source)
    if params.contact_model != "hertz":
        raise LiggghtsSceneError(
            f"{source}: [lammps] contact_model = {show(params.contact_model)}: the LIGGGHTS leg, which reads "
            "[lammps] when the scene has no [liggghts] table, offers the Hertz contact only (LIGGGHTS' Hooke "
            "stiffness depends on a characteristic velocity, another parametrisation than LAMMPS' hooke k); "
            "give the scene a [liggghts] table, or use contact_model = \"hertz\"")
    return LiggghtsSetup(soft=soft_sphere_setup(scene, params, dict(fallback)), poisson_ratio=POISSON_RATIO,
                         timeout=TIMEOUT, table="lammps")

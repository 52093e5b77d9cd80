"""Soft-contact physics in closed form: stiffness <-> contact time, overlaps, impact speeds.

Units of the suite: diameter a = 1, mass m = 1, g = 1, time sqrt(a/g).

LAMMPS ``pair_style granular`` normal models, for an overlap delta:

* ``hertz k``: F = k * a_c * delta with contact radius a_c = sqrt(R_eff * delta), i.e.
  F = K delta^(3/2) with K = k sqrt(R_eff);
* ``hooke k``: F = k delta.

Two contacts occur: sphere-sphere (m_eff = m/2 = 1/2, R_eff = a/4 = 1/4) and sphere-wall
(m_eff = m = 1, R_eff = a/2 = 1/2; the wall is flat and immovable). For an *elastic*
head-on collision at relative normal speed v:

* Hertz: delta_max = (5 m_eff v^2 / (4 K))^(2/5), t_c = 2 I delta_max / v with
  I = int_0^1 (1 - x^(5/2))^(-1/2) dx = B(2/5, 1/2) / (5/2) = 1.4716..., so t_c falls
  with impact speed as v^(-1/5);
* Hooke: t_c = pi sqrt(m_eff / k), delta_max = v sqrt(m_eff / k), independent of v.

``contact_time`` in a scene is the elastic sphere-sphere contact time (Hertz: at the
reference speed). The viscous damping of ``damping coeff_restitution`` lengthens the
contact a little (Hooke: by sqrt(pi^2 + ln^2 e) / pi, 0.25 % at e = 0.8); the
calibration measures the actual value.
"""

from __future__ import annotations

import math

from scipy.special import beta as _beta
from edmd.simulation import tap_velocity

__all__ = [
    "PAIR",
    "WALL",
    "HERTZ_TIME_INTEGRAL",
    "effective",
    "stiffness_from_contact_time",
    "contact_time",
    "max_overlap",
    "impact_speed_bound",
]

#: (m_eff, R_eff) of the two contacts, for unit diameter and unit mass.
PAIR = (0.5, 0.25)
WALL = (1.0, 0.5)

#: int_0^1 (1 - x^(5/2))^(-1/2) dx
HERTZ_TIME_INTEGRAL = float(_beta(0.4, 0.5) / 2.5)

_MODELS = ("hertz", "hooke")


def effective(contact: str) -> tuple[float, float]:
    """(m_eff, R_eff) of ``contact`` = "pair" | "wall"."""
    if contact == "pair":
        return PAIR
    if contact == "wall":
        return WALL
    raise ValueError(f"contact must be 'pair' or 'wall', not {contact!r}")


def _check_model(model: str) -> None:
    if model not in _MODELS:
        raise ValueError(f"contact model must be one of {_MODELS}, not {model!r}")


def stiffness_from_contact_time(model: str, t_c: float, *, speed: float = 1.0,
                                contact: str = "pair") -> float:
    """The LAMMPS stiffness k whose elastic ``contact`` lasts ``t_c`` at impact ``speed``."""
    _check_model(model)
    m, r = effective(contact)
    if model == "hooke":
        return m * (math.pi / t_c) ** 2
    # t_c = 2 I (5 m / (4 K))^(2/5) v^(-1/5)  =>  K = (5 m / 4) (2 I / (t_c v^(1/5)))^(5/2)
    big_k = 1.25 * m * (2.0 * HERTZ_TIME_INTEGRAL / (t_c * speed ** 0.2)) ** 2.5
    return big_k / math.sqrt(r)


def contact_time(model: str, k: float, *, speed: float = 1.0, contact: str = "pair") -> float:
    """Elastic contact duration of ``contact`` for LAMMPS stiffness ``k`` at impact ``speed``."""
    _check_model(model)
    m, r = effective(contact)
    if model == "hooke":
        return math.pi * math.sqrt(m / k)
    return 2.0 * HERTZ_TIME_INTEGRAL * max_overlap(model, k, speed=speed, contact=contact) / speed


def max_overlap(model: str, k: float, *, speed: float, contact: str = "pair") -> float:
    """Largest overlap of an elastic head-on ``contact`` at relative normal ``speed``.

    An upper bound for the damped contact (damping only removes energy).
    """
    _check_model(model)
    m, r = effective(contact)
    if model == "hooke":
        return speed * math.sqrt(m / k)
    big_k = k * math.sqrt(r)
    return (1.25 * m * speed ** 2 / big_k) ** 0.4


def impact_speed_bound(amplitude_max: float, *, layer_height: float, gravity: float = 1.0) -> float:
    """The highest relative impact speed a tap of amplitude ``amplitude_max`` can produce.

    The tap adds u = A_max sqrt(g a) (``edmd.simulation.tap_velocity``) to v_z.
    v_max = u + sqrt(2 g h_max), h_max = u^2 / (2 g) + layer_height: a sphere
    launched at u from the bottom layer rises at most u^2 / (2 g), and falls back at most
    that plus the layer height, onto a sphere that may itself move upward at u. (Energy is
    only lost in collisions, so no sphere is faster than a tapped one plus its fall.)
    """
    if amplitude_max < 0 or layer_height < 0 or gravity <= 0:
        raise ValueError("impact_speed_bound needs amplitude_max >= 0, layer_height >= 0, gravity > 0")

    u = tap_velocity(amplitude_max, gravity)
    h_max = u ** 2 / (2.0 * gravity) + layer_height
    return u + math.sqrt(2.0 * gravity * h_max)

"""Normal restitution laws e(u) of the normal approach speed u (pairs and the wall).

Laws and parameters (units of sqrt(g a)):

``constant``  e                e(u) = e
``threshold`` e, u_c           e(u) = 1 for u < u_c, else e
``power``     e0, u0, p        e(u) = 1 - (1 - e0) (u/u0)^p for u < u0, else e0
                               (smooth, and -> 1 as u -> 0: no inelastic collapse)
``tc``        e, t_c           Luding & McNamara (1998): elastic if either sphere
                               collided within the last t_c, else e
``elastic``   (none)           e = 1; shorthand for constant with e = 1
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

_LAWS = {
    # law: (core id, {parameter: (lower, lower inclusive, upper, upper inclusive)})
    "constant": (0, {"e": (0.0, False, 1.0, True)}),
    "threshold": (1, {"e": (0.0, False, 1.0, True), "u_c": (0.0, True, math.inf, False)}),
    "power": (2, {"e0": (0.0, False, 1.0, True), "u0": (0.0, False, math.inf, False),
                  "p": (0.0, False, math.inf, False)}),
    "tc": (3, {"e": (0.0, False, 1.0, True), "t_c": (0.0, True, math.inf, False)}),
}


@dataclass(frozen=True)
class Restitution:
    """A validated restitution law. ``Restitution(law="power", e0=0.5, u0=1.0, p=1.0)``."""

    law: str
    params: Mapping[str, float] = field(default_factory=dict)

    def __init__(self, law: str = "elastic", **params: float):
        if law == "elastic":
            law, params = "constant", {"e": 1.0, **params}
        if law not in _LAWS:
            raise ValueError(f"restitution law {law!r} is unknown; choose one of {sorted(_LAWS) + ['elastic']}")
        spec = _LAWS[law][1]
        unknown = sorted(set(params) - set(spec))
        if unknown:
            raise ValueError(f"restitution law {law!r} has no parameter {unknown[0]!r}; "
                             f"its parameters are {sorted(spec)}")
        missing = sorted(set(spec) - set(params))
        if missing:
            raise ValueError(f"restitution law {law!r} needs parameter {missing[0]!r}")
        clean = {}
        for name, (lo, lo_in, hi, hi_in) in spec.items():
            value = params[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"restitution parameter {name!r} must be a number, got {value!r}")
            value = float(value)
            ok = (value >= lo if lo_in else value > lo) and (value <= hi if hi_in else value < hi)
            if not ok or math.isnan(value):
                lo_s = "[" if lo_in else "("
                hi_s = "]" if hi_in else ")"
                raise ValueError(f"restitution parameter {name!r} = {value!r} is out of range "
                                 f"{lo_s}{lo}, {hi}{hi_s} for law {law!r}")
            clean[name] = value
        object.__setattr__(self, "law", law)
        object.__setattr__(self, "params", clean)

    @classmethod
    def elastic(cls) -> "Restitution":
        return cls("constant", e=1.0)

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any]) -> "Restitution":
        """Build from a scene's ``[restitution]`` table: ``{"law": ..., <parameters>}``."""
        if "law" not in table:
            raise ValueError("restitution table needs the key 'law'")
        params = {k: v for k, v in table.items() if k != "law"}
        return cls(table["law"], **params)

    def to_mapping(self) -> dict:
        return {"law": self.law, **self.params}

    @property
    def is_elastic(self) -> bool:
        return self.law == "constant" and self.params["e"] == 1.0

    def coefficient(self, u: float, recent: bool = False) -> float:
        """e(u), for documentation and tests (the engine evaluates its own copy)."""
        p = self.params
        if self.law == "constant":
            return p["e"]
        if self.law == "threshold":
            return 1.0 if u < p["u_c"] else p["e"]
        if self.law == "power":
            return 1.0 - (1.0 - p["e0"]) * (u / p["u0"]) ** p["p"] if u < p["u0"] else p["e0"]
        return 1.0 if recent else p["e"]

    def core_args(self) -> dict:
        """Keyword arguments of ``_core.Engine`` for this law."""
        p = self.params
        return dict(law=_LAWS[self.law][0], e=p.get("e", p.get("e0", 1.0)), u_c=p.get("u_c", 0.0),
                    u0=p.get("u0", 1.0), p=p.get("p", 1.0), t_c=p.get("t_c", 0.0))

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"Restitution(law={self.law!r}, {args})"

"""The scene schema, declared once: one :class:`Table` of :class:`Key` declarations per table.

Each declaration drives four things, so they cannot drift apart:

* parsing and validation (:meth:`Table.read`: types, bounds, choices, keys that apply only
  under another key's value, unknown and retired keys), every error in one style,
  ``<file>: [table] key = <value>: <why>`` (:class:`SceneError`);
* defaults (a value, :data:`REQUIRED`, :data:`ALL` for an optional subset, or :class:`Ref`,
  another table's value), read by :mod:`edmd.scene` and by :mod:`edmd.protocol`'s keyword
  defaults (:func:`default`);
* the canonical output (:meth:`Table.canonical`): the effective table in declared order,
  defaults filled in, or, for an engine table, the table as written;
* the table of keys in docs/scenes.md (:func:`keys_markdown`; ``python -m edmd.schema
  --write docs/scenes.md`` rewrites it, and tests/test_schema.py fails when it drifts).

The core tables are declared here. Engine tables (``[lammps]``) are declared by the layer
that owns the engine and *registered* (:func:`register_table`): ``edmd`` may not import
``validation``. The loader finds them through the ``tapsuite.scene_tables`` entry point
group (pyproject.toml), loaded once before the first scene is parsed
(:func:`load_engine_tables`), so every scene is validated whole when it loads, whichever
layer loads it (docs/architecture.md, "Engine tables").
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, make_dataclass
from typing import Any, Callable, Mapping

from .restitution import _LAWS as _RESTITUTION_LAWS
from .restitution import Restitution
from .settling import Converged, FixedInterval, Sleeping, SleepRule

__all__ = ["SceneError", "Key", "Table", "Ref", "REQUIRED", "ALL", "TableContext", "register_table",
           "tables", "table", "default", "load_engine_tables", "keys_markdown", "ENTRY_POINT_GROUP",
           "PHI_MAX"]

#: Densest packing of equal spheres: no insertion can reach or exceed it.
PHI_MAX = math.pi / (3.0 * math.sqrt(2.0))
#: The entry point group through which packages register engine tables.
ENTRY_POINT_GROUP = "tapsuite.scene_tables"


class SceneError(ValueError):
    """A scene file is malformed or states an impossible value.

    The message names the file, the ``[table] key`` and the bad value.
    """


class _Marker:
    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return self.name


#: The key must be given (in a table that is present).
REQUIRED = _Marker("REQUIRED")
#: An optional subset: absent means all of them, and it is not written back.
ALL = _Marker("ALL")
_MISSING = _Marker("MISSING")


@dataclass(frozen=True)
class Ref:
    """A default that is another table's value: ``Ref("tapping", "interval")``."""

    table: str
    key: str


def show(v: Any) -> str:
    """A value as an error message shows it (JSON where possible)."""
    if isinstance(v, dict):
        return "a table"
    try:
        return json.dumps(v)
    except (TypeError, ValueError):
        return repr(v)


def _bound(x: float, text: str | None) -> str:
    if text is not None:
        return text
    return str(x) if isinstance(x, int) else f"{x:.6g}"


@dataclass(frozen=True)
class Key:
    """One key of a table.

    ``kind``: ``"int"``, ``"float"``, ``"bool"``, ``"str"``, ``"choice"`` (of ``choices``),
    ``"amplitudes"`` (a non-empty list of distinct floats >= 0) or ``"indices"`` (a
    non-empty list of distinct integers). Bounds ``gt``/``ge``/``lt``/``le`` apply to
    numbers (``bound_text`` names a bound for messages and docs, e.g. ``{"lt": "2**63"}``).
    ``when = ("rule", "sleep")``: the key applies only when key ``rule`` (declared before
    it) has that value; given otherwise, it is an error. ``type_doc`` and ``default_doc``
    override the docs' generated columns; ``doc`` is the meaning.
    """

    name: str
    kind: str
    default: Any = REQUIRED
    doc: str = ""
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple = ()
    when: tuple[str, Any] | None = None
    bound_text: Mapping[str, str] = field(default_factory=dict)
    type_doc: str | None = None
    default_doc: str | None = None

    # ------------------------------------------------------------------ parsing
    def parse(self, value: Any, fail: Callable[[str, Any, str], Exception]) -> Any:
        k = self.kind
        if k == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise fail(self.name, value, "must be an integer")
            return self._bounds(self.name, value, value, fail)
        if k == "float":
            return self._number(self.name, value, fail)
        if k == "bool":
            if not isinstance(value, bool):
                raise fail(self.name, value, "must be true or false")
            return value
        if k == "str":
            if not isinstance(value, str):
                raise fail(self.name, value, "must be a string")
            return value
        if k == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise fail(self.name, value, "must be one of " + ", ".join(f'"{c}"' for c in self.choices))
            return value
        if k == "amplitudes":
            if not isinstance(value, list):
                raise fail(self.name, value, "must be a list of numbers")
            if not value:
                raise fail(self.name, value, "must not be empty")
            out = tuple(self._number(f"{self.name}[{i}]", a, fail) for i, a in enumerate(value))
            if len(set(out)) != len(out):
                raise fail(self.name, value, "amplitudes must be distinct")
            return out
        if k == "indices":
            if (not isinstance(value, list) or not value
                    or any(isinstance(x, bool) or not isinstance(x, int) for x in value)):
                raise fail(self.name, value, "must be a non-empty list of replica indices (integers)")
            return tuple(value)
        raise TypeError(f"unknown key kind {k!r}")  # pragma: no cover - a declaration bug

    def _number(self, label: str, v: Any, fail) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise fail(label, v, "must be a number")
        x = float(v)
        if not math.isfinite(x):
            raise fail(label, v, "must be finite")
        return self._bounds(label, v, x, fail)

    def _bounds(self, label: str, shown: Any, x, fail):
        t = self.bound_text
        if self.gt is not None and not x > self.gt:
            raise fail(label, shown, f"must be > {_bound(self.gt, t.get('gt'))}")
        if self.ge is not None and not x >= self.ge:
            raise fail(label, shown, f"must be >= {_bound(self.ge, t.get('ge'))}")
        if self.lt is not None and not x < self.lt:
            raise fail(label, shown, f"must be < {_bound(self.lt, t.get('lt'))}")
        if self.le is not None and not x <= self.le:
            raise fail(label, shown, f"must be <= {_bound(self.le, t.get('le'))}")
        return x

    # ------------------------------------------------------------------ docs
    def type_text(self) -> str:
        if self.type_doc is not None:
            return self.type_doc
        base = {"int": "int", "float": "float", "bool": "bool", "str": "string",
                "amplitudes": "list of distinct floats", "indices": "list of distinct ints"}.get(self.kind)
        if self.kind == "choice":
            return " \\| ".join(f'`"{c}"`' for c in self.choices)
        t = self.bound_text
        lo = [f"{_bound(self.gt, t.get('gt'))} <" if self.gt is not None else None,
              f"{_bound(self.ge, t.get('ge'))} <=" if self.ge is not None else None]
        hi = [f"< {_bound(self.lt, t.get('lt'))}" if self.lt is not None else None,
              f"<= {_bound(self.le, t.get('le'))}" if self.le is not None else None]
        lo = [s for s in lo if s]
        hi = [s for s in hi if s]
        if lo and hi:
            return f"{lo[0]} {base} {hi[0]}"
        if lo:  # "x >= 0" reads better than "0 <= x" with one bound
            op, val = ("> ", self.gt) if self.gt is not None else (">= ", self.ge)
            return f"{base} {op}{_bound(val, t.get('gt' if self.gt is not None else 'ge'))}"
        if hi:
            return f"{base} {hi[0]}"
        return base

    def default_text(self, table_required: bool) -> str:
        if self.default_doc is not None:
            return self.default_doc
        d = self.default
        if d is REQUIRED:
            return "required" if table_required else "required (the table is optional)"
        if d is ALL:
            return "all"
        if d is None:
            return "—"
        if isinstance(d, Ref):
            return f"`{d.table}.{d.key}`"
        return f"`{toml_value(list(d) if isinstance(d, tuple) else d)}`"


class TableContext:
    """What a table's cross-key check sees: every table's values, and how to fail."""

    def __init__(self, table: "Table", values: Mapping[str, Mapping[str, Any] | None], source: str):
        self.table = table
        self.values = values
        self.source = source

    def fail(self, key: str, value: Any, why: str) -> Exception:
        return self.table.fail(self.source, key, value, why)

    def error(self, message: str) -> Exception:
        """``<file>: [table] <message>``: a fault of the table as a whole."""
        return self.table.error(f"{self.source}: {self.table.label}{message}")


@dataclass(frozen=True)
class Table:
    """The declaration of one scene table.

    ``keys``: its :class:`Key` declarations, in canonical order. ``required``: the table must
    be present. ``implicit``: an absent table is read as an empty one (every default), and
    written back (``[preparation]``, ``[settling]``); an absent optional table otherwise is
    None (``[trajectory]``). ``delegate``: the table's keys are another module's (``[restitution]``:
    :meth:`edmd.Restitution.from_mapping`); it is called with the raw table, and its
    ``ValueError`` becomes a :class:`SceneError` naming the file and table. ``check``: cross-key
    and cross-table checks, ``check(values, ctx)`` once every table is read
    (:class:`TableContext`). ``retired``: old key -> why it is gone. ``canonical``:
    ``"effective"`` (every key that applies, declared order, defaults filled in) or
    ``"given"`` (the table as written: an engine table, whose defaults the engine resolves
    against the whole scene). ``engine``: the engine a registered table belongs to;
    ``read_by``: other engines that read it too (LIGGGHTS falls back on ``[lammps]``).
    ``error``: the exception class of its errors (a :class:`SceneError`). ``doc``: a row of
    the docs for a delegated table; ``doc_rows``: more rows.
    """

    name: str
    keys: tuple[Key, ...] = ()
    required: bool = True
    implicit: bool = False
    doc: str = ""
    delegate: Callable[[Mapping[str, Any]], Any] | None = None
    check: Callable[[dict, TableContext], None] | None = None
    retired: Mapping[str, str] = field(default_factory=dict)
    canonical: str = "effective"
    engine: str | None = None
    read_by: tuple[str, ...] = ()
    error: type = SceneError
    doc_rows: Callable[[], list[tuple[str, str, str, str]]] | None = None

    @property
    def top(self) -> bool:
        return self.name == ""

    @property
    def label(self) -> str:
        return "" if self.top else f"[{self.name}] "

    def key(self, name: str) -> Key:
        for k in self.keys:
            if k.name == name:
                return k
        raise KeyError(f"[{self.name}] declares no key {name!r}")

    def where(self, source: str, key: str) -> str:
        return f"{source}: {self.label}{key}"

    def fail(self, source: str, key: str, value: Any, why: str) -> Exception:
        return self.error(f"{self.where(source, key)} = {show(value)}: {why}")

    # ------------------------------------------------------------------ reading
    def read(self, raw: Any, source: str) -> dict[str, Any] | None:
        """The table's values: every declared key (defaults filled in; :class:`Ref` left for
        the scene to resolve), or None for an absent optional table. A delegated table's
        values are the raw mapping, checked by the delegate."""
        if raw is _MISSING or raw is None:
            if self.required:
                raise self.error(f"{source}: missing required table [{self.name}]")
            if not self.implicit:
                return None
            raw = {}
        if not isinstance(raw, dict):
            raise self.error(f"{source}: [{self.name}] must be a table, got {show(raw)}")
        for old, why in self.retired.items():
            if old in raw:
                raise self.error(f"{self.where(source, old)}: no longer a key: {why}")
        if self.delegate is not None:
            try:
                self.delegate(dict(raw))
            except (ValueError, TypeError) as exc:
                raise self.error(f"{source}: [{self.name}] {exc}") from exc
            return dict(raw)

        def fail(label, value, why):
            return self.fail(source, label, value, why)

        values: dict[str, Any] = {}
        for k in self.keys:
            if k.when is not None and values.get(k.when[0]) != k.when[1]:
                if k.name in raw:
                    sel, want = k.when
                    raise self.error(f"{self.where(source, k.name)}: applies to {sel} = {show(want)} only "
                                     f"({sel} is {show(values.get(sel))})")
                values[k.name] = None if k.default in (REQUIRED, ALL) else k.default
                continue
            if k.name in raw:
                values[k.name] = k.parse(raw[k.name], fail)
            elif k.default is REQUIRED:
                raise self.error(f"{self.where(source, k.name)}: required key is missing")
            else:
                values[k.name] = None if k.default is ALL else k.default
        unknown = [k for k in raw if k not in {x.name for x in self.keys}]
        if unknown:
            k = sorted(unknown)[0]
            known = ", ".join(sorted(self.applicable(values))) or "none"
            raise self.error(f"{self.where(source, k)}: unknown key (value {show(raw[k])}); known keys: {known}")
        return values

    def applicable(self, values: Mapping[str, Any]) -> list[str]:
        """The keys that apply under these values (declared order)."""
        return [k.name for k in self.keys if k.when is None or values.get(k.when[0]) == k.when[1]]

    def canonical_values(self, values: Mapping[str, Any], given: Mapping[str, Any] | None = None) -> dict:
        """The table as the canonical scene text writes it."""
        if self.canonical == "given" or self.delegate is not None:
            return plain(given if given is not None else values)
        out = {}
        for name in self.applicable(values):
            v = values.get(name)
            if v is None and self.key(name).default in (ALL, None):
                continue  # an optional subset absent, or an optional value not given
            out[name] = list(v) if isinstance(v, tuple) else v
        return out

    def spec_class(self, class_name: str, doc: str = ""):
        """A frozen dataclass with one field per key (the parsed table's type)."""
        types = {"int": int, "float": float, "bool": bool, "str": str, "choice": str,
                 "amplitudes": tuple, "indices": tuple}
        cls = make_dataclass(class_name, [(k.name, types[k.kind]) for k in self.keys], frozen=True,
                             namespace={"__doc__": doc or f"The parsed [{self.name}] table (edmd.schema)."})
        cls.__module__ = "edmd.scene"
        return cls

    # ------------------------------------------------------------------ docs
    def rows(self) -> list[tuple[str, str, str, str]]:
        out = []
        prefix = "" if self.top else f"{self.name}."
        if self.doc:
            out.append((f"`{self.name}.*`", "", "required" if self.required else "(table optional)", self.doc))
        for k in self.keys:
            meaning = k.doc
            if k.when is not None:
                meaning = f"only with `{prefix}{k.when[0]} = {toml_value(k.when[1])}`: {meaning}"
            out.append((f"`{prefix}{k.name}`", k.type_text(), k.default_text(self.required), meaning))
        if self.doc_rows is not None:
            out.extend(self.doc_rows())
        return out


# --------------------------------------------------------------------------- the registry
_TABLES: dict[str, Table] = {}
_ENGINES_LOADED = False


def register_table(decl: Table) -> Table:
    """Register a table declaration (engine tables: from the layer that owns the engine).

    Registering the same declaration again is a no-op; another one under a taken name is
    an error.
    """
    old = _TABLES.get(decl.name)
    if old is not None and old is not decl:
        if old.engine is None or old.engine != decl.engine:
            raise ValueError(f"scene table [{decl.name}] is already declared")
    _TABLES[decl.name] = decl
    return decl


def load_engine_tables() -> None:
    """Import every package that registers engine tables (entry points, once)."""
    global _ENGINES_LOADED
    if _ENGINES_LOADED:
        return
    _ENGINES_LOADED = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        ep.load()  # its module registers its tables on import


def tables() -> list[Table]:
    """Every declared table, core first (canonical order), then engine tables."""
    load_engine_tables()
    core = [t for t in _TABLES.values() if t.engine is None]
    return core + [t for t in _TABLES.values() if t.engine is not None]


def foreign_tables(engine: str) -> set[str]:
    """The registered tables ``engine`` never reads: another engine's, not in its ``read_by``."""
    return {t.name for t in tables() if t.engine is not None and engine != t.engine and engine not in t.read_by}


def differs_only_in_foreign_tables(text_a: str, text_b: str, engine: str) -> list[str] | None:
    """The tables in which two canonical scene texts differ, when ``engine`` reads none of
    them (its run is the same under both); None when they differ in a table it reads."""
    import tomllib
    a, b = tomllib.loads(text_a), tomllib.loads(text_b)
    changed = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    foreign = foreign_tables(engine)
    return changed if all(k in foreign for k in changed) else None


def table(name: str) -> Table:
    if name not in _TABLES:
        load_engine_tables()
    return _TABLES[name]


def default(table_name: str, key: str) -> Any:
    """The declared default of ``[table] key`` (for keyword defaults outside the scene)."""
    d = _TABLES[table_name].key(key).default
    if d is REQUIRED or d is ALL or isinstance(d, Ref):
        raise ValueError(f"[{table_name}] {key} has no constant default ({d!r})")
    return d


# --------------------------------------------------------------------------- core tables
def _check_settling(v: dict, ctx: TableContext) -> None:
    try:
        rule = settling_rule(v["rule"], {k: v[k] for k in ctx.table.applicable(v) if k != "rule"})
    except ValueError as exc:
        raise ctx.error(str(exc)) from exc
    caps = ((ctx.values["tapping"]["interval"], "[tapping] interval"),
            (ctx.values["preparation"]["settle_time"], "[preparation] settle_time"))
    for cap, where in caps:
        if getattr(rule, "window", 0.0) > cap:
            raise ctx.error(f"window = {rule.window:g} is longer than {where} = {cap:g}, "
                            "its cap: the rule could never see the packing settle")


def settling_rule(rule: str, p: Mapping[str, float]):
    """The edmd.settling rule object of a [settling] table (its own checks run here)."""
    if rule == "converged":
        return Converged(**p)
    if rule == "sleep":
        return Sleeping(SleepRule(speed=p["sleep_speed"], wake=p["wake_speed"], gap=p["support_gap"]))
    return FixedInterval()


def _check_subset(v: dict, ctx: TableContext, key: str) -> None:
    sub, full = v.get(key), ctx.values["tapping"]["amplitudes"]
    if sub is None:
        return
    missing = [a for a in sub if a not in full]
    if missing:
        raise ctx.fail(key, list(sub), f"amplitude {missing[0]:g} is not in [tapping] amplitudes {list(full)}")


def _check_trajectory(v: dict, ctx: TableContext) -> None:
    if v["burn_in"] >= v["taps"]:
        raise ctx.fail("burn_in", v["burn_in"], f"must be < [trajectory] taps = {v['taps']}")
    replicas = ctx.values["ensemble"]["replicas"]
    if v["replica"] >= replicas:
        raise ctx.fail("replica", v["replica"], f"must be < [ensemble] replicas = {replicas}")
    _check_subset(v, ctx, "amplitudes")


def _check_snapshots(v: dict, ctx: TableContext) -> None:
    reps, n = list(v["replicas"]), ctx.values["ensemble"]["replicas"]
    bad = [x for x in reps if not 0 <= x < n]
    if bad:
        raise ctx.fail("replicas", reps, f"replica {bad[0]} is outside 0..{n - 1} ([ensemble] replicas = {n})")
    if len(set(reps)) != len(reps):
        raise ctx.fail("replicas", reps, "replica indices must be distinct")
    _check_subset(v, ctx, "amplitudes")


def _restitution_rows():
    laws = ", ".join(f"`{law}` ({', '.join(params)})" for law, params in _RESTITUTION_LAWS.items())
    return [("`restitution.law` + parameters", "see `edmd/restitution.py`", "required",
             f"{laws}; `table` takes lists u = [...], e = [...], PCHIP through the points, and an optional t_c "
             "(default 0: off; elastic if either sphere collided within t_c, as `tc`) (docs/engine.md); "
             "validated by `Restitution.from_mapping`, errors wrapped with the file name")]


_C, _Z = Converged(), SleepRule()

TOP = register_table(Table("", required=True, keys=(
    Key("name", "str", None, "top-level label (optional)"),
    Key("description", "str", None, "top-level description (optional)"),
)))

SYSTEM = register_table(Table("system", keys=(
    Key("n_particles", "int", ge=1, doc="spheres (diameter 1, mass 1)"),
    Key("phi_initial", "float", gt=0.0, lt=PHI_MAX, type_doc="0 < float < pi/(3 sqrt 2)",
        doc="packing fraction of the cubic periodic fluid the preparation starts from, "
            "L = (N pi / 6 phi)^(1/3); the engine narrows the range per method"),
    Key("gravity", "float", 1.0, ge=0.0, doc="g, in units where a = m = 1"),
)))

RESTITUTION = register_table(Table("restitution", delegate=Restitution.from_mapping,
                                   doc_rows=_restitution_rows))

PREPARATION = register_table(Table("preparation", required=False, implicit=True, keys=(
    Key("equilibration_collisions_per_particle", "int", 50, ge=0,
        doc="elastic collisions per sphere in the bulk fluid"),
    Key("initial_velocities", "choice", "zero", choices=("zero",),
        doc="velocities when z is cut open and gravity switched on"),
    Key("method", "choice", "insertion", choices=("insertion", "lattice"), doc="how the fluid is generated"),
    Key("settle_time", "float", Ref("tapping", "interval"), gt=0.0,
        doc="the cap of the preparation's settling (the bed is tap 0, settled by the [settling] rule)"),
)))

TAPPING = register_table(Table("tapping", keys=(
    Key("amplitudes", "amplitudes", ge=0.0, type_doc="list of distinct floats >= 0",
        doc="tap amplitudes A (v_z += A sqrt(g a)); one ensemble each"),
    Key("interval", "float", gt=0.0,
        doc="the cap of a tap's interval, units sqrt(a/g): the settling rule ends it earlier once the "
            "bed has settled (the whole interval with `settling.rule = \"fixed\"`)"),
    Key("taps", "int", ge=1,
        doc="taps per replica (the store keeps taps + 1 measurements, index 0 = the prepared bed)"),
    Key("bottom_layer_height", "float", 1.0, gt=0.0, doc="spheres with centre z below this are tapped"),
), retired={"stop_when_settled": "the settled state is the [settling] table's rule (docs/settling.md)",
            "settle_kinetic_energy": "the settled state is the [settling] table's rule (docs/settling.md)"}))

SETTLING = register_table(Table("settling", required=False, implicit=True, check=_check_settling, keys=(
    Key("rule", "choice", "converged", choices=("converged", "sleep", "fixed"),
        doc="when a tapped bed is measured ([settling.md](settling.md)): once V and the bulk volume "
            "stopped changing (default), once every sphere sleeps (fast, measured bias), or after the "
            "whole interval (the plain reference). The store keeps `settle_times` and `settled` per tap "
            "except with `\"fixed\"`"),
    Key("check_every", "float", _C.check_every, gt=0.0, when=("rule", "converged"),
        doc="time between checks after a tap"),
    Key("window", "float", _C.window, gt=0.0, when=("rule", "converged"),
        type_doc="float > 0, a whole number of `check_every`, <= `tapping.interval` and `preparation.settle_time`",
        doc="V and the bulk volume are compared with their values this long before"),
    Key("tolerance", "float", _C.tolerance, gt=0.0, when=("rule", "converged"),
        doc="the largest relative change over the window of a settled bed"),
    Key("kinetic_energy", "float", _C.kinetic_energy, gt=0.0, when=("rule", "converged"),
        doc="the largest kinetic energy per sphere (m g a) of a settled bed"),
    Key("volume_window", "float", None, gt=0.0, when=("rule", "converged"), default_doc="none: at the stop",
        doc="measure the settled bed over this rest window after the rule stops: every sphere at the lowest "
            "height it reaches there (the bottom of its own bounce, not caught mid-bounce), V = Lx Ly (the "
            "highest of those + 1/2), the bulk volume and kinetic energy those of the instant the bed's top is "
            "lowest; measured on a copy of the bed, so the run goes on unperturbed "
            "([settling.md](settling.md), \"The rest window\")"),
    Key("sleep_speed", "float", _Z.speed, gt=0.0, when=("rule", "sleep"),
        doc="a held sphere slower than this sleeps (`edmd.SleepRule`)"),
    Key("wake_speed", "float", _Z.wake, gt=0.0, when=("rule", "sleep"), type_doc="float >= `sleep_speed`",
        doc="an impact faster than this wakes a sleeper"),
    Key("support_gap", "float", _Z.gap, gt=0.0, when=("rule", "sleep"), type_doc="0 < float <= 0.1",
        doc="contacts within this gap hold a sphere"),
)))

ENSEMBLE = register_table(Table("ensemble", keys=(
    Key("replicas", "int", ge=1, doc="independent systems per amplitude"),
    Key("seed", "int", ge=0, lt=2**63, bound_text={"lt": "2**63"}, doc="root of every replica seed"),
)))

TRAJECTORY = register_table(Table("trajectory", required=False, check=_check_trajectory, keys=(
    Key("taps", "int", ge=1, doc="length of the long single trajectory (ergodicity test)"),
    Key("burn_in", "int", 0, ge=0, type_doc="0 <= int < taps", doc="leading taps the analysis skips (they are stored)"),
    Key("amplitudes", "amplitudes", ALL, ge=0.0, type_doc="subset of `tapping.amplitudes`",
        doc="amplitudes that get a trajectory"),
    Key("chunk_taps", "int", 1000, ge=1, doc="taps between checkpoints (part of the scene: see below)"),
    Key("replica", "int", 0, ge=0, type_doc="0 <= int < replicas",
        doc="whose prepared bed (and seed) the trajectory starts from"),
)))

SNAPSHOTS = register_table(Table("snapshots", required=False, check=_check_snapshots, keys=(
    Key("every", "int", ge=1, doc="dump a frame every K taps (plus tap 0 and the last tap)"),
    Key("replicas", "indices", (0,), type_doc="list of distinct replica indices",
        doc="replicas that get snapshot files"),
    Key("amplitudes", "amplitudes", ALL, ge=0.0, type_doc="subset of `tapping.amplitudes`",
        doc="amplitudes that get snapshot files"),
)))


# --------------------------------------------------------------------------- TOML writer
def plain(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    return v


def toml_key(k: str) -> str:
    if k and all(c.isalnum() or c in "_-" for c in k) and k.isascii():
        return k
    return json.dumps(k)


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)  # shortest round-trip representation
        if "e" not in r and "." not in r:
            r += ".0"
        return r
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(data: Mapping[str, Any]) -> str:
    lines: list[str] = []

    def emit(prefix: str, d: Mapping[str, Any]) -> None:
        scalars = [(k, v) for k, v in d.items() if not isinstance(v, Mapping)]
        subs = [(k, v) for k, v in d.items() if isinstance(v, Mapping)]
        if prefix:
            if lines:
                lines.append("")
            lines.append(f"[{prefix}]")
        for k, v in scalars:
            lines.append(f"{toml_key(k)} = {toml_value(v)}")
        for k, v in subs:
            emit(f"{prefix}.{toml_key(k)}" if prefix else toml_key(k), v)

    emit("", data)
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- docs
KEYS_BEGIN = "<!-- keys: generated from edmd/schema.py by `python -m edmd.schema --write docs/scenes.md` -->"
KEYS_END = "<!-- end of generated keys -->"


def keys_markdown() -> str:
    """The docs' table of keys, generated from every declaration (engine tables too)."""
    lines = ["| table.key | type, constraint | default | meaning |", "| --- | --- | --- | --- |"]
    for t in tables():
        for row in t.rows():
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def replace_keys_block(text: str) -> str:
    """``text`` (docs/scenes.md) with its generated block replaced by :func:`keys_markdown`."""
    try:
        head, rest = text.split(KEYS_BEGIN, 1)
        _, tail = rest.split(KEYS_END, 1)
    except ValueError:
        raise ValueError(f"no generated keys block ({KEYS_BEGIN} ... {KEYS_END})") from None
    return f"{head}{KEYS_BEGIN}\n{keys_markdown()}{KEYS_END}{tail}"


def main(argv=None) -> int:
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description="Print the scene's table of keys, or rewrite it in a doc.")
    ap.add_argument("--write", metavar="DOC", help="rewrite the generated block of DOC (docs/scenes.md)")
    args = ap.parse_args(argv)
    if args.write:
        p = Path(args.write)
        p.write_text(replace_keys_block(p.read_text()))
    else:
        print(keys_markdown(), end="")
    return 0


if __name__ == "__main__":  # the registry lives in edmd.schema, not in this __main__ copy
    from edmd.schema import main as _main

    raise SystemExit(_main())

"""Scene: the parsed, validated TOML scene that both engines read.

A scene states the physics and the protocol of a run (docs/scenes.md)
and nothing else. :meth:`Scene.load` / :meth:`Scene.loads` parse and validate a
TOML file in one place; every error is a :class:`SceneError` naming the file,
``[table] key`` and the offending value. A scene round-trips:
:meth:`Scene.to_toml` writes the canonical TOML of the *effective* scene
(defaults filled in, command-line overrides applied), which is what the
results store keeps, so every result can be reproduced from its own file.

Every table is declared once, in :mod:`edmd.schema` (keys, types, bounds, defaults,
canonical order, the docs' table of keys). Engine tables (``[lammps]``) are declared by the
layer that owns the engine and registered there; they are validated when the scene loads
and kept as written (``scene.engines``, ``scene.lammps``). The ``[restitution]`` table is
validated by :meth:`edmd.Restitution.from_mapping` and kept as the raw mapping.

:meth:`Scene.varied` is the one way to vary a scene (the CLI's overrides, the sweep's grid,
the demo's LAMMPS leg): the changed tables are written back to plain data and the whole
scene is parsed again, so a variant is validated exactly as a file is.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from . import schema as _schema
from .restitution import Restitution
from .schema import SceneError, show

try:  # Python 3.11+
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as _toml

__all__ = [
    "SceneError",
    "Scene",
    "SystemSpec",
    "PreparationSpec",
    "TappingSpec",
    "SettlingSpec",
    "EnsembleSpec",
    "TrajectorySpec",
    "SnapshotSpec",
    "replica_seed",
    "replica_seeds",
]


# --------------------------------------------------------------------------- spec tree
# One frozen dataclass per table, its fields the table's declared keys (edmd.schema).
SystemSpec = _schema.SYSTEM.spec_class("SystemSpec")
PreparationSpec = _schema.PREPARATION.spec_class("PreparationSpec")
TappingSpec = _schema.TAPPING.spec_class("TappingSpec")
EnsembleSpec = _schema.ENSEMBLE.spec_class("EnsembleSpec")
TrajectorySpec = _schema.TRAJECTORY.spec_class(
    "TrajectorySpec",
    """The single long trajectory of the ergodicity test.

    The trajectory system is the prepared bed of ensemble replica ``replica``
    (default 0): same seed, so its first taps coincide with that replica's.
    ``burn_in`` taps are stored with the trajectory; the analysis skips them.
    ``amplitudes`` None: every tapping amplitude.
    """)
SnapshotSpec = _schema.SNAPSHOTS.spec_class("SnapshotSpec")


@dataclass(frozen=True)
class SettlingSpec:
    """When a tap's packing counts as settled (edmd.settling, docs/settling.md).

    ``rule``: ``"converged"`` (default), ``"sleep"`` or ``"fixed"``; ``params``: the keys
    that apply to the rule, defaults filled in (edmd.schema.SETTLING declares them).
    ``[tapping] interval`` is the cap of the first two; a tap that reaches it unsettled is
    recorded as such.
    """

    rule: str
    params: Mapping[str, float]

    __hash__ = None


_SPECS = {"system": SystemSpec, "preparation": PreparationSpec, "tapping": TappingSpec,
          "ensemble": EnsembleSpec, "trajectory": TrajectorySpec, "snapshots": SnapshotSpec}


@dataclass(frozen=True, eq=True)
class Scene:
    """One parsed, validated scene (a frozen tree of specs).

    ``engines``: the registered engine tables the scene has (name -> the table as written,
    validated when the scene loaded).
    """

    system: SystemSpec
    restitution: Mapping[str, Any]
    preparation: PreparationSpec
    tapping: TappingSpec
    ensemble: EnsembleSpec
    settling: SettlingSpec
    trajectory: TrajectorySpec | None = None
    snapshots: SnapshotSpec | None = None
    engines: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    name: str | None = None
    description: str | None = None
    source: str = field(default="<string>", compare=False)

    __hash__ = None  # holds mappings; compare with ==

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | os.PathLike) -> "Scene":
        path = os.fspath(path)
        try:
            with open(path, "rb") as fh:
                raw = fh.read()
        except OSError as exc:
            raise SceneError(f"{path}: cannot read scene file: {exc.strerror or exc}") from exc
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise SceneError(f"{path}: scene file is not UTF-8 text: {exc}") from exc
        return cls.loads(text, source=path)

    @classmethod
    def loads(cls, text: str, *, source: str = "<string>") -> "Scene":
        try:
            data = _toml.loads(text)
        except _toml.TOMLDecodeError as exc:
            raise SceneError(f"{source}: malformed TOML: {exc}") from exc
        return _parse(data, source)

    # ------------------------------------------------------------------ engine tables
    @property
    def lammps(self) -> Mapping[str, Any] | None:
        """The ``[lammps]`` table as written (validated on load), or None."""
        return self.engines.get("lammps")

    def engine_table(self, name: str) -> Mapping[str, Any] | None:
        return self.engines.get(name)

    # ------------------------------------------------------------------ writing
    def _table_values(self, name: str) -> dict[str, Any] | None:
        if name == "settling":
            return {"rule": self.settling.rule, **self.settling.params}
        if name == "restitution":
            return dict(self.restitution)
        if name in _SPECS:
            spec = getattr(self, name)
            return None if spec is None else {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)}
        table = self.engines.get(name)
        return None if table is None else dict(table)

    def to_dict(self) -> dict[str, Any]:
        """The effective scene as plain TOML-able data (defaults filled in), in canonical order."""
        out: dict[str, Any] = {}
        if self.name is not None:
            out["name"] = self.name
        if self.description is not None:
            out["description"] = self.description
        for t in _schema.tables()[1:]:
            values = self._table_values(t.name)
            if values is not None:
                out[t.name] = t.canonical_values(values)
        return out

    def to_toml(self) -> str:
        """Canonical TOML of the effective scene; ``Scene.loads(s.to_toml()) == s``."""
        return _schema.dump_toml(self.to_dict())

    # ---------------------------------------------------------------- variations
    def varied(self, changes: Mapping[str, Mapping[str, Any] | None] | None = None, *,
               replace: Mapping[str, Mapping[str, Any] | None] | None = None,
               source: str | None = None) -> "Scene":
        """A new scene with some tables changed, re-validated as a file would be.

        ``changes``: table -> {key: value} merged into the table (created if absent; a value of
        None removes the key, so it takes its default), or table -> None to drop the table.
        ``replace``: table -> its whole new content (None drops it). When
        ``[tapping] amplitudes`` or ``[ensemble] replicas`` change, the subsets that follow
        them are narrowed unless the same call sets them: ``[trajectory]`` and
        ``[snapshots]`` amplitudes keep those still present (all of them if none is);
        snapshot replicas beyond the count are dropped (the table too if none is left).
        ``source`` names the variant in errors (default: ``<source> (varied)``).
        """
        data = self.to_dict()
        explicit: dict[str, set[str]] = {}
        for name, new in (replace or {}).items():
            if new is None:
                data.pop(name, None)
            else:
                data[name] = _schema.plain(new)
            explicit[name] = {"*"}
        for name, upd in (changes or {}).items():
            if upd is None:
                data.pop(name, None)
                explicit[name] = {"*"}
                continue
            table = data.setdefault(name, {})
            for k, v in upd.items():
                if v is None:
                    table.pop(k, None)
                else:
                    table[k] = _schema.plain(v)
            explicit[name] = explicit.get(name, set()) | set(upd)
        _narrow(data, self, explicit)
        return _parse(data, source or f"{self.source} (varied)")

    def with_overrides(
        self,
        *,
        replicas: int | None = None,
        taps: int | None = None,
        amplitudes: list[float] | tuple[float, ...] | None = None,
        trajectory_taps: int | None = None,
        source: str | None = None,
    ) -> "Scene":
        """The command-line overrides (``--replicas``, ``--taps``, ``--amplitudes``,
        ``--trajectory-taps``) as a :meth:`varied` scene.

        The overrides become part of the scene (and so of the stored scene text).
        """
        changes: dict[str, dict[str, Any]] = {}
        if replicas is not None:
            changes.setdefault("ensemble", {})["replicas"] = replicas
        if taps is not None:
            changes.setdefault("tapping", {})["taps"] = taps
        if amplitudes is not None:
            changes.setdefault("tapping", {})["amplitudes"] = list(amplitudes)
        if trajectory_taps is not None:
            changes["trajectory"] = {"taps": trajectory_taps}
        return self.varied(changes, source=f"{source or self.source} (with command-line overrides)")

    # --------------------------------------------------------------- derived data
    def replica_seeds(self) -> np.ndarray:
        """uint64 [replicas]: the per-replica preparation seeds (see :func:`replica_seeds`)."""
        return replica_seeds(self.ensemble.seed, self.ensemble.replicas)

    def trajectory_amplitudes(self) -> tuple[float, ...]:
        if self.trajectory is None:
            return ()
        return self.trajectory.amplitudes or self.tapping.amplitudes

    def snapshot_amplitudes(self) -> tuple[float, ...]:
        if self.snapshots is None:
            return ()
        return self.snapshots.amplitudes or self.tapping.amplitudes

    def make_settling(self):
        """The engine's settling rule object for this scene (edmd.settling)."""
        return _schema.settling_rule(self.settling.rule, self.settling.params)

    def make_restitution(self) -> Restitution:
        """The engine's Restitution object for this scene."""
        return Restitution.from_mapping(dict(self.restitution))

    @property
    def box_lengths(self) -> tuple[float, float]:
        """(Lx, Ly) of the prepared bed: the side of the cubic fluid box."""
        n, phi = self.system.n_particles, self.system.phi_initial
        side = (n * math.pi / (6.0 * phi)) ** (1.0 / 3.0)
        return (side, side)


def _narrow(data: dict[str, Any], old: Scene, explicit: Mapping[str, set]) -> None:
    """The subsets that follow ``[tapping] amplitudes`` and ``[ensemble] replicas``, narrowed."""
    amps = data.get("tapping", {}).get("amplitudes")
    if isinstance(amps, list) and amps != list(old.tapping.amplitudes):
        # A subset that no longer fits the new amplitudes is narrowed, not an error: the
        # variation states what the user wants to run now.
        for name in ("trajectory", "snapshots"):
            sub = data.get(name)
            if sub is None or "amplitudes" not in sub or explicit.get(name, set()) & {"*", "amplitudes"}:
                continue
            kept = [a for a in sub["amplitudes"] if a in amps]
            if kept:
                sub["amplitudes"] = kept
            else:
                del sub["amplitudes"]
    reps = data.get("ensemble", {}).get("replicas")
    snaps = data.get("snapshots")
    if (reps != old.ensemble.replicas and snaps is not None and "replicas" in snaps
            and not explicit.get("snapshots", set()) & {"*", "replicas"}):
        kept = [r for r in snaps["replicas"] if 0 <= r < reps] if isinstance(reps, int) else []
        if kept:
            snaps["replicas"] = kept
        else:
            del data["snapshots"]


# --------------------------------------------------------------------------- seeds
def replica_seed(seed: int, replica: int) -> int:
    """The preparation seed of one replica.

    ``np.random.SeedSequence(seed).spawn(n)[replica].generate_state(1, np.uint64)[0]``,
    computed without spawning the others: child ``i`` of a SeedSequence has
    ``spawn_key=(i,)``. Portable across platforms and numpy versions (the
    SeedSequence algorithm is frozen), and a replica's seed does not depend on
    how many replicas a run has, so ``--replicas`` only extends an ensemble.
    """
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(replica),))
    return int(ss.generate_state(1, np.uint64)[0])


def replica_seeds(seed: int, replicas: int) -> np.ndarray:
    return np.array([replica_seed(seed, r) for r in range(replicas)], dtype=np.uint64)



# --------------------------------------------------------------------------- parsing
def _parse(data: dict[str, Any], source: str) -> Scene:
    decls = _schema.tables()
    top, rest = decls[0], decls[1:]
    names = {t.name for t in rest}
    top_keys = {k.name for k in top.keys}
    unknown = sorted(k for k in data if k not in names and k not in top_keys)
    if unknown:
        raise SceneError(
            f"{source}: unknown key or table {unknown[0]!r}; known tables: "
            + ", ".join(f"[{t}]" for t in sorted(names, key=[t.name for t in rest].index)))
    head = top.read({k: v for k, v in data.items() if k in top_keys}, source)
    values: dict[str, dict[str, Any] | None] = {}
    for t in rest:
        values[t.name] = t.read(data.get(t.name, _schema._MISSING), source)
    for v in values.values():  # defaults that are another table's value
        for k, x in list((v or {}).items()):
            if isinstance(x, _schema.Ref):
                v[k] = values[x.table][x.key]
    for t in rest:
        if t.check is not None and values[t.name] is not None:
            t.check(values[t.name], _schema.TableContext(t, values, source))

    specs = {name: (None if values[name] is None else cls(**values[name])) for name, cls in _SPECS.items()}
    st = values["settling"]
    settling = SettlingSpec(rule=st["rule"],
                            params={k: st[k] for k in _schema.SETTLING.applicable(st)
                                    if k != "rule" and st[k] is not None})   # an optional key not given is absent
    engines = {t.name: data[t.name] for t in rest if t.engine is not None and t.name in data}
    return Scene(restitution=values["restitution"], settling=settling, engines=engines,
                 name=head["name"], description=head["description"], source=source, **specs)

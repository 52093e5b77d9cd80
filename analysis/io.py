"""Load volume data from the HDF5 results store, CSV or NPZ into one in-memory object.

Formats (see ``docs/analysis.md``):

* **HDF5**: a results file written by :mod:`analysis.store`.
* **CSV** (ensemble): a header row with at least ``amplitude,replica,tap,volume``
  (optional ``bulk_volume``); one row per (amplitude, replica, tap). Replicas and
  taps are integers from 0; a missing (replica, tap) cell leaves that replica
  incomplete (its row becomes NaN and is dropped, with a count, by the analyses).
  Optional trajectory CSV: ``amplitude,tap,volume`` (optional ``bulk_volume``).
* **NPZ**: ``amplitudes`` [n_A], ``volumes`` [n_A, replicas, taps+1] (NaN rows for
  incomplete replicas); optional ``bulk_volumes`` (same shape),
  ``trajectory_amplitudes`` [n_T] with ``trajectory_volumes`` [n_T, L] (trailing
  NaN = shorter trajectory) and optional ``trajectory_bulk_volumes``,
  ``trajectory_burn_in`` (scalar), ``n_particles`` (scalar), ``box_lengths`` [2].
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from analysis.store import StoreError, open_results
from analysis.resources import ResourceError, check_memory

__all__ = ["VolumeData", "load_volumes", "DataError", "MEASURES", "settling_counts", "unsettled_warnings",
           "ensemble_progress"]

MEASURES = ("volume", "bulk_volume")


class DataError(ValueError):
    """Input data that cannot be analysed; the message names the file and the problem."""


@dataclass
class VolumeData:
    """Volume data of a run, in memory.

    ``ensembles[A]``: float64 [replicas, taps+1] (NaN rows = incomplete replicas); for
    the HDF5 store a mapping that reads each amplitude from the file when accessed,
    so that only one amplitude's array need be in memory at a time;
    ``trajectories[A]``: float64 [L]; both for the chosen ``measure``.
    """

    source: str
    measure: str
    amplitudes: list
    ensembles: dict
    trajectories: dict = field(default_factory=dict)
    n_particles: int | None = None
    box_lengths: tuple | None = None
    engine: str | None = None
    engine_version: str | None = None
    scene_text: str | None = None
    trajectory_burn_in: int | None = None   # from the scene's [trajectory] burn_in, or the NPZ key
    # per amplitude, how many stored measurements the settling rule saw settle:
    # {A: {"measured": n, "unsettled": k}} (HDF5 stores whose rule records it; else empty)
    settling: dict = field(default_factory=dict)

    def packing_fraction(self, volumes):
        if not self.n_particles:
            raise DataError(f"{self.source}: n_particles unknown, cannot compute packing fractions")
        return self.n_particles * np.pi / 6.0 / np.asarray(volumes, dtype=np.float64)

    def to_npz(self, path) -> None:
        """Write this data in the NPZ format :func:`load_volumes` reads."""
        amps = list(self.amplitudes)
        R = max(v.shape[0] for v in self.ensembles.values())
        T = max(v.shape[1] for v in self.ensembles.values())
        vol = np.full((len(amps), R, T), np.nan)
        for i, a in enumerate(amps):
            e = self.ensembles[a]
            vol[i, : e.shape[0], : e.shape[1]] = e
        out = {"amplitudes": np.asarray(amps, dtype=np.float64), "volumes": vol}
        if self.trajectories:
            ta = sorted(self.trajectories)
            L = max(self.trajectories[a].size for a in ta)
            tv = np.full((len(ta), L), np.nan)
            for i, a in enumerate(ta):
                tv[i, : self.trajectories[a].size] = self.trajectories[a]
            out["trajectory_amplitudes"] = np.asarray(ta, dtype=np.float64)
            out["trajectory_volumes"] = tv
        if self.n_particles:
            out["n_particles"] = np.int64(self.n_particles)
        if self.box_lengths:
            out["box_lengths"] = np.asarray(self.box_lengths, dtype=np.float64)
        if self.trajectory_burn_in is not None:
            out["trajectory_burn_in"] = np.int64(self.trajectory_burn_in)
        np.savez(path, **out)


def load_volumes(path, *, measure: str = "volume", trajectory_csv=None,
                 n_particles: int | None = None, common_replicas: bool = False) -> VolumeData:
    """Load an HDF5 results store, an ensemble CSV (+ optional trajectory CSV) or an NPZ.

    ``measure``: "volume" (the paper's V = Lx Ly (max z + 1/2)) or "bulk_volume".
    ``n_particles`` supplies N for CSV/NPZ data without it (phi is only reported when known).
    ``common_replicas`` (HDF5 only): a replica incomplete at any amplitude reads as incomplete
    (NaN) at all of them, so every amplitude is analysed on the same replicas.
    """
    if measure not in MEASURES:
        raise DataError(f"measure must be one of {MEASURES}, got {measure!r}")
    p = Path(path)
    if not p.exists():
        raise DataError(f"data file {p} does not exist")
    suffix = p.suffix.lower()
    with open(p, "rb") as fh:
        magic = fh.read(8)
    if common_replicas and magic != b"\x89HDF\r\n\x1a\n":
        raise DataError(f"{p}: --common-replicas needs an HDF5 results file (it reads which replicas finished)")
    if magic == b"\x89HDF\r\n\x1a\n":
        data = _load_store(p, measure, common_replicas)
    elif suffix == ".npz" or magic[:2] == b"PK":
        data = _load_npz(p, measure)
    elif suffix in (".csv", ".txt"):
        data = _load_csv(p, measure)
    else:
        raise DataError(f"{p}: unknown data format (expected an HDF5 results file, .csv or .npz)")
    if trajectory_csv is not None:
        data.trajectories.update(_load_trajectory_csv(Path(trajectory_csv), measure))
    if n_particles is not None:
        if isinstance(n_particles, bool) or int(n_particles) != n_particles or n_particles < 1:
            raise DataError(f"n_particles must be a positive integer (spheres per packing), got {n_particles!r}")
        if data.n_particles and int(n_particles) != data.n_particles:
            raise DataError(f"{p}: n_particles={n_particles} given but the file says {data.n_particles}")
        data.n_particles = int(n_particles)
    if not data.amplitudes:
        raise DataError(f"{p}: no ensemble data")
    return data


def _load_store(p: Path, measure: str, common_replicas: bool = False) -> VolumeData:

    try:
        r = open_results(p)
    except StoreError as exc:
        raise DataError(str(exc)) from None
    get = r.volumes if measure == "volume" else r.bulk_volumes
    if common_replicas:
        everywhere = np.logical_and.reduce([r.completed(a) for a in r.amplitudes])
        read = get

        def get(a):
            v = np.array(read(a), dtype=np.float64)
            v[~everywhere] = np.nan
            return v
    ens = _LazyEnsembles(r.amplitudes, get)
    trajs = {}
    for a in r.trajectory_amplitudes:
        t = r.trajectory(a)["volumes" if measure == "volume" else "bulk_volumes"]
        if t.size:
            trajs[a] = t
    settling = settling_counts(r)
    return VolumeData(source=str(p), measure=measure, amplitudes=list(r.amplitudes), ensembles=ens,
                      trajectories=trajs, n_particles=r.n_particles, box_lengths=r.box_lengths,
                      engine=r.engine, engine_version=r.engine_version, scene_text=r.scene_text,
                      trajectory_burn_in=_scene_burn_in(r.scene_text), settling=settling)


def settling_counts(r) -> dict:
    """{A: {"measured": n, "unsettled": k}} of an open results store, from the completed
    replicas' measurements: the settled flag the EDMD settling rule records per tap; for a
    soft-sphere leg that ends each interval at rest (its engine table in the metadata says
    ``settle = "kinetic_energy"``), a tap whose kinetic energy per sphere is still at or above
    the table's ``settle_kinetic_energy`` reached the interval cap unsettled (the prepared bed,
    tap 0, is not a measurement of the leg's). {} when the store records neither."""
    settling = {}
    if "settled" in r.extra_names:
        for a in r.amplitudes:
            ok = r.extra(a, "settled")[r.completed(a)]
            settling[a] = {"measured": int(ok.size), "unsettled": int(np.count_nonzero(ok == 0))}
        return settling
    table = (r.metadata or {}).get(r.engine)
    if isinstance(table, dict) and table.get("settle") == "kinetic_energy" and table.get("settle_kinetic_energy"):
        bound = float(table["settle_kinetic_energy"])
        for a in r.amplitudes:
            ke = r.kinetic_energy(a)[r.completed(a), 1:] / r.n_particles
            settling[a] = {"measured": int(ke.size), "unsettled": int(np.count_nonzero(~(ke < bound)))}
    return settling


def ensemble_progress(r) -> dict:
    """How far an open results store's ensemble is: ``units`` completed of ``units_total``
    (amplitudes x replicas), their ``taps`` and ``events`` (engine events or timesteps, tap 0
    excluded: the prepared bed), and the store's ``created`` time (which names it: a store
    recreated with --force is another)."""
    units = events = 0
    for a in r.amplitudes:
        done = r.completed(a)
        units += int(done.sum())
        events += int(r.events(a)[done, 1:].sum())
    return {"units": units, "units_total": len(r.amplitudes) * r.replicas, "taps": units * r.taps,
            "events": events, "created": str(r.created)}


def unsettled_warnings(settling: dict, who: str = "") -> list[str]:
    """One warning per amplitude with measurements the settling rule did not see settle."""
    pre = f"{who}: " if who else ""
    return [f"{pre}A={a:g}: {c['unsettled']} of {c['measured']} measurements reached the interval cap "
            "before the settling rule saw the packing settle: those beds were measured unsettled "
            "(raise [tapping] interval; docs/settling.md)"
            for a, c in sorted(settling.items()) if c["unsettled"]]


class _LazyEnsembles(Mapping):
    """Amplitude -> volumes read from the store on each access (one amplitude in memory at a time)."""

    def __init__(self, amplitudes, getter):
        self._amps = list(amplitudes)
        self._get = getter

    def __getitem__(self, a):
        if a not in self._amps:
            raise KeyError(a)
        return self._get(a)

    def __iter__(self):
        return iter(self._amps)

    def __len__(self):
        return len(self._amps)

    def __repr__(self):
        return f"<ensembles read on access: amplitudes {self._amps}>"


def _scene_burn_in(text: str) -> int | None:
    """``[trajectory] burn_in`` of a TOML scene text, if it has one (else None)."""
    try:
        try:
            import tomllib
        except ImportError:  # Python 3.10
            import tomli as tomllib
        value = tomllib.loads(text).get("trajectory", {}).get("burn_in")
    except Exception:  # noqa: BLE001 - not TOML, or no TOML parser: no burn-in information
        return None
    return int(value) if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def _load_npz(p: Path, measure: str) -> VolumeData:
    try:
        z = np.load(p, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - any failure to read is the file's problem
        raise DataError(f"{p}: cannot read as NPZ: {exc}") from None
    with z:
        keys = set(z.files)
        vkey = "volumes" if measure == "volume" else "bulk_volumes"
        for need in ("amplitudes", vkey):
            if need not in keys:
                raise DataError(f"{p}: NPZ has no array {need!r} (has {sorted(keys)})")
        amps = _npz_numbers(p, z, "amplitudes").reshape(-1)
        bad = ~np.isfinite(amps) | (amps < 0)
        if bad.any():
            raise DataError(f"{p}: NPZ 'amplitudes'[{int(np.argmax(bad))}] = {amps[bad][0]!r}: amplitudes "
                            "must be finite numbers >= 0")
        vol = _npz_numbers(p, z, vkey)
        if vol.ndim != 3 or vol.shape[0] != amps.size:
            raise DataError(f"{p}: {vkey} must have shape [n_amplitudes={amps.size}, replicas, taps+1], "
                            f"got {vol.shape}")
        if len(set(amps.tolist())) != amps.size:
            raise DataError(f"{p}: duplicate amplitudes {amps.tolist()}")
        ens = {float(a): vol[i] for i, a in enumerate(amps)}
        trajs = {}
        tkey = "trajectory_volumes" if measure == "volume" else "trajectory_bulk_volumes"
        if "trajectory_amplitudes" in keys:
            ta = _npz_numbers(p, z, "trajectory_amplitudes").reshape(-1)
            if not np.all(np.isfinite(ta)):
                raise DataError(f"{p}: NPZ 'trajectory_amplitudes' must be finite numbers, got {ta.tolist()}")
            if tkey not in keys:
                raise DataError(f"{p}: NPZ has trajectory_amplitudes but no {tkey!r}")
            tv = _npz_numbers(p, z, tkey)
            if tv.ndim != 2 or tv.shape[0] != ta.size:
                raise DataError(f"{p}: {tkey} must have shape [n_trajectories={ta.size}, taps], got {tv.shape}")
            for i, a in enumerate(ta):
                row = tv[i]
                finite = np.flatnonzero(np.isfinite(row))
                L = int(finite[-1]) + 1 if finite.size else 0
                trajs[float(a)] = row[:L].copy()
        n = int(_npz_numbers(p, z, "n_particles")) if "n_particles" in keys else None
        if n is not None and n < 1:
            raise DataError(f"{p}: NPZ 'n_particles' must be a positive integer, got {n}")
        box = tuple(float(x) for x in z["box_lengths"]) if "box_lengths" in keys else None
        burn = int(z["trajectory_burn_in"]) if "trajectory_burn_in" in keys else None
    return VolumeData(source=str(p), measure=measure, amplitudes=sorted(ens), ensembles=ens,
                      trajectories=trajs, n_particles=n, box_lengths=box, trajectory_burn_in=burn)


def _npz_numbers(p: Path, z, key: str) -> np.ndarray:
    """The NPZ array ``key`` as float64, or a DataError naming the file and the key."""
    raw = z[key]
    if raw.dtype.kind not in "biuf":
        raise DataError(f"{p}: NPZ array {key!r} must hold numbers, got dtype {raw.dtype} "
                        f"(e.g. {raw.reshape(-1)[:1].tolist()})")
    return np.asarray(raw, dtype=np.float64)


def _check_grid(p: Path, a: float, n_rows: int, R: int, T: int, what: str = "replica") -> None:
    """A CSV's (replica x tap) grid is sized by its largest indices: refuse an absurd one
    (one replica index of 1e9) before allocating it, with the estimate."""

    try:
        check_memory(8.0 * R * T * 3, f"{p}: amplitude {a:g}: the grid of {R} {what}s x {T} taps "
                     f"(the largest indices; the file has {n_rows} rows for it)",
                     f"{what}s and taps are numbered 0, 1, 2, ...: renumber them")
    except ResourceError as exc:
        raise DataError(str(exc)) from None


def _read_csv_columns(p: Path, required: tuple, value: str) -> dict[str, np.ndarray]:
    try:
        with open(p, newline="") as fh:
            header = next(csv.reader(fh), None)
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{p}: cannot read as CSV: {exc}") from None
    if not header:
        raise DataError(f"{p}: empty CSV (expected a header with columns {', '.join(required)})")
    cols = [h.strip().lower() for h in header]
    need = tuple(required) + (value,)
    missing = [c for c in need if c not in cols]
    if missing:
        raise DataError(f"{p}: CSV is missing column(s) {missing}; it has {cols}, "
                        f"expected {', '.join(need)}")
    idx = [cols.index(c) for c in need]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "no data": reported below
            arr = np.loadtxt(p, delimiter=",", skiprows=1, usecols=idx, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise DataError(f"{p}: bad CSV value: {exc}") from None
    if arr.shape[0] == 0:
        raise DataError(f"{p}: CSV has a header but no rows")
    out = {c: arr[:, k] for k, c in enumerate(need)}
    for c in required:
        if c == "amplitude":
            continue
        col = out[c]
        if not np.all(np.isfinite(col)) or np.any(col != np.round(col)) or np.any(col < 0):
            bad = int(np.flatnonzero(~np.isfinite(col) | (col != np.round(col)) | (col < 0))[0])
            raise DataError(f"{p}: column {c!r} must hold non-negative integers (row {bad + 2})")
    bad = ~np.isfinite(out[value])
    if bad.any():
        raise DataError(f"{p}: column {value!r} is not finite at row {int(np.argmax(bad)) + 2}")
    if not np.all(np.isfinite(out["amplitude"])):
        raise DataError(f"{p}: column 'amplitude' is not finite at row {int(np.argmax(~np.isfinite(out['amplitude']))) + 2}")
    return out


def _load_csv(p: Path, measure: str) -> VolumeData:
    c = _read_csv_columns(p, ("amplitude", "replica", "tap"), measure)
    ens = {}
    for a in np.unique(c["amplitude"]):
        sel = c["amplitude"] == a
        r = c["replica"][sel].astype(np.int64)
        t = c["tap"][sel].astype(np.int64)
        v = c[measure][sel]
        R, T = int(r.max()) + 1, int(t.max()) + 1
        _check_grid(p, float(a), int(sel.sum()), R, T)
        flat = r * T + t
        if np.unique(flat).size != flat.size:
            dup = flat[np.flatnonzero(np.diff(np.sort(flat)) == 0)[0]]
            raise DataError(f"{p}: duplicate row for amplitude {a}, replica {dup // T}, tap {dup % T}")
        grid = np.full((R, T), np.nan)
        grid[r, t] = v
        grid[np.isnan(grid).any(axis=1)] = np.nan  # a replica missing any tap is incomplete
        ens[float(a)] = grid
    return VolumeData(source=str(p), measure=measure, amplitudes=sorted(ens), ensembles=ens)


def _load_trajectory_csv(p: Path, measure: str) -> dict:
    if not p.exists():
        raise DataError(f"trajectory file {p} does not exist")
    c = _read_csv_columns(p, ("amplitude", "tap"), measure)
    out = {}
    for a in np.unique(c["amplitude"]):
        sel = c["amplitude"] == a
        t = c["tap"][sel].astype(np.int64)
        order = np.argsort(t)
        t = t[order]
        if not np.array_equal(t, np.arange(t.size)):
            gap = int(np.flatnonzero(t != np.arange(t.size))[0])
            raise DataError(f"{p}: trajectory at amplitude {a} must have taps 0..L-1 once each "
                            f"(problem at tap {gap})")
        out[float(a)] = c[measure][sel][order]
    return out

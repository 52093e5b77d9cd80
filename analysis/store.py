"""The HDF5 results store: schema owner, crash-safe writer, read-only reader.

The schema is documented in ``docs/results-store.md``. The rules that make a
SIGKILLed run leave a file that opens, and that resume can continue:

* One writer (the parent process), enforced by an exclusive ``flock`` on the
  sidecar ``.NAME.lock`` held from before the first write to ``close()``. Readers
  open without any locking so a live run can be inspected.
* ``force`` over an existing file builds the new file as a temporary file and
  moves it over the old one only at ``close()``; ``abandon()`` deletes it.
* Every row, trajectory row, checkpoint slot and the header carry a BLAKE2b
  checksum (schema 2), checked by every reader and by resume.
* Every group, dataset and attribute is created by :meth:`ResultsStore.create`,
  in a temporary file beside the target that is closed and then moved into
  place with ``os.replace``. Datasets are contiguous and written in full at
  creation (NaN for floats, 0 / False for integers and flags), with HDF5's
  default (earliest) file format: no superblock "open for write" flag.
* After creation only raw data of those preallocated datasets is written. No
  attribute, dataset or size ever changes, so the file's metadata is the one
  written, closed and flushed at creation.
* A replica row is written first, then its ``completed`` flag, then the file is
  flushed. A row whose flag is not set is treated as absent by the reader.
* A trajectory checkpoint is double-buffered: the chunk's rows and the
  checkpoint go to the slot that is *not* currently valid, the file is flushed,
  then the two-integer ``commit`` record (valid slot, rows written) is updated
  and flushed. A kill at any point leaves the previous commit valid.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import hashlib
import json
import math
import os
import shutil
import socket
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import h5py
import numpy as np

__all__ = [
    "ResultsStore",
    "Results",
    "StoreError",
    "StoreBusy",
    "StoreIOError",
    "StoreCorrupt",
    "open_results",
    "verify",
    "amplitude_key",
    "SCHEMA_NAME",
    "SCHEMA_VERSION",
    "PER_TAP_FIELDS",
    "DEFAULT_CHECKPOINT_FIELDS",
    "UNITS",
    "ATTRIBUTE_UNITS",
]

SCHEMA_NAME = "tapsuite-results"
SCHEMA_VERSION = 2
#: Versions this reader opens. Version 1 files have no checksums: readers check only that
#: completed rows are finite (docs/results-store.md, "Integrity").
READABLE_VERSIONS = (1, 2)

#: Per-tap arrays every replica row and every trajectory row carries.
PER_TAP_FIELDS = ("volumes", "bulk_volumes", "kinetic_energy", "events")

#: Trajectory checkpoint arrays: name -> (shape with "N" for n_particles, dtype).
DEFAULT_CHECKPOINT_FIELDS: dict[str, tuple[tuple, str]] = {
    "positions": (("N", 3), "float64"),
    "velocities": (("N", 3), "float64"),
    "last_collision": (("N",), "float64"),
    "time": ((), "float64"),
}

#: Units of the stored quantities, written as each dataset's ``units`` attribute (and its
#: ``description``): the engine's units are the sphere diameter a, the sphere mass m and
#: gravity g, so lengths are in a, times in sqrt(a/g), velocities and tap amplitudes in
#: sqrt(g a) (a tap adds A sqrt(g a) to v_z), energies in m g a. "1" marks a count or a flag.
UNITS: dict[str, tuple[str, str]] = {
    "volumes": ("a^3", "V = Lx Ly (max z + 1/2): the floor area times the top sphere's top, per measurement"),
    "bulk_volumes": ("a^3", "the bulk volume Lx Ly 2<z>, per measurement"),
    "kinetic_energy": ("m g a", "the total kinetic energy of all spheres (not per sphere) at the measurement"),
    "events": ("1", "events (EDMD) or timesteps (LAMMPS) in the interval before the measurement"),
    "completed": ("1", "1: the replica's row is written and verified"),
    "checksums": ("1", "BLAKE2b-64 checksums of the rows (docs/results-store.md)"),
    "checkpoint_checksums": ("1", "BLAKE2b-64 checksums of the two checkpoint slots"),
    "commit": ("1", "(valid checkpoint slot or -1, committed rows)"),
    "seeds": ("1", "per-replica seeds"),
    # extra per-tap fields the runners declare
    "settle_times": ("sqrt(a/g)", "time from the tap to the measurement (the settling rule's, at most the interval)"),
    "settled": ("1", "1: the settling rule saw the packing settle; 0: the interval cap came first"),
    "max_overlap": ("a", "largest overlap (pair or wall) during the interval (LAMMPS soft spheres)"),
    "tapped": ("1", "spheres that received the tap (LAMMPS)"),
    # trajectory checkpoint fields
    "positions": ("a", "sphere centres (x, y, z); z from the wall"),
    "velocities": ("sqrt(g a)", "sphere velocities"),
    "last_collision": ("sqrt(a/g)", "time of each sphere's last collision"),
    "time": ("sqrt(a/g)", "simulation time"),
    "box": ("a", "box (Lx, Ly, Lz); NaN = open (no z extent)"),
    "asleep": ("1", "1: the sphere sleeps (sleeping-sphere rule)"),
}
#: Units of the root attributes and of each amplitude group's ``amplitude`` attribute (an
#: attribute cannot carry attributes: they are in the root's ``units_json``).
ATTRIBUTE_UNITS = {"box_lengths": "a", "amplitudes": "sqrt(g a)", "amplitude": "sqrt(g a)",
                   "n_particles": "1", "replicas": "1", "taps": "1"}


def _label(ds: h5py.Dataset, name: str) -> None:
    """The dataset's ``units`` and ``description`` attributes (:data:`UNITS`), at creation."""
    if name in UNITS:
        units, text = UNITS[name]
        ds.attrs["units"] = units
        ds.attrs["description"] = text


_ROW_BLOCK = 4096  # rows written per slab when preallocating large datasets


class StoreError(Exception):
    """A results file that is missing, malformed, or used inconsistently."""


class StoreBusy(StoreError):
    """Another live process holds the file's writer lock."""


class StoreIOError(StoreError):
    """The operating system refused a read or write (disk full, permissions, I/O error)."""


class StoreCorrupt(StoreError):
    """Stored data fail their checksum (or are not finite where a row is flagged complete)."""


# ====================================================================== file rules
def _lock_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.lock")


def _temp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def _os_error(path: Path, exc: BaseException, doing: str) -> StoreIOError:
    """An OSError as a message naming the file, the cause and what to do."""
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code is None and "errno = 28" in text:
        code = errno.ENOSPC
    if code == errno.ENOSPC or "No space left" in text:
        cause, todo = "no space left on the device", "free space (or choose another -o) and run again"
    elif code in (errno.EACCES, errno.EPERM, errno.EROFS) or "Permission denied" in text:
        cause, todo = "permission denied", "choose a writable location with -o"
    else:
        cause, todo = (getattr(exc, "strerror", None) or text.splitlines()[0] if text else type(exc).__name__), \
            "check the file system and run again"
    return StoreIOError(f"{path}: cannot {doing}: {cause}; {todo}")


class _WriterLock:
    """One writer per results file: ``fcntl.flock`` on the sidecar ``.NAME.lock``.

    The kernel drops a flock when its holder dies (SIGKILL included), so a lock file
    left by a dead process is simply taken over. The lock file names its holder (pid,
    host, start time) for the refusal message; it is removed on release, and a taker
    re-checks after locking that the path still names the file it locked (the
    standard unlink-while-locked race).
    """

    def __init__(self, path: Path):
        self.path = path
        self.lock_path = _lock_path(path)
        self.fd: int | None = None

    def acquire(self) -> "_WriterLock":
        while True:
            try:
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise _os_error(self.path, exc, f"create its lock file {self.lock_path.name}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = b""
                for _ in range(20):  # the holder writes its name just after locking
                    holder = os.pread(fd, 4096, 0).strip()
                    if holder:
                        break
                    _sleep(0.005)
                os.close(fd)
                who = holder.decode("utf-8", "replace") or "a process that has not yet written its pid"
                raise StoreBusy(f"{self.path} is being written by another process ({who}); "
                                "only one writer per file: wait for it to finish (or stop it), "
                                "or write to another -o") from None
            try:
                same = os.stat(self.lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # released and removed between our open and our flock: start again
                os.close(fd)
                continue
            info = (f"pid {os.getpid()} on {socket.gethostname()} since "
                    f"{_dt.datetime.now().isoformat(timespec='seconds')}\n")
            os.ftruncate(fd, 0)
            os.pwrite(fd, info.encode(), 0)
            self.fd = fd
            return self

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.unlink(self.lock_path)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None


def _sleep(seconds: float) -> None:
    import time
    time.sleep(seconds)


def _clean_stale_temps(path: Path) -> None:
    """Remove ``.NAME.tmp-*`` left by killed writers (call with the writer lock held:
    every temp file of this name then belongs to a dead or finished writer)."""
    try:
        for p in path.parent.glob(f".{path.name}.tmp-*"):
            try:
                p.unlink()
            except OSError:
                pass
    except OSError:
        pass


def _discard(h5, tmp: Path, lock) -> None:
    """A creation or replacement that failed: close its HDF5 file, drop its temp file, unlock."""
    if h5 is not None:
        _abandon_h5(h5)
    try:
        tmp.unlink()
    except OSError:
        pass
    lock.release()


def _abandon_h5(h5) -> None:
    """Close an h5py file that is being thrown away, even on a full disk.

    HDF5 flushes its metadata cache on close; if the disk is full that fails, the file
    stays open inside the library; worse, h5py objects released later fail in their
    ``__dealloc__`` ("Exception ignored ... No space left on device") and leave dangling
    entries that crash the interpreter at exit (the exit status 139 of issue 14). So this
    must run while the failed write's objects are still alive (inside the ``except``):
    the file's descriptor is pointed at /dev/null (the file is being deleted anyway), so
    the close's writes succeed, every object is released cleanly, and the objects freed
    afterwards are already invalid.
    """
    try:  # the file is thrown away: let HDF5's last writes go to /dev/null, where they succeed
        fd = h5.id.get_vfd_handle()
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, fd)
        finally:
            os.close(null)
    except Exception:  # noqa: BLE001 - best effort on the way out
        pass
    _close_twice(h5)


def _close_twice(h5) -> bool:
    """h5py may fail a close once (a full disk) and succeed on a retry: True if it closed."""
    for _ in range(2):
        try:
            h5.close()
            return True
        except Exception:  # noqa: BLE001
            pass
    return False


_UNCLOSED: list = []  # h5py files the library could not close (disk full): see unclosed_files()


def _abandon_h5_keep(h5) -> None:
    """Close a results file whose close failed (it must not be truncated: it holds data)."""
    if not _close_twice(h5):
        _UNCLOSED.append(h5)


def unclosed_files() -> list[str]:
    """Files HDF5 could not close (a full disk while closing). A process that has any
    should end with ``os._exit`` after its message: HDF5's own exit handler would try to
    flush them again and can crash (the ``tapsuite`` command does this)."""
    out = []
    for h5 in _UNCLOSED:
        try:
            out.append(h5.filename)
        except Exception:  # noqa: BLE001
            out.append("<unknown>")
    return out


def _estimate_bytes(amps, replicas, taps, n_extra, trajs, ckpt, n_particles) -> int:
    """Bytes of the preallocated datasets plus a margin for HDF5's metadata."""
    per_row = (taps + 1) * 8 * (4 + n_extra) + 8 * (4 + n_extra) + 1
    total = len(amps) * replicas * per_row
    ck = 0
    for shp, dt in ckpt.values():
        n = 1
        for x in shp:
            n *= n_particles if x == "N" else int(x)
        ck += 2 * n * np.dtype(dt).itemsize
    for t in trajs.values():
        total += (t + 1) * 8 * 5 + ck + 64
    return int(total + 64 * 1024 + 8 * 1024 * (len(amps) * (6 + n_extra) + len(trajs) * 12))


# ====================================================================== checksums
def _digest(tag: str, *arrays) -> int:
    """64-bit BLAKE2b of a tag (what and where) and the arrays' little-endian bytes; never 0
    (0 marks "not written")."""
    h = hashlib.blake2b(digest_size=8, person=b"tapsuite")
    h.update(tag.encode())
    for a in arrays:
        a = np.asarray(a)
        h.update(np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).tobytes())
    return int.from_bytes(h.digest(), "little") or 1


def _row_tag(key: str, replica: int, name: str) -> str:
    return f"ensemble/{key}/{replica}/{name}"


def _traj_tag(key: str, row: int) -> str:
    return f"trajectory/{key}/{row}"


def _ckpt_digest(key: str, slot: int, fields: Mapping[str, np.ndarray]) -> int:
    return _digest(f"checkpoint/{key}/{slot}/" + ",".join(sorted(fields)), *(fields[k] for k in sorted(fields)))


_HEADER_ATTRS = ("schema", "schema_version", "engine", "engine_version", "created", "replicas", "taps",
                 "n_particles", "box_lengths", "amplitudes", "extra_per_tap_json", "checkpoint_fields_json")


def _header_digest(h5: h5py.File) -> int:
    attrs = []
    for k in _HEADER_ATTRS:
        v = h5.attrs[k]
        attrs.append(f"{k}={np.asarray(v).tolist()!r}")
    return _digest("header|" + "|".join(attrs) + "|" + _read_str(h5["scene_text"]) + "|"
                   + _read_str(h5["metadata_json"]), np.asarray(h5["seeds"][...], dtype=np.uint64))


def _traj_row_digests(key: str, start: int, rows: Mapping[str, np.ndarray]) -> np.ndarray:
    n = len(rows["volumes"])
    return np.array([_digest(_traj_tag(key, start + i), *(np.asarray(rows[f][i]) for f in PER_TAP_FIELDS))
                     for i in range(n)], dtype=np.uint64)


def amplitude_key(amplitude: float) -> str:
    """The exact, stable group name of an amplitude: ``"A=" + repr(float(A))``."""
    a = float(amplitude)
    if not math.isfinite(a):
        raise StoreError(f"amplitude must be finite, got {amplitude!r}")
    return "A=" + repr(a)


def _first_difference(a: str, b: str) -> str:
    la, lb = a.splitlines(), b.splitlines()
    for i in range(max(len(la), len(lb))):
        x = la[i] if i < len(la) else "<end of text>"
        y = lb[i] if i < len(lb) else "<end of text>"
        if x != y:
            return f"line {i + 1}: stored {x!r}, given {y!r}"
    return "texts differ only in line endings or trailing whitespace"


def _check_names(names: Iterable[str], what: str) -> tuple[str, ...]:
    out = tuple(names)
    for n in out:
        if not isinstance(n, str) or not n.isidentifier():
            raise StoreError(f"{what} name {n!r} must be a Python identifier")
        if n in PER_TAP_FIELDS:
            raise StoreError(f"{what} name {n!r} clashes with a built-in per-tap field")
    if len(set(out)) != len(out):
        raise StoreError(f"{what} names must be unique, got {out}")
    return out


def _kept(keep: list | None, obj):
    if keep is not None:
        keep.append(obj)
    return obj


def _prealloc(group: h5py.Group, name: str, shape: tuple, dtype, fill, keep: list | None = None) -> h5py.Dataset:
    """A contiguous dataset written in full with ``fill`` (storage allocated now).

    ``keep`` collects the new object: during creation nothing may be released before
    the file is closed, since releasing an object can write, and a write that fails in
    h5py's ``__dealloc__`` is the crash of a full disk (see :func:`_abandon_h5`).
    """
    ds = _kept(keep, group.create_dataset(
        name, shape=shape, dtype=dtype, fillvalue=fill, track_times=False
    ))
    if len(shape) == 0:
        ds[()] = fill
    elif shape[0] > 0:
        row = np.full((min(shape[0], _ROW_BLOCK),) + tuple(shape[1:]), fill, dtype=dtype)
        for s in range(0, shape[0], _ROW_BLOCK):
            e = min(shape[0], s + _ROW_BLOCK)
            ds[s:e] = row[: e - s]
    return ds


def _str_dataset(group: h5py.Group, keep: list | None, name: str, text: str) -> None:
    _kept(keep, group.create_dataset(
        name, data=text, dtype=h5py.string_dtype("utf-8"), track_times=False
    ))


def _read_str(ds: h5py.Dataset) -> str:
    return ds.asstr()[()]


def _validate_amplitudes(amplitudes) -> list[float]:
    amps = [float(a) for a in amplitudes]
    if not amps:
        raise StoreError("amplitudes must not be empty")
    keys = [amplitude_key(a) for a in amps]
    if len(set(keys)) != len(keys):
        raise StoreError(f"amplitudes must be distinct, got {amps}")
    return amps


class ResultsStore:
    """Writer for one run's results file (the parent process is the only writer).

    Use :meth:`create` for a new run and :meth:`open_for_resume` to continue
    one; do not call the constructor directly.
    """

    def __init__(self, path: Path, h5: h5py.File):
        self.path = Path(path)
        self._h5 = h5
        self._lock: _WriterLock | None = None
        self._pending: Path | None = None  # the temp file that replaces ``path`` at close()
        #: Messages about stored rows that failed verification when the file was reopened
        #: for resume and were marked incomplete (so they are recomputed).
        self.repaired: list[str] = []
        root = h5.attrs
        self.schema_version = int(root["schema_version"])
        self._checksums = self.schema_version >= 2
        self.engine = str(root["engine"])
        self.engine_version = str(root["engine_version"])
        self.replicas = int(root["replicas"])
        self.taps = int(root["taps"])
        self.n_particles = int(root["n_particles"])
        self.box_lengths = tuple(float(x) for x in root["box_lengths"])
        self.extra_per_tap = tuple(json.loads(str(root["extra_per_tap_json"])))
        self.checkpoint_fields = {
            k: (tuple(v[0]), v[1]) for k, v in json.loads(str(root["checkpoint_fields_json"])).items()
        }
        self.amplitudes = sorted(float(g.attrs["amplitude"]) for g in h5["ensemble"].values())
        self.trajectory_amplitudes = sorted(
            float(g.attrs["amplitude"]) for g in h5["trajectory"].values()
        )

    # ------------------------------------------------------------------ creation
    @classmethod
    def create(
        cls,
        path,
        *,
        scene_text: str,
        engine: str,
        engine_version: str,
        amplitudes: list[float],
        replicas: int,
        taps: int,
        seeds: np.ndarray,
        n_particles: int,
        box_lengths: tuple,
        trajectories: Mapping[float, int] | None = None,
        extra_per_tap: tuple[str, ...] = (),
        force: bool = False,
        metadata: dict | None = None,
        checkpoint_fields: Mapping[str, tuple[tuple, str]] | None = None,
    ) -> "ResultsStore":
        """Create a results file with every dataset preallocated; return its writer.

        ``trajectories`` maps an amplitude to the number of taps of its long
        trajectory (rows = taps + 1, row 0 is the starting configuration).
        ``checkpoint_fields`` (default :data:`DEFAULT_CHECKPOINT_FIELDS`) fixes the
        names, shapes ("N" = n_particles) and dtypes of the trajectory checkpoint.
        Takes the writer lock first (:class:`StoreBusy` if another live process holds
        it). Raises :class:`StoreError` naming ``path`` if it exists and not ``force``;
        with ``force`` the writer fills a temporary file that replaces the old one at
        :meth:`close` (:meth:`abandon` keeps the old file). OS errors (a full disk)
        are :class:`StoreIOError` and leave no temporary file.
        """
        path = Path(path)
        if path.exists() and not force:
            raise StoreError(f"results file {path} already exists (pass force=True to replace it)")
        if not isinstance(scene_text, str):
            raise StoreError("scene_text must be a str")
        amps = _validate_amplitudes(amplitudes)
        replicas = int(replicas)
        taps = int(taps)
        n_particles = int(n_particles)
        if replicas < 1:
            raise StoreError(f"replicas must be >= 1, got {replicas}")
        if taps < 0:
            raise StoreError(f"taps must be >= 0, got {taps}")
        if n_particles < 1:
            raise StoreError(f"n_particles must be >= 1, got {n_particles}")
        seeds = np.asarray(seeds)
        if seeds.shape != (replicas,):
            raise StoreError(f"seeds must have shape ({replicas},), got {seeds.shape}")
        if seeds.dtype.kind not in "ui" or (seeds.dtype.kind == "i" and (seeds < 0).any()):
            raise StoreError(f"seeds must be non-negative integers, got dtype {seeds.dtype}")
        seeds = seeds.astype(np.uint64)
        box = tuple(float(x) for x in box_lengths)
        if len(box) != 2 or not all(math.isfinite(x) and x > 0 for x in box):
            raise StoreError(f"box_lengths must be (Lx, Ly) positive, got {box_lengths!r}")
        extras = _check_names(extra_per_tap, "extra_per_tap")
        trajs: dict[float, int] = {}
        for a, t in (trajectories or {}).items():
            t = int(t)
            if t < 0:
                raise StoreError(f"trajectory taps for A={a!r} must be >= 0, got {t}")
            trajs[float(a)] = t
        _validate_amplitudes(list(trajs)) if trajs else None
        ckpt = dict(checkpoint_fields or DEFAULT_CHECKPOINT_FIELDS)
        _check_names([k for k in ckpt], "checkpoint field")
        ckpt_json = {k: [list(v[0]), str(np.dtype(v[1]))] for k, v in ckpt.items()}
        try:
            meta_json = json.dumps(metadata or {}, sort_keys=True)
        except TypeError as exc:
            raise StoreError(f"metadata must be JSON-serialisable: {exc}") from None

        estimate = _estimate_bytes(amps, replicas, taps, len(extras), trajs, ckpt, n_particles)
        lock = _WriterLock(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _os_error(path, exc, "create its folder") from None
        lock.acquire()
        h5 = None
        keep: list = []  # every object created, alive until the file is closed (see _abandon_h5)
        tmp = _temp_path(path)
        try:
            if path.exists() and not force:  # checked again under the lock: two creators race
                raise StoreError(f"results file {path} already exists (pass force=True to replace it)")
            if path.is_dir():
                raise StoreError(f"results file {path} is a directory")
            _clean_stale_temps(path)
            replacing = path.exists()
            try:
                h5 = h5py.File(tmp, "w", track_order=False)
                try:  # reserve the space now: a full disk is a clean error here, not mid-write
                    os.posix_fallocate(h5.id.get_vfd_handle(), 0, estimate)
                except OSError as exc:
                    if exc.errno not in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                        raise
                r = h5.attrs
                r["schema"] = SCHEMA_NAME
                r["schema_version"] = SCHEMA_VERSION
                r["engine"] = str(engine)
                r["engine_version"] = str(engine_version)
                r["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
                r["replicas"] = replicas
                r["taps"] = taps
                r["n_particles"] = n_particles
                r["box_lengths"] = np.asarray(box, dtype=np.float64)
                r["amplitudes"] = np.asarray(sorted(amps), dtype=np.float64)
                r["extra_per_tap_json"] = json.dumps(list(extras))
                r["checkpoint_fields_json"] = json.dumps(ckpt_json)
                r["units_json"] = json.dumps(ATTRIBUTE_UNITS, sort_keys=True)
                _str_dataset(h5, keep, "scene_text", scene_text)
                keep[-1].attrs["description"] = ("the scene as the runner gave it: the canonical TOML of the "
                                                 "effective scene (file + overrides), Scene.to_toml()")
                _str_dataset(h5, keep, "metadata_json", meta_json)
                keep[-1].attrs["description"] = "JSON object: who wrote the file and how"
                keep.append(h5.create_dataset("seeds", data=seeds, track_times=False))
                _label(keep[-1], "seeds")
                ens = _kept(keep, h5.create_group("ensemble"))
                for a in sorted(amps):
                    g = _kept(keep, ens.create_group(amplitude_key(a)))
                    g.attrs["amplitude"] = a
                    shape = (replicas, taps + 1)
                    for name in ("volumes", "bulk_volumes", "kinetic_energy"):
                        _label(_prealloc(g, name, shape, np.float64, np.nan, keep=keep), name)
                    _label(_prealloc(g, "events", shape, np.int64, 0, keep=keep), "events")
                    _label(_prealloc(g, "completed", (replicas,), np.bool_, False, keep=keep), "completed")
                    _label(_prealloc(g, "checksums", (replicas, len(PER_TAP_FIELDS) + len(extras)), np.uint64, 0,
                                     keep=keep), "checksums")
                    ex = _kept(keep, g.create_group("extra"))
                    for name in extras:
                        _label(_prealloc(ex, name, shape, np.float64, np.nan, keep=keep), name)
                tr = _kept(keep, h5.create_group("trajectory"))
                for a in sorted(trajs):
                    t = trajs[a]
                    g = _kept(keep, tr.create_group(amplitude_key(a)))
                    g.attrs["amplitude"] = a
                    g.attrs["taps"] = t
                    for name in ("volumes", "bulk_volumes", "kinetic_energy"):
                        _label(_prealloc(g, name, (t + 1,), np.float64, np.nan, keep=keep), name)
                    _label(_prealloc(g, "events", (t + 1,), np.int64, 0, keep=keep), "events")
                    _label(_prealloc(g, "checksums", (t + 1,), np.uint64, 0, keep=keep), "checksums")
                    _label(_prealloc(g, "checkpoint_checksums", (2,), np.uint64, 0, keep=keep),
                           "checkpoint_checksums")
                    _prealloc(g, "commit", (2,), np.int64, 0, keep=keep)
                    _label(keep[-1], "commit")
                    keep[-1][...] = np.array([-1, 0], dtype=np.int64)  # (valid slot, rows)
                    cg = _kept(keep, g.create_group("checkpoint"))
                    for name, (shp, dt) in ckpt.items():
                        shp = tuple(n_particles if s == "N" else int(s) for s in shp)
                        fill = np.nan if np.dtype(dt).kind == "f" else 0
                        _label(_prealloc(cg, name, (2,) + shp, np.dtype(dt), fill, keep=keep), name)
                _prealloc(h5, "header_checksum", (), np.uint64, 0, keep=keep)
                keep[-1][()] = np.uint64(_header_digest(h5))
                h5.flush()
                h5.close()
                h5 = None
                keep.clear()
            except BaseException as exc:
                if h5 is not None:  # now, while the failed write's objects are still alive (see _abandon_h5)
                    _abandon_h5(h5)
                    h5 = None
                keep.clear()
                if isinstance(exc, OSError):
                    raise _os_error(path, exc, f"create it (temporary file {tmp.name}, about "
                                    f"{estimate / 1e6:.3g} MB)") from None
                raise
            if not replacing:
                try:
                    os.replace(tmp, path)
                    h5 = h5py.File(path, "r+")
                except OSError as exc:
                    raise _os_error(path, exc, "open it for writing") from None
                store = cls(path, h5)
            else:  # --force: the new run fills the temp file; close() moves it into place
                try:
                    h5 = h5py.File(tmp, "r+")
                except OSError as exc:
                    raise _os_error(path, exc, "open its temporary file for writing") from None
                store = cls(path, h5)
                store._pending = tmp
        except BaseException:
            _discard(h5, tmp, lock)
            raise
        store._lock = lock
        return store

    @classmethod
    def open_for_resume(cls, path, *, scene_text: str) -> "ResultsStore":
        """Reopen an existing results file for writing, checking it is the same scene.

        Takes the writer lock (:class:`StoreBusy` if a live process holds it), removes
        temporary files left by killed writers, and verifies every stored row before
        trusting it: a ``completed`` row that is not finite or fails its checksum is
        marked incomplete (so the runner recomputes it), a trajectory whose committed
        rows or checkpoint fail is reset to its start. :attr:`repaired` says what was
        found.
        """
        path = Path(path)
        if not path.exists():
            raise StoreError(f"cannot resume: results file {path} does not exist")
        lock = _WriterLock(path).acquire()
        h5 = None
        try:
            if not path.exists():
                raise StoreError(f"cannot resume: results file {path} does not exist")
            _clean_stale_temps(path)
            _check_schema_file(path)
            try:
                h5 = h5py.File(path, "r+")
            except OSError as exc:
                raise _os_error(path, exc, "open it for writing") from None
            stored = _read_str(h5["scene_text"])
            if stored != scene_text:
                raise StoreError(
                    f"cannot resume {path}: its scene text differs from the given scene "
                    f"(first difference at {_first_difference(stored, scene_text)})"
                )
            store = cls(path, h5)
            store._lock = lock
            store._repair()
        except BaseException:
            if h5 is not None and h5.id.valid:
                h5.close()
            lock.release()
            raise
        return store

    @classmethod
    def replace_trajectory(cls, path, amplitude: float, *, scene_text: str) -> "ResultsStore":
        """A writer for a copy of ``path`` whose trajectory at ``amplitude`` starts afresh.

        Everything else (the ensemble, the other trajectories) is kept bitwise. The copy
        is a temporary file beside ``path``; :meth:`close` moves it into place,
        :meth:`abandon` throws it away, so ``path`` is untouched until then. The stored
        scene must be ``scene_text`` (a :class:`StoreError` otherwise).
        """
        path = Path(path)
        lock = _WriterLock(path).acquire()
        h5 = None
        tmp = _temp_path(path)
        try:
            if not path.exists():
                raise StoreError(f"results file {path} does not exist")
            _clean_stale_temps(path)
            _check_schema_file(path)
            with _open_read(path) as old:
                stored = _read_str(old["scene_text"])
            if stored != scene_text:
                raise StoreError(f"cannot replace a trajectory of {path}: it holds another scene "
                                 f"(first difference at {_first_difference(stored, scene_text)})")
            try:
                shutil.copyfile(path, tmp)
                h5 = h5py.File(tmp, "r+")
            except OSError as exc:
                raise _os_error(path, exc, f"copy it to {tmp.name} to replace its trajectory") from None
            store = cls(path, h5)
            store._pending = tmp
            store._lock = lock
            try:
                store._reset_trajectory(amplitude)
                h5.flush()
            except OSError as exc:
                raise _os_error(path, exc, f"write {tmp.name}") from None
        except BaseException:
            _discard(h5, tmp, lock)
            raise
        return store

    def _reset_trajectory(self, amplitude: float) -> None:
        g = self._group("trajectory", amplitude)
        g["commit"][...] = np.array([-1, 0], dtype=np.int64)  # first: nothing is committed
        for name in ("volumes", "bulk_volumes", "kinetic_energy"):
            g[name][...] = np.nan
        g["events"][...] = 0
        if "checksums" in g:
            g["checksums"][...] = 0
            g["checkpoint_checksums"][...] = 0
        for ds in g["checkpoint"].values():
            ds[...] = np.nan if ds.dtype.kind == "f" else 0

    def _repair(self) -> None:
        """Unflag ensemble rows and reset trajectories that fail verification (resume)."""
        for a in self.amplitudes:
            g = self._group("ensemble", a)
            bad = _bad_rows(g, amplitude_key(a), self._field_names(), self._checksums)
            if bad:
                done = g["completed"]
                for r, why in bad.items():
                    done[r] = False
                    self.repaired.append(f"{self.path}: A={a!r} replica {r}: {why}; it will be recomputed")
                self._h5.flush()
        for a in self.trajectory_amplitudes:
            g = self._group("trajectory", a)
            why = _bad_trajectory(g, amplitude_key(a), self._checksums)
            if why:
                self._reset_trajectory(a)
                self._h5.flush()
                self.repaired.append(f"{self.path}: trajectory A={a!r}: {why}; it will be run again "
                                     "from its start")

    def _field_names(self) -> tuple[str, ...]:
        return PER_TAP_FIELDS + self.extra_per_tap

    @property
    def replacing(self) -> bool:
        """True while this writer fills a temporary file that replaces ``path`` at close()."""
        return self._pending is not None

    # ------------------------------------------------------------------ helpers
    def _group(self, kind: str, amplitude: float) -> h5py.Group:
        key = amplitude_key(amplitude)
        grp = self._h5[kind]
        if key not in grp:
            have = self.amplitudes if kind == "ensemble" else self.trajectory_amplitudes
            raise StoreError(
                f"{self.path}: no {kind} group for amplitude {amplitude!r} (has {have})"
            )
        return grp[key]

    def _require_open(self) -> None:
        if not self._h5 or not self._h5.id.valid:
            raise StoreError(f"results store {self.path} is closed")

    @staticmethod
    def _checked_rows(where: str, n: int, arrays: Mapping[str, Any]) -> dict[str, np.ndarray]:
        out = {}
        for name, arr in arrays.items():
            a = np.asarray(arr)
            if a.ndim != 1 or a.shape[0] != n:
                raise StoreError(f"{where}: {name} must have shape ({n},), got {a.shape}")
            if name == "events":
                if a.dtype.kind not in "iu":
                    if a.dtype.kind == "f" and np.all(np.isfinite(a)) and np.all(a == np.round(a)):
                        a = a.astype(np.int64)
                    else:
                        raise StoreError(f"{where}: events must be integers, got dtype {a.dtype}")
                a = a.astype(np.int64)
            else:
                a = a.astype(np.float64)
                bad = ~np.isfinite(a)
                if bad.any():
                    raise StoreError(
                        f"{where}: {name} is not finite at row {int(np.argmax(bad))}"
                    )
            out[name] = a
        return out

    # ------------------------------------------------------------------ ensemble
    def completed(self, amplitude: float) -> np.ndarray:
        """Boolean [replicas]: which replica rows of this amplitude are complete."""
        self._require_open()
        return np.asarray(self._group("ensemble", amplitude)["completed"][...], dtype=bool)

    def write_replica(self, amplitude: float, replica: int, *, volumes, bulk_volumes,
                      kinetic_energy, events, **extra) -> None:
        """Write one replica's row (arrays of length taps+1), then its flag, then flush."""
        self._require_open()
        g = self._group("ensemble", amplitude)
        replica = int(replica)
        where = f"{self.path} A={amplitude!r} replica {replica}"
        if not 0 <= replica < self.replicas:
            raise StoreError(f"{where}: replica out of range [0, {self.replicas})")
        if set(extra) != set(self.extra_per_tap):
            raise StoreError(
                f"{where}: extra per-tap fields must be exactly {list(self.extra_per_tap)}, "
                f"got {sorted(extra)}"
            )
        rows = self._checked_rows(
            where, self.taps + 1,
            {"volumes": volumes, "bulk_volumes": bulk_volumes,
             "kinetic_energy": kinetic_energy, "events": events, **extra},
        )
        key = amplitude_key(amplitude)
        try:
            done = g["completed"]
            if bool(done[replica]):  # overwriting: unflag first so a kill never leaves a mixed row flagged
                done[replica] = False
                self._h5.flush()
            for name in PER_TAP_FIELDS:
                g[name][replica, :] = rows[name]
            for name in self.extra_per_tap:
                g["extra"][name][replica, :] = rows[name]
            if self._checksums:
                g["checksums"][replica, :] = np.array(
                    [_digest(_row_tag(key, replica, n), rows[n]) for n in self._field_names()], dtype=np.uint64)
            self._h5.flush()
            done[replica] = True
            self._h5.flush()
        except OSError as exc:
            raise _os_error(self.path, exc, f"write replica {replica} at A={amplitude!r}; the rows "
                            "already flagged complete are safe, rerun with --resume after fixing this") from None

    # ---------------------------------------------------------------- trajectory
    def _commit(self, amplitude: float) -> tuple[int, int]:
        slot, rows = (int(x) for x in self._group("trajectory", amplitude)["commit"][...])
        return slot, rows

    def trajectory_rows(self, amplitude: float) -> int:
        """Number of committed trajectory rows; the next chunk must start at this row."""
        self._require_open()
        return self._commit(amplitude)[1]

    def trajectory_progress(self, amplitude: float) -> int:
        """Number of taps done (committed rows - 1, row 0 being the start; 0 if none).

        ``0`` is ambiguous between "nothing" and "row 0 only": use
        :meth:`trajectory_checkpoint` (``None`` = nothing) or :meth:`trajectory_rows`.
        """
        return max(self.trajectory_rows(amplitude) - 1, 0)

    def trajectory_checkpoint(self, amplitude: float) -> dict[str, np.ndarray] | None:
        """The engine state saved with the last committed chunk, or None if none."""
        self._require_open()
        g = self._group("trajectory", amplitude)
        slot, rows = self._commit(amplitude)
        if slot < 0 or rows == 0:
            return None
        return {name: np.array(ds[slot]) for name, ds in g["checkpoint"].items()}

    def write_trajectory_chunk(self, amplitude: float, start: int, *, volumes, bulk_volumes,
                               kinetic_energy, events, checkpoint: Mapping[str, np.ndarray]) -> None:
        """Write trajectory rows [start, start+len) and the state after them, crash-safely."""
        self._require_open()
        g = self._group("trajectory", amplitude)
        slot, rows_done = self._commit(amplitude)
        start = int(start)
        total = int(g.attrs["taps"]) + 1
        where = f"{self.path} trajectory A={amplitude!r} rows from {start}"
        if start != rows_done:
            raise StoreError(f"{where}: the next chunk must start at row {rows_done}")
        n = np.asarray(volumes).shape[0] if np.ndim(volumes) == 1 else -1
        if n < 1:
            raise StoreError(f"{where}: volumes must be a non-empty 1-d array")
        if start + n > total:
            raise StoreError(f"{where}: {n} rows overrun the trajectory's {total} rows")
        rows = self._checked_rows(
            where, n,
            {"volumes": volumes, "bulk_volumes": bulk_volumes,
             "kinetic_energy": kinetic_energy, "events": events},
        )
        if set(checkpoint) != set(self.checkpoint_fields):
            raise StoreError(
                f"{where}: checkpoint must have exactly the fields "
                f"{sorted(self.checkpoint_fields)}, got {sorted(checkpoint)}"
            )
        ck = {}
        for name, (shp, dt) in self.checkpoint_fields.items():
            want = tuple(self.n_particles if s == "N" else int(s) for s in shp)
            a = np.asarray(checkpoint[name])
            if a.shape != want:
                raise StoreError(f"{where}: checkpoint {name} must have shape {want}, got {a.shape}")
            ck[name] = a.astype(dt)
        new_slot = 1 - slot if slot in (0, 1) else 0
        key = amplitude_key(amplitude)
        try:
            for name in PER_TAP_FIELDS:
                g[name][start:start + n] = rows[name]
            for name, a in ck.items():
                g["checkpoint"][name][new_slot] = a
            if self._checksums:
                g["checksums"][start:start + n] = _traj_row_digests(key, start, rows)
                g["checkpoint_checksums"][new_slot] = np.uint64(_ckpt_digest(key, new_slot, ck))
            self._h5.flush()
            g["commit"][...] = np.array([new_slot, start + n], dtype=np.int64)
            self._h5.flush()
        except OSError as exc:
            raise _os_error(self.path, exc, f"write trajectory rows from {start} at A={amplitude!r}; the "
                            "committed rows are safe, rerun with --resume after fixing this") from None

    # ------------------------------------------------------------------ lifetime
    def flush(self) -> None:
        self._require_open()
        self._h5.flush()

    def close(self) -> None:
        """Flush and close; release the writer lock.

        For a replacing writer (``create(force=True)`` over an existing file,
        :meth:`replace_trajectory`) this is the moment of replacement: the new file is
        closed and moved over the old one with one ``os.replace``. Call :meth:`abandon`
        instead to keep the old file.
        """
        try:
            if self._h5 is not None and self._h5.id.valid:
                try:
                    self._h5.flush()
                    self._h5.close()
                except (OSError, RuntimeError) as exc:
                    if self._pending is not None:
                        _abandon_h5(self._h5)
                        self._discard_pending()
                        raise _os_error(self.path, exc, "finish the replacement file (the old file is "
                                        "unchanged)") from None
                    _abandon_h5_keep(self._h5)
                    raise _os_error(self.path, exc, "close it") from None
            if self._pending is not None:
                try:
                    os.replace(self._pending, self.path)
                except OSError as exc:
                    self._discard_pending()
                    raise _os_error(self.path, exc, "replace it (the old file is unchanged)") from None
                self._pending = None
        finally:
            if self._lock is not None:
                self._lock.release()
                self._lock = None

    def abandon(self) -> None:
        """Close after a failure: a replacing writer's new file is deleted and the old file
        stays exactly as it was; any other writer is simply closed (its flagged rows stay)."""
        try:
            if self._pending is not None:
                if self._h5 is not None and self._h5.id.valid:
                    _abandon_h5(self._h5)
                self._discard_pending()
            elif self._h5 is not None and self._h5.id.valid:
                try:
                    self._h5.flush()
                    self._h5.close()
                except (OSError, RuntimeError):
                    _abandon_h5_keep(self._h5)
        finally:
            if self._lock is not None:
                self._lock.release()
                self._lock = None

    def _discard_pending(self) -> None:
        try:
            self._pending.unlink()
        except OSError:
            pass
        self._pending = None

    def __enter__(self) -> "ResultsStore":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()

    def __repr__(self) -> str:
        return (f"ResultsStore({str(self.path)!r}, engine={self.engine!r}, "
                f"amplitudes={self.amplitudes}, replicas={self.replicas}, taps={self.taps})")


# ====================================================================== reader
@contextlib.contextmanager
def _open_read(path: Path):
    """The file for reading; HDF5 errors while it is open (a damaged superblock, B-tree or
    object header: h5py raises OSError or RuntimeError, or hands back None for a broken link,
    or garbage that fails to parse) become a StoreError naming the file, never a bare
    library message. The reader's own KeyError (an amplitude the file lacks) passes."""
    try:
        h5 = h5py.File(path, "r", locking=False)
    except FileNotFoundError:
        raise StoreError(f"results file {path} does not exist") from None
    except (OSError, RuntimeError) as exc:
        raise StoreError(f"cannot open {path} as an HDF5 results file: {exc} (not an HDF5 file, "
                         "or a damaged one: restore it from a copy or re-run)") from None
    with h5:
        try:
            yield h5
        except (OSError, RuntimeError, AttributeError, TypeError, ValueError) as exc:
            raise StoreError(f"{path}: the HDF5 file is damaged or incomplete ({exc}); restore it "
                             "from a copy or re-run") from None


def _check_schema_file(path: Path) -> None:
    with _open_read(path) as h5:
        _check_schema(path, h5)


def _check_schema(path: Path, h5: h5py.File) -> None:
    if h5.attrs.get("schema") != SCHEMA_NAME:
        raise StoreError(f"{path} is not a tapsuite results file (no schema={SCHEMA_NAME!r} attribute)")
    version = int(h5.attrs.get("schema_version", -1))
    if version not in READABLE_VERSIONS:
        raise StoreError(f"{path}: schema version {version}; this tapsuite reads versions "
                         f"{', '.join(map(str, READABLE_VERSIONS))} (a newer tapsuite wrote it?)")
    for need in ("ensemble", "trajectory", "scene_text", "seeds") + (("header_checksum",) if version >= 2 else ()):
        if need not in h5:
            raise StoreError(f"{path}: missing required object /{need}")
    if version >= 2:
        try:
            ok = int(h5["header_checksum"][()]) == _header_digest(h5)
        except KeyError as exc:
            raise StoreError(f"{path}: malformed results file, missing {exc}") from None
        if not ok:
            raise StoreCorrupt(f"{path}: its header (scene, seeds, sizes, metadata) fails its checksum; "
                               "the file is corrupt: rerun with --force, or restore it from a copy")


def _bad_field(data: np.ndarray, done: np.ndarray, key: str, name: str, sums: np.ndarray | None) -> dict:
    """Flagged rows of one field that are not finite or fail their checksum: {row: why}."""
    bad: dict[int, str] = {}
    rows = np.flatnonzero(done)
    if data.dtype.kind == "f" and rows.size:
        nonfinite = ~np.isfinite(data[rows]).all(axis=1)
        for r in rows[nonfinite]:
            bad[int(r)] = f"{name} is flagged complete but not finite"
    if sums is not None:
        for r in rows:
            r = int(r)
            if r not in bad and int(sums[r]) != _digest(_row_tag(key, r, name), data[r]):
                bad[r] = f"{name} fails its checksum"
    return bad


def _bad_rows(g: h5py.Group, key: str, names: tuple, checksums: bool) -> dict:
    """Every flagged ensemble row of group ``g`` that fails verification: {replica: why}."""
    done = np.asarray(g["completed"][...], dtype=bool)
    sums = np.asarray(g["checksums"][...]) if checksums else None
    bad: dict[int, str] = {}
    for j, name in enumerate(names):
        ds = g[name] if name in PER_TAP_FIELDS else g["extra"][name]
        for r, why in _bad_field(np.asarray(ds[...]), done, key, name,
                                 None if sums is None else sums[:, j]).items():
            bad.setdefault(r, why)
    return bad


def _bad_trajectory(g: h5py.Group, key: str, checksums: bool) -> str | None:
    """Why the committed part of trajectory group ``g`` cannot be trusted, or None."""
    slot, rows = (int(x) for x in g["commit"][...])
    total = int(g.attrs["taps"]) + 1
    if rows == 0:
        return None
    if not (0 <= rows <= total and slot in (0, 1)):
        return f"its commit record ({slot}, {rows}) is out of range"
    data = {f: np.asarray(g[f][:rows]) for f in PER_TAP_FIELDS}
    for f in ("volumes", "bulk_volumes", "kinetic_energy"):
        if not np.isfinite(data[f]).all():
            return f"committed row {int(np.argmin(np.isfinite(data[f])))} of {f} is not finite"
    if checksums:
        want = np.asarray(g["checksums"][:rows])
        got = _traj_row_digests(key, 0, data)
        if not np.array_equal(want, got):
            return f"committed row {int(np.argmax(want != got))} fails its checksum"
        ck = {name: np.asarray(ds[slot]) for name, ds in g["checkpoint"].items()}
        if int(g["checkpoint_checksums"][slot]) != _ckpt_digest(key, slot, ck):
            return "its checkpoint fails its checksum"
    return None


def _corrupt(path: Path, what: str, bad: dict) -> StoreCorrupt:
    shown = "; ".join(f"replica {r}: {why}" for r, why in sorted(bad.items())[:5])
    more = f" (and {len(bad) - 5} more)" if len(bad) > 5 else ""
    return StoreCorrupt(f"{path}: {what}: {len(bad)} stored row(s) are corrupt: {shown}{more}; "
                        f"`tapsuite verify {path}` lists them, `--resume` recomputes them")


@dataclass(frozen=True)
class Results:
    """Read-only view of a results file; every accessor returns numpy arrays.

    The file is opened per call (no handle is held), without HDF5 locking, so a
    file that a live run is writing can be read.
    """

    path: Path
    scene_text: str
    engine: str
    engine_version: str
    created: str
    amplitudes: list
    trajectory_amplitudes: list
    replicas: int
    taps: int
    n_particles: int
    box_lengths: tuple
    seeds: np.ndarray
    extra_names: tuple
    metadata: dict
    schema_version: int = SCHEMA_VERSION
    #: {field: units} as stored in the file's ``units`` attributes (per-tap fields, extras,
    #: checkpoint fields, and the root's ``units_json``); empty for files written before
    #: the attributes existed (their units are the same: :data:`UNITS`)
    units: dict = None

    def _read(self, kind: str, amplitude: float, fn):
        key = amplitude_key(amplitude)
        with _open_read(self.path) as h5:
            if key not in h5[kind]:
                have = self.amplitudes if kind == "ensemble" else self.trajectory_amplitudes
                raise KeyError(f"{self.path}: no {kind} data for amplitude {amplitude!r} (has {have})")
            try:
                return fn(h5[kind][key])
            except OSError as exc:
                raise _os_error(self.path, exc, f"read its {kind} data at A={amplitude!r}") from None

    def completed(self, amplitude: float) -> np.ndarray:
        return self._read("ensemble", amplitude, lambda g: np.asarray(g["completed"][...], dtype=bool))

    def _field(self, amplitude: float, name: str, extra: bool = False) -> np.ndarray:
        """One field, every flagged row verified (finite; checksum from schema 2 on)."""
        def fn(g):
            ds = g["extra"][name] if extra else g[name]
            data = np.array(ds[...])
            done = np.asarray(g["completed"][...], dtype=bool)
            sums = None
            if self.schema_version >= 2:
                col = (PER_TAP_FIELDS + tuple(self.extra_names)).index(name)
                sums = np.asarray(g["checksums"][:, col])
            bad = _bad_field(data, done, amplitude_key(amplitude), name, sums)
            if bad:
                raise _corrupt(self.path, f"A={amplitude!r}", bad)
            data[~done] = 0 if data.dtype.kind in "iu" else np.nan
            return data
        return self._read("ensemble", amplitude, fn)

    def volumes(self, amplitude: float) -> np.ndarray:
        """float64 [replicas, taps+1]; rows of incomplete replicas are NaN."""
        return self._field(amplitude, "volumes")

    def bulk_volumes(self, amplitude: float) -> np.ndarray:
        return self._field(amplitude, "bulk_volumes")

    def kinetic_energy(self, amplitude: float) -> np.ndarray:
        return self._field(amplitude, "kinetic_energy")

    def events(self, amplitude: float) -> np.ndarray:
        """int64 [replicas, taps+1]; rows of incomplete replicas are 0."""
        return self._field(amplitude, "events")

    def extra(self, amplitude: float, name: str) -> np.ndarray:
        if name not in self.extra_names:
            raise KeyError(f"{self.path}: no extra per-tap field {name!r} (has {list(self.extra_names)})")
        return self._field(amplitude, name, extra=True)

    def trajectory_rows(self, amplitude: float) -> int:
        return self._read("trajectory", amplitude, lambda g: int(g["commit"][1]))

    def trajectory(self, amplitude: float) -> dict[str, np.ndarray]:
        """The committed rows of the long trajectory at ``amplitude`` (KeyError if none)."""
        def fn(g):
            why = _bad_trajectory(g, amplitude_key(amplitude), self.schema_version >= 2)
            if why:
                raise StoreCorrupt(f"{self.path}: trajectory A={amplitude!r}: {why}; `tapsuite verify "
                                   f"{self.path}` reports the file, `--resume` runs the trajectory again")
            rows = int(g["commit"][1])
            return {name: np.array(g[name][:rows]) for name in PER_TAP_FIELDS}
        return self._read("trajectory", amplitude, fn)

    def packing_fraction(self, volumes) -> np.ndarray:
        """phi = N (pi/6) / V for unit-diameter spheres."""
        return self.n_particles * np.pi / 6.0 / np.asarray(volumes, dtype=np.float64)


def open_results(path) -> Results:
    """Open a results file read-only; StoreError naming the file if it is not one."""
    path = Path(path)
    with _open_read(path) as h5:
        _check_schema(path, h5)
        try:
            r = h5.attrs
            return Results(
                path=path,
                scene_text=_read_str(h5["scene_text"]),
                engine=str(r["engine"]),
                engine_version=str(r["engine_version"]),
                created=str(r["created"]),
                amplitudes=sorted(float(g.attrs["amplitude"]) for g in h5["ensemble"].values()),
                trajectory_amplitudes=sorted(
                    float(g.attrs["amplitude"]) for g in h5["trajectory"].values()
                ),
                replicas=int(r["replicas"]),
                taps=int(r["taps"]),
                n_particles=int(r["n_particles"]),
                box_lengths=tuple(float(x) for x in r["box_lengths"]),
                seeds=np.array(h5["seeds"][...]),
                extra_names=tuple(json.loads(str(r["extra_per_tap_json"]))),
                metadata=json.loads(_read_str(h5["metadata_json"])),
                schema_version=int(r["schema_version"]),
                units=_file_units(h5),
            )
        except KeyError as exc:
            raise StoreError(f"{path}: malformed results file, missing {exc}") from None


def _file_units(h5: h5py.File) -> dict:
    """The ``units`` attributes of the first group of each kind, and the root's ``units_json``."""
    out: dict = {}
    for kind in ("ensemble", "trajectory"):
        for g in list(h5[kind].values())[:1]:
            for obj in [*g.values(), *(g["extra"].values() if "extra" in g else ()),
                        *(g["checkpoint"].values() if "checkpoint" in g else ())]:
                if isinstance(obj, h5py.Dataset) and "units" in obj.attrs:
                    out.setdefault(obj.name.rsplit("/", 1)[1], str(obj.attrs["units"]))
    if "units_json" in h5.attrs:
        for k, v in json.loads(str(h5.attrs["units_json"])).items():
            out.setdefault(k, v)
    return out


def verify(path) -> dict:
    """Integrity and completeness of a results file, without changing it.

    Returns ``{"path", "schema_version", "checksums" (bool), "status", "problems",
    "ensemble": {A: {"done", "total", "corrupt": {replica: why}}},
    "trajectories": {A: {"rows", "total", "corrupt": why | None}}}``.
    ``status`` is ``"ok"`` (every stored row verifies and the run is complete),
    ``"incomplete"`` (rows verify, some are missing) or ``"corrupt"`` (something fails
    verification or the file cannot be read as a results file). Completeness: every
    ensemble row flagged (files of ``layout = "trajectory"`` have none to count) and
    every started trajectory finished; a trajectory-only file must have at least one.
    """
    path = Path(path)
    out: dict[str, Any] = {"path": str(path), "schema_version": None, "checksums": False,
                           "status": "ok", "problems": [], "ensemble": {}, "trajectories": {}}
    try:
        r = open_results(path)
    except StoreError as exc:
        out["status"] = "corrupt"
        out["problems"].append(str(exc))
        return out
    out["schema_version"] = r.schema_version
    out["checksums"] = r.schema_version >= 2
    names = PER_TAP_FIELDS + tuple(r.extra_names)
    layout = r.metadata.get("layout", "ensemble") if isinstance(r.metadata, dict) else "ensemble"
    incomplete, corrupt = [], []
    try:
        with _open_read(path) as h5:
            for a in r.amplitudes:
                g = h5["ensemble"][amplitude_key(a)]
                bad = _bad_rows(g, amplitude_key(a), names, out["checksums"])
                done = int(np.sum(np.asarray(g["completed"][...], dtype=bool))) - len(bad)
                out["ensemble"][a] = {"done": done, "total": r.replicas, "corrupt": bad}
                if bad:
                    corrupt.append(f"ensemble A={a!r}: {len(bad)} corrupt row(s), first: replica "
                                   f"{min(bad)}: {bad[min(bad)]}")
                if layout != "trajectory" and done < r.replicas:
                    incomplete.append(f"ensemble A={a!r}: {done} of {r.replicas} replicas done")
            started = 0
            for a in r.trajectory_amplitudes:
                g = h5["trajectory"][amplitude_key(a)]
                why = _bad_trajectory(g, amplitude_key(a), out["checksums"])
                rows, total = int(g["commit"][1]), int(g.attrs["taps"]) + 1
                out["trajectories"][a] = {"rows": rows, "total": total, "corrupt": why}
                if why:
                    corrupt.append(f"trajectory A={a!r}: {why}")
                elif 0 < rows < total:
                    incomplete.append(f"trajectory A={a!r}: {max(rows - 1, 0)} of {total - 1} taps done")
                started += rows > 0
            if layout == "trajectory" and not started:
                incomplete.append("trajectory-only file with no trajectory started")
    except (OSError, KeyError, StoreError) as exc:
        corrupt.append(f"cannot read it: {exc}")
    out["problems"] = corrupt + incomplete
    out["status"] = "corrupt" if corrupt else "incomplete" if incomplete else "ok"
    return out

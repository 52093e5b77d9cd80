"""The LAMMPS runtime: find and load MPICH, import the LAMMPS module, open an instance.

The PyPI wheel ``lammps[mpi]`` links ``liblammps.so`` against ``libmpi.so.12``, which the
``mpich`` wheel installs under ``<prefix>/lib``, a directory the dynamic loader does not
search. We load that library ourselves, with ``RTLD_GLOBAL``, before LAMMPS is first
instantiated. We locate it from the ``mpich`` distribution's own file list, then from
``sys.prefix``; never from a user-set ``LD_LIBRARY_PATH``.

Every LAMMPS error surfaces as a Python :class:`LammpsError` carrying the LAMMPS message
(the wheel is built with exceptions; we check that it is, so an error can never turn into
an ``exit()`` or a hang of the calling process).
"""

from __future__ import annotations

import ctypes
import importlib
import importlib.metadata
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

__all__ = [
    "LammpsError",
    "LammpsUnavailableError",
    "LammpsPackageError",
    "REQUIRED_PACKAGES",
    "find_libmpi",
    "load_mpi",
    "lammps_module",
    "open_lammps",
    "check_packages",
    "lammps_version",
    "lmp_executable",
    "mpirun_executable",
]

#: LAMMPS packages the soft-sphere leg needs: pair_style granular and fix wall/gran.
REQUIRED_PACKAGES: tuple[str, ...] = ("GRANULAR",)

_LIBMPI = "libmpi.so.12"
_loaded_mpi: Path | None = None


class LammpsError(RuntimeError):
    """A LAMMPS error, with the LAMMPS message (and the input that caused it)."""


class LammpsUnavailableError(ImportError):
    """The LAMMPS Python module, or the MPI library it needs, cannot be loaded."""


class LammpsPackageError(LammpsError):
    """The LAMMPS build lacks a package the soft-sphere leg needs; names the package."""


def find_libmpi() -> Path | None:
    """The MPICH library of the ``mpich`` wheel, or None when it is not installed.

    Searched, in order: the files the ``mpich`` distribution records, then
    ``sys.prefix/lib`` and ``sys.base_prefix/lib``.
    """
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution("mpich")
    except importlib.metadata.PackageNotFoundError:
        dist = None
    if dist is not None:
        for f in dist.files or ():
            if f.name == _LIBMPI:
                candidates.append(Path(dist.locate_file(f)))
    for prefix in (sys.prefix, sys.base_prefix):
        candidates.append(Path(prefix) / "lib" / _LIBMPI)
    for c in candidates:
        if c.is_file():
            return c.resolve()
    return None


def load_mpi() -> Path | None:
    """Load MPICH's ``libmpi.so.12`` globally (idempotent); returns its path or None.

    None means no MPICH wheel is installed; a LAMMPS built without MPI, or against a
    system MPI the loader already finds, then works as it is.
    """
    global _loaded_mpi
    if _loaded_mpi is not None:
        return _loaded_mpi
    path = find_libmpi()
    if path is None:
        return None
    try:
        ctypes.CDLL(os.fspath(path), mode=ctypes.RTLD_GLOBAL)
    except OSError as exc:  # pragma: no cover - broken installation
        raise LammpsUnavailableError(f"cannot load the MPI library {path}: {exc}") from exc
    _loaded_mpi = path
    return path


def lammps_module():
    """The ``lammps`` Python module, with MPI loaded first; a clear error when missing."""
    load_mpi()
    try:
        return importlib.import_module("lammps")
    except ImportError as exc:
        raise LammpsUnavailableError(
            "the LAMMPS Python module is not installed; install the soft-sphere leg with "
            "`pip install 'tapsuite[lammps]'` (PyPI wheel lammps[mpi], GRANULAR package)"
        ) from exc


def check_packages(installed: Iterable[str], required: Sequence[str] = REQUIRED_PACKAGES) -> None:
    """Raise :class:`LammpsPackageError` naming every package of ``required`` not installed."""
    have = {p.upper() for p in installed}
    missing = [p for p in required if p.upper() not in have]
    if missing:
        raise LammpsPackageError(
            f"this LAMMPS build lacks the package(s) {', '.join(missing)} "
            f"(needed for pair_style granular and fix wall/gran); installed: "
            f"{', '.join(sorted(have)) or 'none'}. Install the PyPI wheel lammps[mpi] "
            f"(it ships GRANULAR) or rebuild LAMMPS with -D PKG_{missing[0]}=on"
        )


def open_lammps(
    *, log: str | os.PathLike | None = None, required: Sequence[str] = REQUIRED_PACKAGES,
    cmdargs: Sequence[str] = (), comm=None,
):
    """A new LAMMPS instance with no screen output; errors raise Python exceptions.

    ``log``: a log file path, or None for no log. ``required``: packages that must be
    installed (:class:`LammpsPackageError` otherwise, the instance closed first).
    """
    mod = lammps_module()
    args = ["-screen", "none", "-log", os.fspath(log) if log is not None else "none",
            "-nocite", *cmdargs]
    try:
        lmp = mod.lammps(cmdargs=args, comm=comm) if comm is not None else mod.lammps(cmdargs=args)
    except Exception as exc:  # the wheel raises plain Exception
        raise LammpsError(f"LAMMPS could not start: {exc}") from exc
    try:
        if not lmp.has_exceptions:
            raise LammpsError(
                "this LAMMPS library was built without C++ exceptions: a LAMMPS error would "
                "terminate the Python process instead of raising; use the PyPI wheel "
                "lammps[mpi] or rebuild with -D LAMMPS_EXCEPTIONS=on"
            )
        check_packages(lmp.installed_packages, required)
    except BaseException:
        lmp.close()
        raise
    return lmp


def lammps_version() -> str:
    """The LAMMPS version string of the installed module, e.g. '2025.7.22.4.0'."""
    try:
        return importlib.metadata.version("lammps")
    except importlib.metadata.PackageNotFoundError:
        lmp = open_lammps(required=())
        try:
            return str(lmp.version())
        finally:
            lmp.close()


def _script(name: str) -> Path | None:
    for d in (Path(sys.prefix) / "bin", Path(sys.executable).parent):
        p = d / name
        if p.is_file() and os.access(p, os.X_OK):
            return p
    return None


def lmp_executable() -> Path | None:
    """The wheel's ``lmp`` console script beside this interpreter, or None."""
    return _script("lmp")


def mpirun_executable() -> Path | None:
    """The MPICH wheel's ``mpirun`` beside this interpreter, or None."""
    return _script("mpirun")

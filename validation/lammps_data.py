"""LAMMPS data files (``atom_style sphere``) from prepared beds, and back.

Positions and velocities are written with ``%.17g``, which round-trips every float64
exactly, so a LAMMPS replica starts from bit-for-bit the bed the EDMD replica starts
from. Box: x in [0, Lx), y in [0, Ly) periodic; z from 0 (the wall plane) to
``z_top`` (default: highest centre + 1); the input shrink-wraps z above (``boundary p p fm``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["BedData", "write_data_file", "read_data_file", "SPHERE_DENSITY"]

#: density giving unit mass to a unit-diameter sphere
SPHERE_DENSITY = 6.0 / math.pi


@dataclass(frozen=True)
class BedData:
    """A bed as a data file holds it: positions and velocities ordered by atom ID."""

    positions: np.ndarray   # (N, 3) float64
    velocities: np.ndarray  # (N, 3) float64
    box: tuple[float, float, float]  # (Lx, Ly, z_top)


def _as_array(name: str, a, n: int | None = None) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        raise ValueError(f"{name} must have shape {want}, not {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def write_data_file(path: str | os.PathLike, positions, box, *, velocities=None,
                    z_top: float | None = None, title: str = "tapsuite bed") -> Path:
    """Write a LAMMPS data file for unit spheres at ``positions`` in ``box`` = (Lx, Ly, ...).

    Centres must lie in [0, Lx) x [0, Ly) x (0, inf). Returns the path.
    """
    x = _as_array("positions", positions)
    n = x.shape[0]
    v = np.zeros_like(x) if velocities is None else _as_array("velocities", velocities, n)
    lx, ly = float(box[0]), float(box[1])
    if not (lx > 0 and ly > 0):
        raise ValueError(f"box must have Lx, Ly > 0, not {box!r}")
    if np.any(x[:, 0] < 0) or np.any(x[:, 0] >= lx) or np.any(x[:, 1] < 0) or np.any(x[:, 1] >= ly):
        raise ValueError("positions must be wrapped into [0, Lx) x [0, Ly)")
    if np.any(x[:, 2] <= 0):
        raise ValueError("sphere centres must lie above the wall plane z = 0")
    top = float(x[:, 2].max()) + 1.0 if z_top is None else float(z_top)
    if top <= float(x[:, 2].max()):
        raise ValueError(f"z_top = {top} must lie above the highest centre")
    f17 = "%.17g"
    lines = [
        f"# {title}",
        "",
        f"{n} atoms",
        "1 atom types",
        "",
        f"0 {f17 % lx} xlo xhi",
        f"0 {f17 % ly} ylo yhi",
        f"0 {f17 % top} zlo zhi",
        "",
        "Atoms # sphere",
        "",
    ]
    dens = f17 % SPHERE_DENSITY
    lines += [f"{i + 1} 1 1 {dens} {f17 % p[0]} {f17 % p[1]} {f17 % p[2]}" for i, p in enumerate(x)]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {f17 % u[0]} {f17 % u[1]} {f17 % u[2]} 0 0 0" for i, u in enumerate(v)]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


def read_data_file(path: str | os.PathLike) -> BedData:
    """Read back a data file written by :func:`write_data_file` (positions by atom ID)."""
    text = Path(path).read_text().splitlines()
    n = None
    bounds: dict[str, float] = {}
    section = None
    atoms: dict[int, tuple[float, float, float]] = {}
    vels: dict[int, tuple[float, float, float]] = {}
    for raw in text[1:]:
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        head = raw.strip().split()[0]
        if head in ("Atoms", "Velocities"):
            section = head
            continue
        parts = line.split()
        if section is None:
            if parts[-1] == "atoms":
                n = int(parts[0])
            elif parts[-1] in ("xhi", "yhi", "zhi"):
                bounds[parts[-1]] = float(parts[1])
            continue
        if section == "Atoms":
            atoms[int(parts[0])] = tuple(float(p) for p in parts[4:7])
        else:
            vels[int(parts[0])] = tuple(float(p) for p in parts[1:4])
    if n is None or len(atoms) != n:
        raise ValueError(f"{path}: expected {n} atoms, found {len(atoms)}")
    ids = range(1, n + 1)
    pos = np.array([atoms[i] for i in ids], dtype=np.float64)
    vel = np.array([vels.get(i, (0.0, 0.0, 0.0)) for i in ids], dtype=np.float64)
    return BedData(pos, vel, (bounds["xhi"], bounds["yhi"], bounds["zhi"]))

"""Snapshots as LAMMPS dump text (readable by MDAnalysis, OVITO and LAMMPS itself).

One file per replica, one frame per chosen tap. ``ITEM: TIMESTEP`` holds the **tap
index** (0 = the prepared bed, k = the measurement after tap k), not an MD timestep, in
both engines' snapshots: MDAnalysis reports it as ``ts.data["step"]``, OVITO as the
``Timestep`` attribute. The writer is a plain function so that ``validation/`` writes
LAMMPS-engine snapshots in exactly the same format::

    with open("r0.dump", "w") as fh:
        write_dump_frame(fh, 0, positions, box_lo=(0, 0, 0), box_hi=(Lx, Ly, Lz))

Columns ``id type x y z [vx vy vz] diameter``: unscaled coordinates, and the sphere
diameter (1, the unit of length) that granular readers and OVITO (which maps ``diameter``
to its Radius property, halved) need to draw and analyse the spheres at their size. The
bottom wall makes z non-periodic, so the default boundary is ``pp pp fm`` (fixed bottom,
shrink-wrapped top). Readers that know only fully periodic boxes (MDAnalysis) must be told
that z is open: :func:`validation.structure.load_dump_open_z`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO, Sequence

import numpy as np

__all__ = ["write_dump_frame", "write_dump", "bed_box", "snapshot_path", "snapshot_dir_for", "write_frames"]


def write_dump_frame(
    fh: IO[str],
    timestep: int,
    positions: np.ndarray,
    box_lo: Sequence[float],
    box_hi: Sequence[float],
    velocities: np.ndarray | None = None,
    ids: np.ndarray | None = None,
    boundary: Sequence[str] = ("pp", "pp", "fm"),
    types: np.ndarray | None = None,
    diameters: np.ndarray | float = 1.0,
) -> None:
    """Append one LAMMPS dump frame (``ITEM: ATOMS id type x y z [vx vy vz] diameter``) to ``fh``.

    ``positions`` and ``velocities`` are (N, 3) float arrays; ``ids`` default to
    1..N, ``types`` to 1 and ``diameters`` to 1.0 (the engines' unit sphere; a scalar or an
    (N,) array). Floats are written with ``repr`` precision (17 significant digits) so a
    frame reproduces the state bitwise. ``timestep`` is the tap index in tapsuite's dumps.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
    n = pos.shape[0]
    vel = None
    if velocities is not None:
        vel = np.asarray(velocities, dtype=np.float64)
        if vel.shape != pos.shape:
            raise ValueError(f"velocities must have shape {pos.shape}, got {vel.shape}")
    ids = np.arange(1, n + 1, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
    types = np.ones(n, dtype=np.int64) if types is None else np.asarray(types, dtype=np.int64)
    if ids.shape != (n,) or types.shape != (n,):
        raise ValueError("ids and types must have shape (N,)")
    diam = np.broadcast_to(np.asarray(diameters, dtype=np.float64), (n,)) if np.ndim(diameters) == 0 \
        else np.asarray(diameters, dtype=np.float64)
    if diam.shape != (n,) or not np.all(np.isfinite(diam) & (diam > 0)):
        raise ValueError(f"diameters must be one positive number or shape ({n},) of positive numbers")
    lo = [float(x) for x in box_lo]
    hi = [float(x) for x in box_hi]
    if len(lo) != 3 or len(hi) != 3 or len(boundary) != 3:
        raise ValueError("box_lo, box_hi and boundary need three entries (x, y, z)")

    out = [
        "ITEM: TIMESTEP",
        str(int(timestep)),
        "ITEM: NUMBER OF ATOMS",
        str(n),
        "ITEM: BOX BOUNDS " + " ".join(boundary),
    ]
    out += [f"{lo[d]!r} {hi[d]!r}" for d in range(3)]
    cols = "id type x y z" + (" vx vy vz" if vel is not None else "") + " diameter"
    out.append("ITEM: ATOMS " + cols)
    fh.write("\n".join(out) + "\n")
    fmt = "%d %d %.17g %.17g %.17g" + (" %.17g %.17g %.17g" if vel is not None else "") + " %.17g"
    table = [ids[:, None].astype(object), types[:, None].astype(object), pos]
    if vel is not None:
        table.append(vel)
    table.append(diam[:, None])
    rows = np.hstack([np.asarray(t, dtype=object) for t in table])
    fh.write("\n".join(fmt % tuple(row) for row in rows))
    fh.write("\n")


def bed_box(box: Sequence[float | None], positions: np.ndarray) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Dump box of a bed: x, y periodic [0, L); z from the wall (0) to the top sphere's top.

    ``box`` is ``sim.box`` = (Lx, Ly, Lz_or_None); with no z extent the box is
    shrink-wrapped to ``max z + 0.5`` (the paper's volume height).
    """
    lx, ly, lz = (list(box) + [None])[:3]
    pos = np.asarray(positions)
    top = float(pos[:, 2].max()) + 0.5 if len(pos) else 1.0
    hz = float(lz) if lz is not None else top
    return (0.0, 0.0, 0.0), (float(lx), float(ly), max(hz, top))


def write_dump(path: str | os.PathLike, frames, *, boundary=("pp", "pp", "fm")) -> None:
    """Write frames ``[(timestep, positions, box_lo, box_hi, velocities_or_None), ...]``
    to ``path`` atomically (a temporary file renamed into place), so a killed
    run never leaves a half-written snapshot under the final name."""
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w") as fh:
        for timestep, pos, lo, hi, vel in frames:
            write_dump_frame(fh, timestep, pos, lo, hi, velocities=vel, boundary=boundary)
    os.replace(tmp, path)


def snapshot_path(directory: str | os.PathLike, amplitude: float, replica: int) -> str:
    """``DIR/A{amplitude}_r{replica:06d}.dump`` (amplitude written with ``repr``)."""
    return os.path.join(os.fspath(directory), f"A{float(amplitude)!r}_r{int(replica):06d}.dump")


def snapshot_dir_for(output: str | os.PathLike) -> Path:
    """The one rule: snapshots of the results file ``run.h5`` go to ``run.snapshots/`` beside it
    (every engine's runner writes there; the comparison and the demo read there)."""
    p = Path(output)
    return p.with_name(p.stem + ".snapshots")


def write_frames(directory: str | os.PathLike, amplitude: float, replica: int, frames) -> str:
    """Write a unit's ``frames`` ``[(tap, positions, velocities, box), ...]`` (box as ``sim.box``)
    to its :func:`snapshot_path` in ``directory``; returns the path."""
    path = snapshot_path(directory, amplitude, replica)
    write_dump(path, [(tap, pos, *bed_box(box, pos), vel) for tap, pos, vel, box in frames])
    return path

"""Structure of beds from snapshot dumps: g(r) through MDAnalysis, packing profiles phi(z).

Snapshots are LAMMPS dump text files (``edmd.snapshots`` format, written by both engines:
one file per replica, one frame per chosen tap).

* :func:`radial_distribution`: g(r) with ``MDAnalysis.analysis.rdf.InterRDF``. The bed is
  periodic in x and y only: the dump box is replaced by one whose z extent is the highest
  frame top plus 2 r_max, so no pair is counted across the wall, and g(r) is then
  normalised by the bed volume V = Lx Ly (max z + 1/2) (the paper's) instead of that box.
  At large r the free surface and the wall lower g(r) below 1; both engines' beds share
  that bias, so their g(r) compare.
* :func:`packing_profile`: phi(z), the volume fraction of spheres in horizontal slabs,
  from the exact sphere-slab intersection volumes.
* :func:`load_dump_open_z`: the Universe to use for anything that measures distances.
  MDAnalysis knows no mixed boundaries: it reads the dump's ``pp pp fm`` box as periodic
  in z too, with the shrink-wrapped height, so a sphere on the floor and one at the top
  right above it come out one image apart (the prepared bed of the demo scene's replica 0,
  120 spheres, has 460 pairs closer than 1.05, and 462 that way). The helper makes z
  effectively open.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["StructureResult", "load_dump", "load_dump_open_z", "radial_distribution",
           "packing_profile", "frame_positions", "pairs_within"]


def load_dump(path: str | os.PathLike, *, extra_height: float = 0.0):
    """An MDAnalysis Universe of a dump file, its z extent widened by ``extra_height``."""
    import MDAnalysis as mda
    from MDAnalysis.transformations.boxdimensions import set_dimensions

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # MDAnalysis warns about missing masses/elements
        # dt = 1: a frame's "time" is its tap index
        u = mda.Universe(os.fspath(path), format="LAMMPSDUMP",
                         lammps_coordinate_convention="unscaled", dt=1.0)
    if extra_height:
        top = max(float(ts.positions[:, 2].max()) for ts in u.trajectory) + 0.5
        lx, ly = (float(x) for x in u.trajectory[0].dimensions[:2])
        u.trajectory.add_transformations(set_dimensions([lx, ly, top + extra_height, 90, 90, 90]))
    return u


def load_dump_open_z(path: str | os.PathLike, *, cutoff: float = 10.0):
    """An MDAnalysis Universe of a tapsuite dump with x and y periodic and z open.

    MDAnalysis treats every box as periodic in all three directions. tapsuite's dumps are
    periodic in x and y only (boundary ``pp pp fm``: the wall at z = 0, the top
    shrink-wrapped to the highest sphere), so this sets every frame's z box length to the
    highest sphere top over all frames plus ``cutoff``: no two spheres closer than
    ``cutoff`` are then paired through the z boundary, and distances, neighbour searches
    and g(r) up to ``cutoff`` (``MDAnalysis.lib.distances``, ``InterRDF``,
    ``u.atoms.positions`` with ``box=u.dimensions``) are those of the open bed. The box
    volume is then not the bed's: V = Lx Ly (max z + 1/2).

        from validation.structure import load_dump_open_z
        u = load_dump_open_z("demo_output/results.snapshots/A2.0_r000000.dump")
    """
    cutoff = float(cutoff)
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise ValueError(f"cutoff must be a positive distance (diameters), got {cutoff!r}")
    return load_dump(path, extra_height=cutoff)


def pairs_within(positions: np.ndarray, box_xy, cutoff: float) -> int:
    """Pairs of spheres closer than ``cutoff``, brute force: x and y periodic (minimum image
    in ``box_xy`` = (Lx, Ly)), z open. The reference the MDAnalysis helper is tested against."""
    pos = np.asarray(positions, dtype=np.float64)
    d = pos[:, None, :] - pos[None, :, :]
    for k, length in enumerate(box_xy[:2]):
        d[..., k] -= length * np.round(d[..., k] / length)
    r2 = np.einsum("ijk,ijk->ij", d, d)
    i, j = np.triu_indices(len(pos), k=1)
    return int(np.count_nonzero(r2[i, j] < cutoff * cutoff))


def frame_positions(path, frames=(-1,)) -> list[np.ndarray]:
    """Positions (N, 3) of the chosen frames of a dump file."""
    u = load_dump(path)
    return [np.array(u.trajectory[i].positions, dtype=np.float64) for i in frames]


@dataclass(frozen=True)
class StructureResult:
    r: np.ndarray          # bin centres
    g: np.ndarray          # g(r), bed-volume normalised
    z: np.ndarray          # slab centres
    phi: np.ndarray        # phi(z)
    frames: int

    @property
    def first_peak(self) -> float:
        """Position of the contact peak: the g(r) maximum in 0.8 <= r <= 1.3."""
        sel = (self.r >= 0.8) & (self.r <= 1.3)
        return float(self.r[sel][int(np.argmax(self.g[sel]))])


def _frame_index(u, tap: int | None, default: int) -> int:
    """The frame of tap ``tap`` (the last frame at or before it), or ``default``."""
    if tap is None:
        return default % len(u.trajectory)
    steps = [int(ts.frame if ts.data.get("step") is None else ts.data["step"]) for ts in u.trajectory]
    ok = [i for i, s in enumerate(steps) if s <= tap]
    if not ok:
        raise ValueError(f"no snapshot frame at or before tap {tap}")
    return ok[-1]


def radial_distribution(paths, *, frames=(-1,), r_max: float = 3.0, nbins: int = 150,
                        tap: int | None = None):
    """(r, g) pooled over the chosen frames (or the frame of ``tap``) of every dump."""
    from MDAnalysis.analysis.rdf import InterRDF

    counts, r, weight = None, None, 0.0
    for p in paths:
        u = load_dump(p, extra_height=2.0 * r_max + 1.0)
        n = len(u.atoms)
        for i in (frames if tap is None else (None,)):
            idx = _frame_index(u, tap, i if i is not None else -1)
            ts = u.trajectory[idx]
            lx, ly, lz = (float(x) for x in ts.dimensions[:3])
            v_bed = lx * ly * (float(ts.positions[:, 2].max()) + 0.5)
            rdf = InterRDF(u.atoms, u.atoms, nbins=nbins, range=(0.0, r_max),
                           exclusion_block=(1, 1), norm="rdf")
            rdf.run(start=idx, stop=idx + 1)
            g = rdf.results.rdf * (v_bed / (lx * ly * lz))
            counts = g * n if counts is None else counts + g * n
            weight += n
            r = rdf.results.bins
    if counts is None:
        raise ValueError("no snapshot frames to analyse")
    return np.asarray(r), counts / weight


def _slab_volumes(z0: np.ndarray, edges: np.ndarray, radius: float = 0.5) -> np.ndarray:
    """Volume of each sphere (centres z0) inside each slab [edges[k], edges[k+1]]."""
    def cap(h):  # volume of the part of a sphere below height h above its bottom
        h = np.clip(h, 0.0, 2 * radius)
        return math.pi * h * h * (3 * radius - h) / 3.0

    below = cap(edges[None, :] - (z0[:, None] - radius))   # (N, K+1)
    return np.diff(below, axis=1).sum(axis=0)


def packing_profile(paths, *, frames=(-1,), dz: float = 0.25, box=None, tap: int | None = None):
    """(z, phi(z)) averaged over the chosen frames (or the frame of ``tap``) of every dump."""
    acc, nfr, edges = None, 0, None
    for p in paths:
        u = load_dump(p)
        for i in (frames if tap is None else (None,)):
            ts = u.trajectory[_frame_index(u, tap, i if i is not None else -1)]
            lx, ly = (float(x) for x in ts.dimensions[:2]) if box is None else box
            z0 = np.asarray(ts.positions[:, 2], dtype=np.float64)
            top = float(z0.max()) + 0.5
            if edges is None or edges[-1] < top:
                new = np.arange(0.0, top + dz, dz)
                if acc is not None:
                    acc = np.concatenate([acc, np.zeros(len(new) - len(edges))])
                edges = new
                if acc is None:
                    acc = np.zeros(len(edges) - 1)
            acc += _slab_volumes(z0, edges) / (lx * ly * dz)
            nfr += 1
    if acc is None:
        raise ValueError("no snapshot frames to analyse")
    return 0.5 * (edges[1:] + edges[:-1]), acc / nfr


def structure(paths, *, frames=(-1,), r_max: float = 3.0, nbins: int = 150,
              dz: float = 0.25, tap: int | None = None) -> StructureResult:
    """g(r) and phi(z) of the chosen frames (or the frame of ``tap``) of every dump."""
    paths = [Path(p) for p in paths]
    r, g = radial_distribution(paths, frames=frames, r_max=r_max, nbins=nbins, tap=tap)
    z, phi = packing_profile(paths, frames=frames, dz=dz, tap=tap)
    return StructureResult(r, g, z, phi, frames=len(paths) * (1 if tap is not None else len(frames)))

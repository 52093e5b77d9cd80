"""One replica through LIGGGHTS: the LAMMPS leg's protocol in the granular community's DEM code.

LIGGGHTS (3.8, Debian's ``liggghts`` package) has no Python module: a replica is one run of
the ``liggghts`` binary on ``lammps_inputs/liggghts_bed.in`` under a timeout, and its
output files are read back. The physics is the LAMMPS leg's (``validation.lammps_engine``):

* the same prepared bed (the data file that ``export_bed`` writes), tap 0 as read;
* frictionless Hertz spheres and wall with one constant restitution e; LIGGGHTS' Young's
  modulus is converted from the scene's LAMMPS stiffness k (:func:`youngs_modulus`), so the
  elastic contact, hence the contact time and the timestep guard, is the same; or, with
  ``damping = "viscoelastic"``, ``hertz/stiffness`` with kn = k and gamman = eta_n0, which is
  LAMMPS' viscoelastic Hertz contact (the bed's data file gains a second atom type, the
  wall's, whose gamman is the wall's eta_n0);
* each tap adds A sqrt(g a) (``edmd.simulation.tap_velocity``) to v_z of every sphere with
  centre z < ``layer_height``; the interval runs whole, or (``settle = "kinetic_energy"``)
  until KE per sphere falls below the threshold, checked every ``settle_check_interval``;
* measured at the end of each interval from positions written at full precision: V, the
  bulk volume, the kinetic energy, and the largest overlap (pair or wall) sampled every
  ``overlap_check_every`` steps during the interval.

Only the Hertz contact is offered: LIGGGHTS' Hooke model takes its stiffness from a
characteristic velocity, which is another parametrisation than LAMMPS' ``hooke k``.
A failed run raises :class:`LiggghtsError` with LIGGGHTS' own ERROR line; an overlap above
``max_overlap_fraction`` raises :class:`LiggghtsOverlapError` (LIGGGHTS has no ``fix halt``:
the guard is applied when the run has ended).
"""
from __future__ import annotations

import ctypes
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from edmd.simulation import tap_velocity

from .lammps_data import read_data_file
from .lammps_engine import LammpsTapSeries, inputs_dir
from .lammps_runtime import LammpsError
from .lammps_scene import LammpsParams
from .liggghts_scene import POISSON_RATIO

__all__ = ["LiggghtsError", "LiggghtsMissing", "LiggghtsOverlapError", "POISSON_RATIO", "find_liggghts",
           "liggghts_version", "youngs_modulus", "run_liggghts_taps", "INSTALL_HINT"]


def _die_with_parent() -> None:
    """In the LIGGGHTS child, before exec: be sent SIGTERM when the process that started it dies.

    A pool worker stopped by an interrupted run is killed without running any cleanup, and
    its LIGGGHTS would otherwise finish its taps as an orphan (minutes of CPU time each).
    Linux's prctl(PR_SET_PDEATHSIG); elsewhere nothing.
    """
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG


def run_tied(cmd, **kwargs) -> subprocess.CompletedProcess:
    """``subprocess.run`` of a child that does not outlive its parent (:func:`_die_with_parent`)."""
    return subprocess.run(cmd, preexec_fn=_die_with_parent, **kwargs)


INSTALL_HINT = ("install it with `apt-get update && apt-get install -y liggghts` (Debian/Ubuntu, as root; "
                "setup.sh does this when it can), or put a `liggghts` binary on PATH")
_ERROR = re.compile(r"^ERROR.*$", re.MULTILINE)


class LiggghtsError(LammpsError):
    """LIGGGHTS failed; the message carries its ERROR line (or the last lines of its output)."""


class LiggghtsMissing(LiggghtsError):
    """No ``liggghts`` binary on this machine; the message says how to install it."""


class LiggghtsOverlapError(LiggghtsError):
    """An overlap exceeded ``max_overlap_fraction``; the message says what to change."""


def find_liggghts() -> str:
    """The path of the ``liggghts`` binary (``$TAPSUITE_LIGGGHTS`` first, then PATH)."""
    path = os.environ.get("TAPSUITE_LIGGGHTS") or shutil.which("liggghts")
    if not path or not os.access(path, os.X_OK):
        raise LiggghtsMissing(f"LIGGGHTS is not installed here (no `liggghts` on PATH): {INSTALL_HINT}")
    return path


def liggghts_version() -> str:
    """E.g. 'LIGGGHTS-PUBLIC 3.8.0', from the binary's banner."""
    # -log none and a scratch cwd: LIGGGHTS writes log.liggghts into the working folder otherwise
    out = subprocess.run([find_liggghts(), "-log", "none", "-h"], capture_output=True, text=True, timeout=60,
                         cwd=tempfile.gettempdir()).stdout
    m = re.search(r"Version\s+([^,)]+)", out)
    return m.group(1).strip() if m else "unknown"


def youngs_modulus(params: LammpsParams, poisson: float = POISSON_RATIO) -> float:
    """LIGGGHTS' Young's modulus whose Hertz contact is LAMMPS' ``hertz k``.

    LIGGGHTS: F = 4/3 Y* sqrt(R*) delta^(3/2), Y* = E / (2 (1 - nu^2)) for two equal
    materials (sphere-sphere and sphere-wall alike); LAMMPS: F = k sqrt(R_eff) delta^(3/2),
    with R* = R_eff for both contacts. Equal forces: E = 3 (1 - nu^2) k / 2.
    """
    if params.contact_model != "hertz":
        raise LiggghtsError(f"the LIGGGHTS leg offers the Hertz contact only, not {params.contact_model!r} "
                            f"({params.source}): LIGGGHTS' Hooke stiffness depends on a characteristic "
                            "velocity, another parametrisation than LAMMPS' hooke k")
    return 1.5 * (1.0 - poisson ** 2) * float(params.stiffness)


def _read_dump(path: Path, n: int) -> tuple[np.ndarray, np.ndarray]:
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS")) + 1
    rows = np.array([line.split() for line in lines[start:start + n]], dtype=np.float64)
    if rows.shape != (n, 7):
        raise LiggghtsError(f"{path}: expected {n} atoms with id x y z vx vy vz, got {rows.shape}")
    rows = rows[np.argsort(rows[:, 0])]
    return rows[:, 1:4].copy(), rows[:, 4:7].copy()


def configuration_overlap(x: np.ndarray, box: tuple[float, float]) -> float:
    """Largest overlap (pair, with periodic x and y, or wall), diameters; negative: a gap."""
    lx, ly = box
    pts = np.column_stack([np.mod(x[:, 0], lx), np.mod(x[:, 1], ly), x[:, 2]])
    tree = cKDTree(pts, boxsize=[lx, ly, 4.0 * (pts[:, 2].max() + 2.0)])
    d, _ = tree.query(pts, k=2)
    return max(float(1.0 - d[:, 1].min()), float(0.5 - x[:, 2].min()))


def run_liggghts_taps(data_file: str | os.PathLike, amplitude: float, *, params: LammpsParams,
                      restitution: float, taps: int, interval: float, layer_height: float = 1.0,
                      gravity: float = 1.0, timeout: float | None = 3600.0,
                      workdir: str | os.PathLike | None = None, snapshot_every: int = 0,
                      poisson: float = POISSON_RATIO) -> LammpsTapSeries:
    """Run ``taps`` taps of ``amplitude`` on the bed of ``data_file`` in LIGGGHTS (module doc).

    Returns the LAMMPS leg's series type with ``meta["engine"] = "liggghts"``. ``workdir``
    (default: a temporary folder, removed afterwards) receives the input's output files and
    LIGGGHTS' log; a run longer than ``timeout`` seconds is killed and reported.
    ``snapshot_every`` = K > 0 keeps frames ``(tap, positions, velocities, box)`` at taps 0, K,
    2K, ... and the last in ``series.frames``, as the LAMMPS leg does. ``poisson``: Poisson's
    ratio of spheres and wall (``[liggghts] poisson_ratio``; the Young's modulus compensates it).
    """
    if isinstance(taps, bool) or not isinstance(taps, int) or taps < 0:
        raise ValueError(f"taps must be an integer >= 0, not {taps!r}")
    if not (math.isfinite(amplitude) and amplitude >= 0):
        raise ValueError(f"tap amplitude must be finite and >= 0, not {amplitude!r}")
    viscoelastic = params.damping == "viscoelastic"
    if not viscoelastic and not 0.0 < restitution <= 1.0:
        raise ValueError(f"restitution must lie in (0, 1], not {restitution!r}")
    if not gravity > 0:
        raise ValueError(f"the LIGGGHTS leg needs gravity > 0, not {gravity!r}")
    if not 0.0 <= poisson < 0.5:
        raise ValueError(f"Poisson's ratio must lie in [0, 0.5), not {poisson!r}")
    data_file = Path(data_file).resolve()
    if not data_file.is_file():
        raise FileNotFoundError(f"LIGGGHTS data file {data_file} does not exist")
    binary = find_liggghts()
    dt = params.timestep
    every = params.overlap_steps
    interval_steps = max(1, round(interval / dt))
    if params.settle == "kinetic_energy":
        chunk = max(every, round(params.settle_check_interval / dt) // every * every)
    else:
        chunk = -(-interval_steps // every) * every  # the whole interval, a whole number of checks
    chunks = max(1, -(-interval_steps // chunk))
    bed = read_data_file(data_file)  # the LAMMPS leg's reader: positions and velocities by atom ID
    x0, v0, box = bed.positions, bed.velocities, bed.box[:2]
    n = len(x0)

    own = workdir is None
    out = Path(tempfile.mkdtemp(prefix="tapsuite-liggghts-")) if own else Path(workdir)
    out.mkdir(parents=True, exist_ok=True)
    for p in [out / "taps.txt", *out.glob("tap_*.dump")]:
        p.unlink(missing_ok=True)
    contact = {"viscoelastic": "0"}
    if viscoelastic:
        # hertz/stiffness's wall takes its gamman from a second atom type (the wall's eta_n0)
        text = data_file.read_text()
        if "\n1 atom types\n" not in text:
            raise ValueError(f"LIGGGHTS data file {data_file}: the viscoelastic contact needs a one-type bed "
                             "(its wall is atom type 2), and this file does not say '1 atom types'")
        data_file = out / "bed-with-wall-type.data"
        data_file.write_text(text.replace("\n1 atom types\n", "\n2 atom types\n", 1))
        contact = {"viscoelastic": "1",
                   "kn": repr(float(params.stiffness)), "gamman": repr(float(params.damping_coefficient)),
                   "gamman_wall": repr(float(params.wall_damping_coefficient))}
    variables = {
        **contact,
        "data_file": data_file, "out_dir": out.resolve(), "youngs_modulus": repr(youngs_modulus(params, poisson)),
        "poisson": repr(float(poisson)), "restitution": repr(float(restitution)), "gravity": repr(float(gravity)),
        "dt": repr(dt), "skin": repr(params.neighbor_skin),
        "layer_height": repr(float(np.nextafter(float(layer_height), -np.inf))),  # z < h, as the engine
        "tap_velocity": repr(tap_velocity(amplitude, gravity)), "taps": str(taps),
        "chunk_steps": str(chunk), "chunks": str(chunks), "overlap_every": str(every),
        "overlap_repeat": str(chunk // every), "settle_by_ke": str(int(params.settle == "kinetic_energy")),
        "settle_ke": repr(params.settle_kinetic_energy),
    }
    for k, v in variables.items():
        if any(c.isspace() for c in str(v)):
            raise ValueError(f"LIGGGHTS variable {k} = {str(v)!r} contains whitespace, which its input cannot hold")
    cmd = [binary, "-in", str(inputs_dir() / "liggghts_bed.in"), "-log", str(out / "log.liggghts"),
           "-screen", "none", "-nocite"]
    for k, v in variables.items():
        cmd += ["-var", k, str(v)]
    try:
        if taps:
            try:
                run = run_tied(cmd, cwd=out, capture_output=True, text=True, timeout=timeout)
            except subprocess.TimeoutExpired:
                raise LiggghtsError(f"LIGGGHTS did not finish {taps} taps of N = {n} within {timeout:g} s; "
                                    f"raise the timeout or run fewer taps (log: {out / 'log.liggghts'})") from None
            log = (out / "log.liggghts").read_text(errors="replace") if (out / "log.liggghts").exists() else ""
            if run.returncode != 0:
                found = _ERROR.findall(log + "\n" + run.stdout + "\n" + run.stderr)
                tail = "\n".join((log or run.stdout + run.stderr).strip().splitlines()[-5:])
                raise LiggghtsError(f"LIGGGHTS exited with status {run.returncode}: "
                                    + (found[-1] if found else f"no ERROR line; its last lines:\n{tail}"))
        series = _collect(out, taps, n, x0, v0, box, int(snapshot_every))
    finally:
        if own:
            shutil.rmtree(out, ignore_errors=True)
    series.meta.update({
        "engine": "liggghts", "engine_version": liggghts_version(), "amplitude": float(amplitude),
        "interval": float(interval), "interval_steps": interval_steps, "restitution": float(restitution),
        "gravity": float(gravity), "layer_height": float(layer_height), "youngs_modulus": youngs_modulus(params, poisson),
        "poisson_ratio": float(poisson), **params.to_dict()})
    worst = float(np.nanmax(series.max_overlap[1:])) if taps else -math.inf
    if worst > params.max_overlap_fraction:
        i = int(np.nanargmax(series.max_overlap[1:])) + 1
        raise LiggghtsOverlapError(
            f"LIGGGHTS: an overlap of {worst:.4g} diameters during tap {i} exceeds "
            f"[{params.table}].max_overlap_fraction = {params.max_overlap_fraction:g} ({params.source}). Stiffen "
            f"the contact: lower [{params.table}].contact_time (now {params.contact_time:.4g}); or lower the tap "
            "amplitude; "
            "or, if such overlaps are acceptable, raise max_overlap_fraction")
    return series


def _collect(out: Path, taps: int, n: int, x0: np.ndarray, v0: np.ndarray, box,
             snapshot_every: int = 0) -> LammpsTapSeries:
    lx, ly = box
    frames = []

    def keep(i, x, v):
        if snapshot_every > 0 and (i % snapshot_every == 0 or i == taps):
            frames.append((i, x, v, (lx, ly, None)))

    keep(0, x0, v0)
    vols, bulk, ke, ovl = (np.full(taps + 1, np.nan) for _ in range(4))
    steps = np.zeros(taps + 1, dtype=np.int64)
    tapped = np.zeros(taps + 1, dtype=np.int64)
    vols[0], bulk[0] = lx * ly * (float(x0[:, 2].max()) + 0.5), lx * ly * 2.0 * float(x0[:, 2].mean())
    ke[0] = 0.5 * float(np.sum(v0 * v0))  # the bed as read, as the LAMMPS leg measures it
    ovl[0] = max(0.0, configuration_overlap(x0, box))  # as the LAMMPS leg: a gap is no overlap
    if taps:
        rows = [line.split() for line in (out / "taps.txt").read_text().splitlines() if line.strip()]
        for _, tap, count, nsteps, seen in rows:
            i = int(tap)
            if int(count) >= 0:
                tapped[i] = int(count)
                ovl[i] = -math.inf
            else:
                steps[i] += int(nsteps)
                ovl[i] = max(ovl[i], float(seen))
        for i in range(1, taps + 1):
            x, v = _read_dump(out / f"tap_{i}.dump", n)
            vols[i], bulk[i] = lx * ly * (float(x[:, 2].max()) + 0.5), lx * ly * 2.0 * float(x[:, 2].mean())
            ke[i] = 0.5 * float(np.sum(v * v))
            ovl[i] = max(ovl[i], configuration_overlap(x, box))
            keep(i, x, v)
    return LammpsTapSeries(vols, bulk, ke, steps, ovl, tapped, x0, {}, frames)

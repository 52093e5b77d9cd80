"""The one gate every array enters the analysis through: shape, size, finiteness, the
NaN rows of incomplete replicas, positivity, each error naming what is at fault.

:func:`checked` is the gate; :func:`clean_ensemble` (``volumes[replica, tap]``),
:func:`check_series` (a 1-d trajectory) and :func:`as_sample` (a 1-d sample) are its three
uses, re-exported by the modules that introduced them (analysis.convergence, .ergodicity,
.ks). Imports nothing of ours.
"""

from __future__ import annotations

import numpy as np

__all__ = ["checked", "clean_ensemble", "check_series", "as_sample"]


def _where(name: str, amplitude) -> str:
    return name + (f" at A={amplitude!r}" if amplitude is not None else "")


def checked(x, *, name: str, ndim: int, amplitude=None, min_length: int = 1, what: str | None = None,
            nan_rows: bool = False, positive: bool = False, index: str = "tap") -> tuple[np.ndarray, int]:
    """``x`` as float64 with ``ndim`` dimensions, validated; returns (array, dropped rows).

    ``nan_rows`` (2-d): whole NaN rows (incomplete replicas) are dropped and counted; a NaN
    in an otherwise complete row is an error. Otherwise any NaN or infinity is an error.
    ``positive``: every kept value must be > 0. ``what`` names the expected form in the
    shape error; ``index`` names a 1-d array's index in the finiteness error.
    """
    where = _where(name, amplitude)
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != ndim:
        raise ValueError(f"{where} must be {what or f'a {ndim}-d array'}, got shape {a.shape}")
    if ndim == 1:
        if a.size < min_length:
            raise ValueError(f"{where} is empty: it must be {what or 'a non-empty 1-d array'}"
                             if min_length == 1 and a.size == 0
                             else f"{where} has {a.size} values, needs at least {min_length}")
        bad = ~np.isfinite(a)
        if bad.any():
            raise ValueError(f"{where}: NaN or infinite value at {index} {int(np.argmax(bad))}")
        return a, 0
    if 0 in a.shape:
        raise ValueError(f"{where} is empty (shape {a.shape})")
    if np.isinf(a).any():
        r, t = np.argwhere(np.isinf(a))[0]
        raise ValueError(f"{where}: infinite value at replica {r}, tap {t}")
    nan = np.isnan(a)
    full = nan.all(axis=1) if nan_rows else np.zeros(a.shape[0], dtype=bool)
    partial = nan.any(axis=1) & ~full
    if partial.any():
        r = int(np.flatnonzero(partial)[0])
        t = int(np.flatnonzero(nan[r])[0])
        raise ValueError(
            f"{where}: NaN at replica {r}, tap {t} in a row that is otherwise complete "
            f"({int(partial.sum())} such rows); only whole incomplete rows may be NaN")
    kept = a[~full]
    if kept.shape[0] == 0:
        raise ValueError(f"{where}: every replica row is NaN (no completed replicas)")
    if positive and (kept <= 0).any():
        r, t = np.argwhere(kept <= 0)[0]
        raise ValueError(f"{where}: non-positive volume at (kept) replica {r}, tap {t}")
    return kept, int(full.sum())


def clean_ensemble(volumes, *, name: str = "volumes", amplitude=None) -> tuple[np.ndarray, int]:
    """Validate ``volumes[replica, tap]``; drop all-NaN rows (incomplete replicas).

    Returns (clean array, number of dropped rows). A NaN anywhere else is an error
    naming the amplitude, replica and tap.
    """
    return checked(volumes, name=name, ndim=2, amplitude=amplitude, what="a 2-d array [replica, tap]",
                   nan_rows=True, positive=True)


def check_series(x, name: str = "trajectory", amplitude=None, min_length: int = 2) -> np.ndarray:
    """A finite 1-d series of at least ``min_length`` values."""
    return checked(x, name=name, ndim=1, amplitude=amplitude, min_length=min_length, what="a 1-d series")[0]


def as_sample(x, name: str) -> np.ndarray:
    """A finite, non-empty 1-d sample."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1 and a.size and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values (at index {int(np.argmax(~np.isfinite(a)))})")
    return checked(a, name=name, ndim=1, what="a 1-d sample", index="index")[0]

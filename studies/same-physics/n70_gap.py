"""The n70 gap tap by tap: how the DEM legs differ from EDMD on the same 70 beds.

    python studies/same-physics/n70_gap.py          # reads n70/*.h5, writes n70/gap.json and n70/gap.md

`tapsuite compare` judges the gap on the last two taps (`--tail 2`), pooled. This asks three
things of the same pairs that the verdict's reader needs (README, "Verdicts"):

* **Is it a state or a transient?** The paired Δφ/φ at every tap (0 = the prepared bed that
  every engine starts from, so there the gap must be ~0) and the least-squares slope of the
  per-pair gap over taps 1-3, with its error from the pairs' spread (each pair's slope, then
  the mean and its standard error: the taps of one bed are correlated).
* **Do a few beds carry it?** Per amplitude the mean with its standard error, the median with
  the Wilcoxon signed-rank p, the mean without the pairs beyond 3.5 scaled MADs (named), and
  how many pairs lie beyond ±1 %.
* **What does EDMD's reading of V add?** EDMD reads V at the rule's stop, its top sphere
  somewhere in its bounce; the DEM legs read a bed at rest. ``edmd-rest.h5`` (when present) is
  the same EDMD trajectories, bitwise, with V read at the bottom of every sphere's bounce over
  2 time units after the stop (``tc1e-3-rest.toml``): the paired V(rest) − V(stop) on the beds it
  holds is that reading's offset alone.
* **Where in the bed is it?** V is the top sphere's height (max z + 1/2) and the bulk volume the
  centre of mass's (2 <z>), both times the base area: their difference per bed, the surface's
  width ``w = (V - V_bulk) / (Lx Ly)`` in diameters, says whether a DEM bed that is denser in
  the bulk but no denser by V has a rougher top (paired Δw, DEM - EDMD).

Every number is the tail's mean over taps 2-3 per pair (the verdict's) unless the tap is named;
errors are one standard error over the pairs. Stores still being written are read as they are
(set HDF5_USE_FILE_LOCKING=FALSE to read one while tapsuite writes it).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import stats

from analysis.io import load_volumes

HERE = Path(__file__).resolve().parent / "n70"
LEGS = ("lammps-tc1e-3", "liggghts-tc1e-3")
TAIL = (2, 3)          # the taps the verdict reads (tapsuite compare --tail 2 of 3 taps)
OUTLIER_MADS = 3.5     # a pair this many scaled MADs from the median is named and left out once


def _mean_se(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    return {"mean": float(x.mean()), "se": float(x.std(ddof=1) / np.sqrt(x.size))}


def _pairs(ref: dict, leg: dict, a: float, measure: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(replica indices, EDMD volumes, leg volumes) of the pairs complete in both stores."""
    e, d = ref[measure].ensembles[a], leg[measure].ensembles[a]
    n = min(len(e), len(d))
    e, d = e[:n], d[:n]
    ok = np.isfinite(e).all(axis=1) & np.isfinite(d).all(axis=1)
    return np.flatnonzero(ok), e[ok], d[ok]


def gap_rows(ref: dict, leg: dict, a: float, measure: str) -> dict:
    """The paired Δφ/φ (%) of one leg, measure and amplitude: per tap, its trend, its tails."""
    idx, e, d = _pairs(ref, leg, a, measure)
    rel = 100.0 * (e / d - 1.0)                 # Δφ/φ = V_edmd / V_dem - 1 (φ ∝ 1/V), in %
    tail = rel[:, list(TAIL)].mean(axis=1)
    per_tap = [_mean_se(rel[:, t]) for t in range(rel.shape[1])]
    taps = np.arange(1, rel.shape[1], dtype=float)
    slopes = np.polyfit(taps, rel[:, 1:].T, 1)[0]          # each pair's gap against its taps 1-3
    med = float(np.median(tail))
    mad = float(stats.median_abs_deviation(tail, scale="normal"))
    far = np.abs(tail - med) > OUTLIER_MADS * mad
    w = stats.wilcoxon(tail) if tail.size >= 6 else None
    return {"pairs": int(tail.size),
            "tail": _mean_se(tail),
            "median": med, "wilcoxon_p": float(w.pvalue) if w is not None else None,
            "without_outliers": _mean_se(tail[~far]),
            "outliers": [{"replica": int(i), "gap_percent": float(g)} for i, g in zip(idx[far], tail[far])],
            "beyond_1_percent": int((np.abs(tail) > 1.0).sum()),
            "per_tap": per_tap,
            "slope_per_tap": _mean_se(slopes)}


def width_rows(ref: dict, leg: dict, a: float, area: float) -> dict:
    """The surface width w = (V - V_bulk) / area (a) over the tail: EDMD's, the leg's, paired Δw."""
    _, ev, dv = _pairs(ref, leg, a, "volume")
    _, eb, db = _pairs(ref, leg, a, "bulk_volume")
    n = min(len(ev), len(eb))    # the same complete pairs in both measures (both stored per unit)
    t = list(TAIL)
    we = ((ev[:n] - eb[:n]) / area)[:, t].mean(axis=1)
    wd = ((dv[:n] - db[:n]) / area)[:, t].mean(axis=1)
    return {"edmd": _mean_se(we), "dem": _mean_se(wd),
            "paired": _mean_se(wd - we)}


def _pm(x: dict, digits: int = 2) -> str:
    return f"{x['mean']:+.{digits}f} ± {x['se']:.{digits}f}"


def markdown(out: dict) -> str:
    lines = ["# The n70 gap tap by tap (`python studies/same-physics/n70_gap.py`)", "",
             "Paired Δφ/φ = DEM − EDMD in % of φ (one standard error over the pairs); tap 0 is the "
             "prepared bed every engine starts from. Tail: the mean of taps 2-3 per pair (the verdict's).", ""]
    if "rest" in out:
        lines += ["## EDMD's V at rest against at the stop (the same trajectories)", "",
                  "Paired Δφ/φ = rest − stop in % (`edmd-rest.h5` against `edmd.h5`); tap 0 is the "
                  "prepared bed, which the rest scene reads over the window too.", "",
                  "| measure | A | pairs | " + " | ".join(f"tap {t}" for t in range(4)) + " | tail |",
                  "|---|---|---|---|---|---|---|---|"]
        for a, r in out["rest"].items():
            for m, g in r.items():
                lines.append(f"| {'V' if m == 'volume' else 'bulk'} | {a} | {g['pairs']} | "
                             + " | ".join(_pm(t, 4) for t in g["per_tap"]) + f" | {_pm(g['tail'], 4)} |")
        lines.append("")
    for ref_name, legs in out["legs"].items():
        lines += _gap_tables(ref_name, legs)
    return "\n".join(lines) + "\n"


def _gap_tables(ref_name: str, legs: dict) -> list[str]:
    lines = []
    for measure in ("volume", "bulk_volume"):
        name = "V" if measure == "volume" else "the bulk volume"
        lines += [f"## From {name}, against `{ref_name}`", "",
                  "| leg | A | pairs | tap 0 | tap 1 | tap 2 | tap 3 | slope per tap (taps 1-3) | tail mean | "
                  "median (Wilcoxon p) | without outliers (named) | beyond ±1 % |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for leg, by_a in legs.items():
            for a, r in by_a.items():
                g = r[measure]
                named = ", ".join(f"{o['replica']} ({o['gap_percent']:+.1f} %)" for o in g["outliers"]) or "none"
                p = "n/a" if g["wilcoxon_p"] is None else f"{g['wilcoxon_p']:.2g}"
                lines.append(f"| {leg} | {a} | {g['pairs']} | " + " | ".join(_pm(t) for t in g["per_tap"])
                             + f" | {_pm(g['slope_per_tap'])} | {_pm(g['tail'])} | {g['median']:+.2f} ({p}) | "
                             f"{_pm(g['without_outliers'])} ({named}) | {g['beyond_1_percent']} |")
        lines.append("")
    lines += [f"## The surface width, against `{ref_name}`", "",
              "w = (V − V_bulk) / (Lx Ly) = max z + 1/2 − 2⟨z⟩, in diameters a, over the tail; "
              "Δw = DEM − EDMD on the same beds.", "",
              "| leg | A | w EDMD (a) | w DEM (a) | Δw (a) |", "|---|---|---|---|---|"]
    for leg, by_a in legs.items():
        for a, r in by_a.items():
            w = r["width"]
            lines.append(f"| {leg} | {a} | {_pm(w['edmd'], 3)} | {_pm(w['dem'], 3)} | {_pm(w['paired'], 3)} |")
    return lines + [""]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", type=Path, default=HERE,
                    help="the folder with edmd.h5 (and edmd-rest.h5, when run) and the legs' stores")
    args = ap.parse_args(argv)
    measures = ("volume", "bulk_volume")
    refs = {"edmd.h5": {m: load_volumes(args.folder / "edmd.h5", measure=m) for m in measures}}
    stop = refs["edmd.h5"]
    rest = args.folder / "edmd-rest.h5"
    amplitudes = stop["volume"].amplitudes
    area = float(np.prod(stop["volume"].box_lengths))
    out = {"folder": str(args.folder), "tail_taps": list(TAIL), "outlier_mads": OUTLIER_MADS, "legs": {}}
    if rest.exists():
        at_rest = {m: load_volumes(rest, measure=m) for m in measures}
        # rest against stop on the same trajectories: the gap's own pairing, EDMD against itself
        out["rest"] = {f"{a:g}": {m: gap_rows(stop, at_rest, a, m) for m in measures} for a in amplitudes}
    for leg in LEGS:
        stores = {m: load_volumes(args.folder / f"{leg}.h5", measure=m) for m in measures}
        for name, ref in refs.items():
            out["legs"].setdefault(name, {})[leg] = {
                f"{a:g}": {"volume": gap_rows(ref, stores, a, "volume"),
                           "bulk_volume": gap_rows(ref, stores, a, "bulk_volume"),
                           "width": width_rows(ref, stores, a, area)}
                for a in amplitudes}
    (args.folder / "gap.json").write_text(json.dumps(out, indent=1) + "\n")
    (args.folder / "gap.md").write_text(markdown(out))
    print(markdown(out))


if __name__ == "__main__":
    main()

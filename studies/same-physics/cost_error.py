"""Cost of each contact time against the error it buys (docs/speed-accuracy.md, same physics).

    python studies/same-physics/cost_error.py        # writes cost-error.md and cost-error.json here

For each DEM leg and contact time of the study: the timesteps per settled tap (mean over every
measured tap of its store), the CPU seconds per timestep measured by
``benchmarks/bench_engines.py --contact-times`` (``benchmarks/results/engines-contact-times.json``:
every engine in one run, on one bed), their product (the CPU seconds per settled tap of the
study), and the error that contact time buys: the paired difference of phi to the EDMD leg
at each amplitude (``tapsuite compare`` of the series, ``compare-<leg>/comparisons.json``),
and the same for the t_c -> 0 extrapolation. EDMD's row has its events per tap and CPU per
event from the same two sources. What is not there yet (a leg still running) is "pending".
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from analysis.render import format_value
from analysis.store import open_results
from validation.contact_series import VERDICT_PAIRS

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
BENCH = ROOT / "benchmarks" / "results" / "engines-contact-times.json"
LEGS = ("lammps", "liggghts")
CONTACT_TIMES = ("1e-2", "3e-3", "1e-3")
MEASURES = (("volume", "V"), ("bulk_volume", "bulk V"))


def _per_tap(path: Path) -> tuple[float, float, int] | None:
    """(mean, s.e.) of the events (EDMD) or timesteps (DEM) per measured tap, and the taps."""
    if not path.exists():
        return None
    r = open_results(path)
    counts = []
    for a in r.amplitudes:
        done = r.completed(a)
        ev = r.events(a)[done][:, 1:]
        counts.append(ev.ravel())
    x = np.concatenate(counts).astype(float) if counts else np.array([])
    if x.size == 0:
        return None
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else math.nan, int(x.size)


def _bench() -> dict:
    """CPU seconds per event or timestep, by engine label ("edmd", "lammps t_c=0.01", ...)."""
    if not BENCH.exists():
        return {}
    doc = json.loads(BENCH.read_text())
    out = {}
    for run in doc.get("runs", []):
        for name, row in run["engines"].items():
            if row.get("events_per_tap"):
                out[name] = row["cpu_per_tap"] / row["events_per_tap"]
    return out


def _series(leg: str) -> dict | None:
    f = HERE / f"compare-{leg}" / "comparisons.json"
    if not f.exists():
        return None
    doc = json.loads(f.read_text())
    for s in doc.get("contact_time_series", []):
        if s["engine"] == leg:
            return s
    return None


def _errors(series: dict | None, tc: float) -> dict:
    """{measure: "Δφ/φ at A1, A2, ... (%)"} at contact time ``tc`` (None: the t_c -> 0 value)."""
    if series is None:
        return {}
    out = {}
    for m, _ in MEASURES:
        cells = []
        for r in (x for x in series["rows"] if x["measure"] == m):
            if tc is None:
                d, se = r["extrapolated"], r["extrapolated_se"]
            else:
                k = next((i for i, t in enumerate(series["contact_times"]) if math.isclose(t, tc)), None)
                if k is None:
                    continue
                d, se = r["differences"][k], r["differences_se"][k]
            cells.append((r["amplitude"], 100 * d / r["phi_reference"], 100 * se / r["phi_reference"], r["n"]))
        if cells:
            out[m] = cells
    return out


def table() -> tuple[list[str], dict]:
    per_event = _bench()
    rows = []
    edmd = _per_tap(HERE / "edmd.h5")
    e_cpu = edmd[0] * per_event["edmd"] if edmd and "edmd" in per_event else None
    rows.append({"engine": "edmd", "t_c": None, "per_tap": edmd, "cpu_per_unit": per_event.get("edmd"),
                 "cpu_per_tap": e_cpu, "errors": {}})
    for leg in LEGS:
        s = _series(leg)
        for tcs in CONTACT_TIMES:
            tc = float(tcs)
            per = _per_tap(HERE / f"{leg}-tc{tcs}.h5")
            unit = per_event.get(f"{leg} t_c={tc:g}")
            rows.append({"engine": leg, "t_c": tc, "per_tap": per, "cpu_per_unit": unit,
                         "cpu_per_tap": per[0] * unit if per and unit else None, "errors": _errors(s, tc)})
        rows.append({"engine": leg, "t_c": 0.0, "per_tap": None, "cpu_per_unit": None, "cpu_per_tap": None,
                     "errors": _errors(s, None)})

    def err(row, m):
        cells = row["errors"].get(m)
        if not cells:
            return "pending" if row["engine"] != "edmd" else "reference"
        pairs = min(c[3] for c in cells)
        note = f" ({pairs} pairs: provisional)" if pairs < VERDICT_PAIRS else ""
        return ", ".join(f"{c[1]:+.2f} ± {c[2]:.2f}" for c in cells) + note

    amps = sorted({c[0] for r in rows for cells in r["errors"].values() for c in cells})
    lines = ["| engine | t_c (sqrt(a/g)) | events or steps per settled tap (± s.e., taps) | CPU s per event or step "
             "(bench) | CPU s per settled tap | × EDMD | "
             + " | ".join(f"Δφ/φ {w} (%) at A = {', '.join(f'{a:g}' for a in amps) or '...'}" for _, w in MEASURES)
             + " |", "|" + "---|" * 8]
    for r in rows:
        tc = "—" if r["t_c"] is None else ("-> 0 (extrapolated)" if r["t_c"] == 0 else f"{r['t_c']:g}")
        per = ("—" if r["t_c"] == 0 else "pending") if r["per_tap"] is None else \
            f"{format_value(r['per_tap'][0], r['per_tap'][1])} ({r['per_tap'][2]})"
        unit = "—" if r["cpu_per_unit"] is None else f"{r['cpu_per_unit']:.3g}"
        cpu = "—" if r["cpu_per_tap"] is None else f"{r['cpu_per_tap']:.3g}"
        ratio = "—" if r["cpu_per_tap"] is None or not e_cpu else f"{r['cpu_per_tap'] / e_cpu:.3g}"
        lines.append(f"| {r['engine']} | {tc} | {per} | {unit} | {cpu} | {ratio} | "
                     + " | ".join(err(r, m) for m, _ in MEASURES) + " |")
    return lines, {"rows": rows, "bench": str(BENCH.relative_to(ROOT)), "amplitudes": amps}


def main() -> int:
    lines, doc = table()
    head = ["# Cost of each contact time against the error it buys", "",
            "Written by `python studies/same-physics/cost_error.py` from the study's stores, "
            "`compare-lammps/`, `compare-liggghts/` and `benchmarks/results/engines-contact-times.json`. "
            "Δφ/φ: the paired difference to EDMD (DEM minus EDMD, taps 2-3 of each replica) ± its "
            "standard error, at each amplitude, over the replicas complete at every contact time of "
            "the leg (the series' pairs: fewer than 10 is provisional). CPU s per settled tap = the store's mean count per tap "
            "x the benchmark's CPU s per count (one bed, one run, every engine on the same machine "
            "minute).", ""]
    (HERE / "cost-error.md").write_text("\n".join(head + lines) + "\n", encoding="utf-8")
    (HERE / "cost-error.json").write_text(json.dumps(doc, indent=1, default=float) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

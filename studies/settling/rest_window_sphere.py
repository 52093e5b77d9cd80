"""Probe: the rest window's V as the smallest top of the bed, or as each sphere's own bottom?

    python studies/settling/rest_window_sphere.py run A FIRST_BED END_BED   # appends to rest-window/sphere-A<A>.jsonl
    python studies/settling/rest_window_sphere.py summary                   # prints the table docs/settling.md quotes

The same beds and states as ``rest_window.py`` and the settling study (``scenes/reproduction.toml``'s
replicas, prepared, two warm-up taps under its rule, one more tap; the rule's stop and a
plain wait of 5x its time), each measured over the 2 time units after it, sampled every
0.01, in two ways: ``minmax``, the smallest V = Lx Ly (max z + 1/2) over the samples (the
window's first definition), and ``maxmin``, every sphere's own lowest height over the
samples, V = Lx Ly (the highest of those + 1/2) (the definition adopted, edmd.settling.rest_measure).
``inst`` is V at the instant. The first 14 beds at A' = 3.6 were also sampled every 0.001
(``*0.001``; ``summary`` prints their change: a signed median of ~3e-4 a^3 but an absolute
one of ~0.02, since the copies' trajectories diverge with the sampling, so it mixes the step
and chaos).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from rest_window import DT, HERE, W, rule_and_wait


def measures(sim) -> dict:
    c = sim.copy()
    z = c.positions[:, 2]
    top, lowest = z.max(), z.copy()
    for _ in range(int(round(W / DT))):
        c.advance(DT)
        z = c.positions[:, 2]
        top, lowest = min(top, z.max()), np.minimum(lowest, z)
    return {"minmax0.01": c.area * (top + 0.5), "maxmin0.01": c.area * (lowest.max() + 0.5), "inst": sim.volume}


def run(amplitude: float, beds: range) -> None:
    with open(HERE / f"sphere-A{amplitude:g}.jsonl", "a") as out:
        for bed in beds:
            _, ruled, plain = rule_and_wait(amplitude, bed)
            out.write(json.dumps({"A": amplitude, "bed": bed, "rule": measures(ruled), "plain": measures(plain)}) + "\n")
            out.flush()


def summary() -> str:
    lines = ["| A' | beds | V measured | rule − 5x wait (± s.e.) | median | KS p |", "|---|---|---|---|---|---|"]
    for path in sorted(HERE.glob("sphere-A*.jsonl")):
        recs = {r["bed"]: r for r in map(json.loads, path.read_text().splitlines())}
        rs = [recs[b] for b in sorted(recs)]
        for k, (key, what) in enumerate((("inst", "at the instant"), ("minmax0.01", "smallest top over 2"),
                                         ("maxmin0.01", "each sphere's lowest over 2"))):
            x, y = (np.array([r[side][key] for r in rs]) for side in ("rule", "plain"))
            d = x - y
            head = f"| {rs[0]['A']:g} | {len(rs)} |" if k == 0 else "| | |"
            lines.append(f"{head} {what} | {d.mean():+.3f} ± {d.std(ddof=1) / np.sqrt(len(d)):.3f} | "
                         f"{np.median(d):+.3f} | {stats.ks_2samp(x, y).pvalue:.2g} |")
        fine = [r for r in rs if "maxmin0.001" in r["rule"]]
        for key in ("minmax", "maxmin"):
            for side in ("rule", "plain"):
                d = np.array([r[side][f"{key}0.001"] - r[side][f"{key}0.01"] for r in fine])
                if len(d):
                    lines.append(f"\n{key}, {side}: sampled every 0.001 against 0.01 ({len(fine)} beds): signed "
                                 f"median {np.median(d):+.1e}, absolute median {np.median(abs(d)):.3f}, "
                                 f"largest {abs(d).max():.3f} a^3")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    if sys.argv[1:2] == ["run"]:
        run(float(sys.argv[2]), range(int(sys.argv[3]), int(sys.argv[4])))
    else:
        print(summary())

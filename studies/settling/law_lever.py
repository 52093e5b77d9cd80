"""The restitution law as a settling lever: creep and cost after a tap, law by law.

    python studies/settling/law_lever.py                # every law not yet in law_lever/
    python studies/settling/law_lever.py --summary      # the table of docs/settling.md

One bed of N = 1000 (phi0 = 0.2, seed 1) prepared under each law (plain dynamics for 100
time units), then three taps at A = 6, each followed by 150 time units of plain dynamics
sampled every 5: V, bulk volume, kinetic energy per sphere, cumulative events and CPU
seconds since the tap. One JSON line per sample in law_lever/NAME.jsonl (the first line: the
preparation). The question it answers: does a law with a residual floor (elastic below a
speed) or stronger low-speed dissipation make a settled tap cheap? (docs/settling.md)
A run stops a tap early past 1.5e8 events; `power_u0_0.3` was stopped by hand during its
first tap (t = 75) once its event rate was clear, and `default` during its third (t = 130).
The committed records were made by this code run as a scratch script, under short names
(def, u03, thr03, tab03) that were then relabelled to the law names below.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from edmd.protocol import prepare_bed
from edmd.restitution import Restitution
from edmd.settling import FixedInterval

HERE = Path(__file__).resolve().parent / "law_lever"
LAWS = {
    "default": ("power", {"e0": 0.5, "u0": 1.0, "p": 2.0}),
    "power_u0_0.3": ("power", {"e0": 0.5, "u0": 0.3, "p": 2.0}),
    "threshold_0.3": ("threshold", {"e": 0.5, "u_c": 0.3}),
    "table_floor_0.3": ("table", {"u": [0.0, 0.3, 1.0], "e": [1.0, 1.0, 0.5]}),
}
AMPLITUDE, SEED, TAPS, WAIT, STEP, EVENT_STOP = 6.0, 1, 3, 150.0, 5.0, 1.5e8


def run(name: str) -> None:
    law, params = LAWS[name]
    out = (HERE / f"{name}.jsonl").open("w")
    c0 = time.process_time()
    bed = prepare_bed(1000, 0.2, restitution=Restitution(law, **params), gravity=1.0, settle_time=100.0,
                      seed=SEED, settling=FixedInterval())
    print(json.dumps({"name": name, "prep_cpu": time.process_time() - c0, "V0": bed.volume,
                      "B0": bed.bulk_volume}), file=out, flush=True)
    for tap in range(TAPS):
        bed.tap(AMPLITUDE, 1.0)
        t, events, c0 = 0.0, 0, time.process_time()
        while t < WAIT - 1e-9 and events <= EVENT_STOP:
            events += bed.advance(STEP)
            t += STEP
            print(json.dumps({"name": name, "tap": tap, "t": t, "V": bed.volume, "B": bed.bulk_volume,
                              "ke": bed.kinetic_energy / bed.n, "events": events,
                              "cpu": time.process_time() - c0}), file=out, flush=True)


def summary() -> str:
    lines = ["| law | tap | events per unit time, t = 20-40 | the last 30 units | KE / sphere at 20, 60, end | "
             "bulk V, t = 60 to end | bulk V, t = 20 to end | CPU s to t = 20, 60, end |",
             "|---|---|---|---|---|---|---|---|"]
    for name in LAWS:
        path = HERE / f"{name}.jsonl"
        if not path.exists():
            continue
        rows = [json.loads(x) for x in path.read_text().splitlines()][1:]
        for tap in range(TAPS):
            r = {x["t"]: x for x in rows if x["tap"] == tap}
            if 60.0 not in r:
                continue
            end = max(r)
            rate = lambda a, b: (r[b]["events"] - r[a]["events"]) / (b - a)  # noqa: E731
            lines.append(
                f"| {name} | {tap + 1} | {rate(20.0, 40.0):.2g} | {rate(end - 30, end):.2g} | "
                f"{r[20.0]['ke']:.1e}, {r[60.0]['ke']:.1e}, {r[end]['ke']:.1e} | "
                f"{100 * (r[end]['B'] / r[60.0]['B'] - 1):+.2f} % | {100 * (r[end]['B'] / r[20.0]['B'] - 1):+.2f} % | "
                f"{r[20.0]['cpu']:.1f}, {r[60.0]['cpu']:.1f}, {r[end]['cpu']:.1f} (t = {end:g}) |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--summary", action="store_true", help="print the summary table only")
    ap.add_argument("--law", choices=sorted(LAWS), action="append", help="run this law (again)")
    args = ap.parse_args()
    if not args.summary:
        HERE.mkdir(exist_ok=True)
        for name in args.law or [n for n in LAWS if not (HERE / f"{n}.jsonl").exists()]:
            run(name)
    print(summary())


if __name__ == "__main__":
    main()

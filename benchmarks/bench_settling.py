"""Cost of a settled tap: CPU seconds and events per tap under each settling rule.

    .venv/bin/python benchmarks/bench_settling.py [--json OUT.json] [--sizes 250,1000,4000]
                                                  [--amplitudes 6,8] [--beds 2] [--plain-factor 2]
                                                  [--plain-long-max 1000]

For each bed size N and amplitude A, on ``--beds`` prepared beds of the paper's protocol
(phi0 = 0.2, the default law), one warm-up tap and then one measured tap from the same
tapped state under

* ``fixed20``: the plain engine for 20 time units (the old interval, unsettled: the baseline
  that every ratio below is taken against, run in this process),
* ``converged``: the default settling rule (docs/settling.md),
* ``sleep``: sleeping spheres (fast, biased: docs/settling.md),
* ``plain_long``: the plain wait of ``--plain-factor`` x the converged rule's time (the
  no-shortcut reference of the settling study; skipped above ``--plain-long-max`` spheres,
  default 1000, since at N = 4000 it costs minutes per tap:
  ``--sizes 4000 --plain-long-max 4000 --json benchmarks/results/settling-n4000.json`` measures it).

CPU seconds are process time (the machine is shared), events are the engine's. A timing,
never a test; the numbers go to docs/settling.md and benchmarks/results/settling.json.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys

from _common import add_json_argument, dump, header, ratio, timed, write_json

from edmd import Restitution, Simulation, SleepRule  # noqa: E402
from edmd.protocol import prepare_bed, run_taps  # noqa: E402
from edmd.settling import Converged, FixedInterval, Sleeping  # noqa: E402

LAW = Restitution("power", e0=0.5, u0=1.0, p=2.0)
CAP = 150.0


def one(tapped: dict, box, rule, cap: float) -> dict:
    sim = Simulation.from_state(tapped, box=box, wall=True, gravity=1.0, restitution=LAW, sleep=rule.sleep)
    with timed() as t:
        seen = rule.settle(sim, cap)
    return {"cpu": t.cpu, "events": seen.events, "time": seen.elapsed,
            "settled": seen.settled, "volume": sim.volume, "bulk_volume": sim.bulk_volume}


def bench(n: int, amplitude: float, beds: int, plain_factor: float, plain_long_max: int = 1000) -> dict:
    rows: dict[str, list] = {"fixed20": [], "converged": [], "sleep": [], "plain_long": []}
    for b in range(beds):
        bed = prepare_bed(n, 0.2, restitution=LAW, settle_time=CAP, seed=1000 + b, settling=Converged())
        run_taps(bed, amplitude, taps=1, interval=CAP, settling=Converged())
        bed.tap(amplitude, 1.0)
        tapped, box = bed.state(), bed.box
        rows["fixed20"].append(one(tapped, box, FixedInterval(), 20.0))
        conv = one(tapped, box, Converged(), CAP)
        rows["converged"].append(conv)
        rows["sleep"].append(one(tapped, box, Sleeping(SleepRule()), CAP))
        if n <= plain_long_max:
            rows["plain_long"].append(one(tapped, box, FixedInterval(), plain_factor * conv["time"]))
    out = {}
    base = statistics.mean(r["cpu"] for r in rows["fixed20"])
    for k, rs in rows.items():
        if not rs:
            continue
        cpu = statistics.mean(r["cpu"] for r in rs)
        out[k] = {"cpu_seconds_per_tap": cpu, "events_per_tap": statistics.mean(r["events"] for r in rs),
                  "time_after_tap": statistics.mean(r["time"] for r in rs),
                  "settled": sum(bool(r["settled"]) for r in rs), "beds": len(rs),
                  "ratio_to_fixed20": ratio(cpu, base),
                  "bulk_volume": statistics.mean(r["bulk_volume"] for r in rs)}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_argument(p, "settling")
    p.add_argument("--sizes", default="250,1000,4000")
    p.add_argument("--amplitudes", default="6,8")
    p.add_argument("--beds", type=int, default=2)
    p.add_argument("--plain-factor", type=float, default=2.0)
    p.add_argument("--plain-long-max", type=int, default=1000,
                   help="largest N at which the plain long wait runs (default 1000)")
    a = p.parse_args(argv)
    result = header("settling", beds=a.beds, plain_factor=a.plain_factor, plain_long_max=a.plain_long_max,
                    cases={})
    result["date"] = result["time"][:10]
    for n in (int(x) for x in a.sizes.split(",")):
        for amp in (float(x) for x in a.amplitudes.split(",")):
            key = f"N{n}_A{amp:g}"
            result["cases"][key] = bench(n, amp, a.beds, a.plain_factor, a.plain_long_max)
            print(json.dumps({key: result["cases"][key]}), flush=True)
    write_json(result, a.json)
    print(dump(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What each restitution law costs (events and CPU seconds per tap) and does to the bed.

    python benchmarks/bench_laws.py [--n 250] [--taps 10] [--interval 15] [--json out.json]

Prints one JSON record per law, then a Markdown table. The baseline of the ratios is the
first law (the shipped default), run in the same process on the same prepared beds.
"""
from __future__ import annotations

import argparse
import json

from _common import add_json_argument, header, ratio, timed, write_json

import numpy as np  # noqa: E402

from edmd import CollapseError, Restitution  # noqa: E402
from edmd.protocol import prepare_bed, run_taps  # noqa: E402

LAWS = [
    ("power e0=0.5 u0=1 p=2 (default)", Restitution("power", e0=0.5, u0=1.0, p=2.0)),
    ("power e0=0.5 u0=1 p=1", Restitution("power", e0=0.5, u0=1.0, p=1.0)),
    ("power e0=0.5 u0=1 p=3", Restitution("power", e0=0.5, u0=1.0, p=3.0)),
    ("power e0=0.5 u0=1 p=6", Restitution("power", e0=0.5, u0=1.0, p=6.0)),
    ("threshold e=0.5 u_c=0.1", Restitution("threshold", e=0.5, u_c=0.1)),
    ("threshold e=0.5 u_c=0.3", Restitution("threshold", e=0.5, u_c=0.3)),
    ("tc e=0.5 t_c=0.01", Restitution("tc", e=0.5, t_c=0.01)),
    ("constant e=0.5", Restitution("constant", e=0.5)),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=250)
    ap.add_argument("--taps", type=int, default=10)
    ap.add_argument("--interval", type=float, default=15.0)
    ap.add_argument("--amplitude", type=float, default=6.0)
    ap.add_argument("--seeds", type=int, default=2)
    add_json_argument(ap, "laws")
    args = ap.parse_args()
    head = header("laws")  # the load average at the start
    records = []
    for name, law in LAWS:
        ev, cpu, vol, bulk, ke, err = [], 0.0, [], [], [], None
        for seed in range(args.seeds):
            try:
                with timed() as t:
                    sim = prepare_bed(args.n, 0.2, restitution=law, seed=seed, settle_time=args.interval,
                                      event_cap=50_000_000)
                    s = run_taps(sim, args.amplitude, taps=args.taps, interval=args.interval)
                cpu += t.cpu
            except CollapseError as exc:
                err = str(exc).split(":")[0]
                break
            ev.extend(s.events[1:]); vol.extend(s.volumes[1:]); bulk.extend(s.bulk_volumes[1:])
            ke.extend(s.kinetic_energy[1:] / args.n)
        rec = {"law": name, "n": args.n, "amplitude": args.amplitude, "interval": args.interval,
               "taps": args.taps * args.seeds, "error": err}
        if err is None:
            n_taps = args.taps * args.seeds
            rec |= {"events_per_tap": float(np.mean(ev)), "cpu_s_per_tap": cpu / (n_taps + args.seeds),
                    "phi_mean": float(np.mean(args.n * np.pi / 6 / np.array(vol))),
                    "phi_bulk_mean": float(np.mean(args.n * np.pi / 6 / np.array(bulk))),
                    "volume_rel_sd": float(np.std(vol) / np.mean(vol)),
                    "kinetic_per_sphere": float(np.mean(ke))}
        records.append(rec)
        print(json.dumps(rec), flush=True)
    base = records[0]
    for r in records:
        if r["error"] is None:
            r["cost_ratio_vs_default"] = ratio(r["events_per_tap"], base["events_per_tap"])
    write_json({**head, "records": records}, args.json)
    print("| law | events/tap | CPU s/tap | cost vs default | <phi> (max z) | <phi> (2<z>) | KE/sphere |")
    print("|---|---|---|---|---|---|---|")
    for r in records:
        if r["error"]:
            print(f"| {r['law']} | {r['error']} | | | | | |")
        else:
            print(f"| {r['law']} | {r['events_per_tap']:.3g} | {r['cpu_s_per_tap']:.3g} | "
                  f"{r['cost_ratio_vs_default']:.2f} | {r['phi_mean']:.4f} | {r['phi_bulk_mean']:.4f} | "
                  f"{r['kinetic_per_sphere']:.2g} |")


if __name__ == "__main__":
    main()

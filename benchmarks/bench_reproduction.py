"""What the reproduction study's runs cost, measured from its stores and run log.

For each part of the study (``studies/reproduction/run.py``: N = 250 and the N = 1000 spot
check) it reads, from the store, the units, taps and events done, and, from
``studies/reproduction/logs/runs.jsonl``, the CPU seconds of every logged run (the
workers' own, whatever else loaded the machine). Hence the study's measured settled taps
and events per CPU second, the core-hours spent, and the core-hours still to go at that
rate, beside the projection the study was sized with (docs/performance-ensemble.md).

The in-process baseline (``--baseline``): one replica of the same scene, ``--taps`` settled
taps at its middle amplitude, run now; ``ratio`` is the study's taps per CPU second over the baseline's
(near 1 when the study's taps cost what a fresh replica's do; the first taps of a replica,
compacting from the loose prepared bed, cost more than its later ones).

The budget (about 24 core-hours, README "Design") is charged with more than the current
stores: ``budget`` adds the logged runs of stores since replaced (another creation time) and
the settling studies run for the study (``SETTLING_CHARGED``, from their records' CPU:
each record's 5x plain wait, which continues the rule's tap; the bed's preparation and
warm-up taps are not recorded, so this part is a lower bound).

    .venv/bin/python benchmarks/bench_reproduction.py --baseline --json benchmarks/results/reproduction.json
    (an interrupted run's units in flight are lost and their CPU counted: the rate is a lower
    bound by up to one unit per interrupted run; interrupted_runs counts them)
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math

from _common import cpu_with_children as cpu, ROOT, add_json_argument, dump, header, ratio, write_json

from analysis.io import ensemble_progress  # noqa: E402
from analysis.store import open_results  # noqa: E402
from edmd.ensemble import run_unit  # noqa: E402
from edmd.scene import Scene, replica_seed  # noqa: E402

# the study's own list of parts and its log (studies/reproduction/run.py), read from there
_spec = importlib.util.spec_from_file_location("reproduction_run", ROOT / "studies" / "reproduction" / "run.py")
_run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_run)
LOG, PARTS = _run.LOG, _run.PARTS
#: settling studies run for the reproduction (studies/settling/<folder>, and which records):
#: the scene's rule at 64 beds (before and with the rest window), its late taps, and the
#: paper study's beds 8-11 at A = 4.5 and 8 (run for the N = 1000 scene's 12 replicas). The
#: rest-window probes record no CPU (~0.8 core-hours, README), so they are not counted here.
SETTLING_CHARGED = {"reproduction": None, "reproduction-late": None, "reproduction-rest": None,
                    "paper": lambda r: float(r["amplitude"]) in (4.5, 8.0) and int(r["bed"]) >= 8}
BUDGET_CORE_HOURS = 24.0


def record_cpu(rec: dict) -> float:
    """CPU seconds of one settling record: its longest plain wait (which continues the rule's
    tap, so it includes it), or the rule's own when it has none."""
    ref = rec.get("reference") or {}
    longest = max((v.get("cpu", 0.0) for v in ref.values() if isinstance(v, dict)), default=0.0)
    return float(longest or rec.get("rule_cpu", 0.0))


def settling_charged() -> dict:
    out = {}
    for name, keep in SETTLING_CHARGED.items():
        f = ROOT / "studies" / "settling" / name / "records.jsonl"
        recs = [json.loads(x) for x in f.read_text().splitlines() if x.strip()] if f.exists() else []
        recs = [r for r in recs if keep is None or keep(r)]
        out[name] = {"records": len(recs), "core_hours": sum(record_cpu(r) for r in recs) / 3600.0}
    return out


def budget(parts: dict, log: list[dict]) -> dict:
    """Core-hours charged to the study: the current stores' logged runs, runs of stores since
    replaced, and the settling studies; against the budget and with the plan still to go."""
    current = {p: r.get("core_hours_spent", 0.0) for p, r in parts.items()}
    created = {p: r.get("created") for p, r in parts.items()}
    replaced = sum(x["cpu_seconds"] for x in log
                   if x["after"].get("created") != created.get(x["part"])) / 3600.0
    settle = settling_charged()
    spent = sum(current.values()) + replaced + sum(v["core_hours"] for v in settle.values())
    to_go = sum(r.get("core_hours_to_go", 0.0) for r in parts.values() if math.isfinite(r.get("core_hours_to_go", 0.0)))
    return {"budget_core_hours": BUDGET_CORE_HOURS, "current_stores": current,
            "replaced_stores": replaced, "settling_studies": settle, "spent": spent,
            "to_go_at_measured_rate": to_go, "total_projected": spent + to_go}


def measured(part: str, log: list[dict]) -> dict:
    scene, store, projected, planned = PARTS[part]
    path = ROOT / store
    row = {"scene": scene, "store": store, "projected_core_hours": projected, "replicas_planned": planned}
    if not path.exists():  # nothing run yet: the plan's projection is what is to go
        return {**row, "units": 0, "core_hours_to_go": projected, "to_go_from": "projection"}
    r = open_results(path)
    prog = ensemble_progress(r)
    units, taps, events = prog["units"], prog["taps"], prog["events"]
    total_units = len(r.amplitudes) * min(planned, r.replicas)     # the planned units, not the scene's all
    planned_done = sum(int(r.completed(a)[:planned].sum()) for a in r.amplitudes)
    # the runs of this store (a store recreated with --force is another: its creation time differs)
    runs = [x for x in log if x["part"] == part and x["after"].get("created") == prog["created"]]
    logged_units = sum(x["after"]["units"] - x["before"]["units"] for x in runs)
    logged_taps = sum(x["after"]["taps"] - x["before"]["taps"] for x in runs)
    cpu_s = sum(x["cpu_seconds"] for x in runs)
    rate = logged_taps / cpu_s if cpu_s > 0 and logged_taps > 0 else math.nan
    per_unit = cpu_s / logged_units if logged_units else math.nan
    return {**row, "created": prog["created"], "units": units, "units_planned": total_units,
            "units_in_scene": prog["units_total"],
            "taps": taps, "events": events,
            "logged_runs": len(runs), "interrupted_runs": sum(x["returncode"] != 0 for x in runs),
            "logged_units": logged_units, "logged_cpu_seconds": cpu_s,
            "unlogged_units": units - logged_units,
            "taps_per_cpu_second": rate, "events_per_cpu_second": events / taps * rate if taps else math.nan,
            "core_hours_spent": cpu_s / 3600.0,
            # at the store's own rate; before its first logged unit, the projection's share
            "core_hours_to_go": ((total_units - planned_done) * per_unit / 3600.0 if math.isfinite(per_unit)
                                 else projected * (total_units - planned_done) / total_units),
            "to_go_from": "measured rate" if math.isfinite(per_unit) else "projection",
            "core_hours_at_this_rate": total_units * per_unit / 3600.0}


def baseline(part: str, taps: int) -> dict:
    scene_path = PARTS[part][0]
    base = Scene.load(ROOT / scene_path)
    amps = base.tapping.amplitudes
    a = sorted(amps)[len(amps) // 2]
    scene = base.varied({"tapping": {"taps": taps, "amplitudes": [a]}, "ensemble": {"replicas": 1},
                         "snapshots": None, "trajectory": None}, source=f"{scene_path} [bench]")
    c0 = cpu()
    res = run_unit(scene.to_toml(), a, 0, replica_seed(scene.ensemble.seed, 0))
    c = cpu() - c0
    return {"amplitude": a, "taps": taps, "cpu_seconds": c, "taps_per_cpu_second": taps / c,
            "events_per_cpu_second": float(sum(res["events"][1:])) / c}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", action="store_true",
                    help="also run the in-process baseline (one replica, --taps settled taps, per part: minutes "
                         "at N = 1000) and report the study's rate against it")
    ap.add_argument("--taps", type=int, default=20, help="baseline taps (one replica, the middle amplitude)")
    add_json_argument(ap, "reproduction")
    args = ap.parse_args(argv)
    log = [json.loads(x) for x in LOG.read_text().splitlines() if x.strip()] if LOG.exists() else []
    doc = header("reproduction", log=str(LOG.relative_to(ROOT)), parts={})
    for part in PARTS:
        row = measured(part, log)
        if row["units"] and args.baseline:
            row["baseline"] = baseline(part, args.taps)
            row["ratio"] = ratio(row.get("taps_per_cpu_second", math.nan), row["baseline"]["taps_per_cpu_second"])
        doc["parts"][part] = row
    doc["budget"] = budget(doc["parts"], log)
    print(dump(doc))
    write_json(doc, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The rest window read in one event loop against a stop at every sample: CPU and what it reads.

    python benchmarks/bench_rest_window.py [--quick] [--json out.json]

A scene with ``[settling] volume_window`` reads V over a window after the rule stops, every
``REST_STEP``, on a copy of the bed (edmd.settling.rest_measure, docs/settling.md "The rest
window"). It used to stop the copy at every sample (``advance(REST_STEP)`` 200 times for the
shipped window of 2), and each stop synchronises and rounds the state and rebuilds every cache;
``Simulation.advance_observed`` reads the spheres at the sample times from inside one event
loop instead. The baseline here is the old loop, run in this process on the same states.

Each case prepares beds of a shipped scene, taps each once under the scene's rule, and from
that settled state measures the window both ways, in alternating order (a load that drifts
shifts both alike). Printed per case: CPU seconds per window each way and their ratio, the
rule's own tap beside them (so the saving per settled tap), and the paired differences of the
two readings, V, the bulk volume and the kinetic energy, mean ± s.e. and median |.| over the
beds. They differ because the stops' rounding perturbs the copy's trajectory, which the
dynamics amplify: the same measurement on two realisations a rounding apart, so the
differences should scatter about 0 at the scale of chaos, with no offset.
"""
from __future__ import annotations

import argparse
import json

from _common import ROOT, add_json_argument, header, ratio, timed, write_json

import numpy as np  # noqa: E402

from analysis.convergence import mean_se  # noqa: E402

from edmd.ensemble import prepare_scene_bed  # noqa: E402
from edmd.protocol import run_taps  # noqa: E402
from edmd.scene import Scene, replica_seed  # noqa: E402
from edmd.settling import REST_STEP, rest_measure  # noqa: E402

CASES = {"quick": [("reproduction.toml", 3.0, 2)],
         "full": [("reproduction.toml", 3.0, 16), ("reproduction.toml", 4.0, 16), ("demo.toml", 2.0, 16)]}
MEASURES = ("V", "bulk_volume", "kinetic_energy")


def stopped_window(sim, window: float) -> tuple[tuple[float, float, float], int]:
    """The window as it was read before 2026-12-18: the copy stopped at every sample."""
    copy = sim.copy()
    area = copy.area
    lowest = copy.positions[:, 2].copy()
    top, at = copy.volume, (copy.bulk_volume, copy.kinetic_energy)
    events = 0
    for _ in range(max(1, int(round(window / REST_STEP)))):
        events += copy.advance(REST_STEP)
        np.minimum(lowest, copy.positions[:, 2], out=lowest)
        v = copy.volume
        if v < top:
            top, at = v, (copy.bulk_volume, copy.kinetic_energy)
    return (area * (float(lowest.max()) + 0.5), *at), events


def _mean_se(x) -> dict:
    mean, se, _ = mean_se(x)
    return {"mean": mean, "se": se, "median_abs": float(np.median(np.abs(x)))}


def case(scene_file: str, amplitude: float, beds: int) -> dict:
    scene = Scene.load(ROOT / "scenes" / scene_file)
    window = scene.settling.params["volume_window"]
    rule = scene.make_settling()
    plain = type(rule)(**{k: v for k, v in scene.settling.params.items() if k != "volume_window"})
    cpu = {"stopped": 0.0, "observed": 0.0, "tap": 0.0}
    events = {"stopped": 0, "observed": 0, "tap": 0}
    diffs = {m: [] for m in MEASURES}
    for bed in range(beds):
        sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, bed))
        with timed() as t:  # the rule's own tap, without its window
            s = run_taps(sim, amplitude, taps=1, interval=scene.tapping.interval, settling=plain)
        cpu["tap"] += t.cpu
        events["tap"] += int(s.events[-1])
        read = {}
        for way in (("stopped", "observed") if bed % 2 == 0 else ("observed", "stopped")):
            with timed() as t:
                read[way], ev = (stopped_window if way == "stopped" else rest_measure)(sim, window)
            cpu[way] += t.cpu
            events[way] += ev
        for m, a, b in zip(MEASURES, read["observed"], read["stopped"]):
            diffs[m].append(a - b)
    return {"scene": scene_file, "n": scene.system.n_particles, "amplitude": amplitude, "beds": beds,
            "window": window, "samples": int(round(window / REST_STEP)),
            "cpu_s_per_window": {k: cpu[k] / beds for k in ("stopped", "observed")},
            "events_per_window": {k: events[k] / beds for k in ("stopped", "observed")},
            "ratio_observed_vs_stopped_baseline": ratio(cpu["observed"], cpu["stopped"]),
            "tap_cpu_s_without_window": cpu["tap"] / beds, "tap_events": events["tap"] / beds,
            "ratio_settled_tap_observed_vs_stopped": ratio(cpu["tap"] + cpu["observed"], cpu["tap"] + cpu["stopped"]),
            "observed_minus_stopped": {m: _mean_se(v) for m, v in diffs.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one case, two beds (a smoke run)")
    add_json_argument(ap, "rest-window")
    args = ap.parse_args()
    out = header("rest-window", cases=[])
    for c in CASES["quick" if args.quick else "full"]:
        r = case(*c)
        print(json.dumps(r), flush=True)
        out["cases"].append(r)
    write_json(out, args.json)


if __name__ == "__main__":
    main()

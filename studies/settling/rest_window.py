"""Probe: is the converged rule's V offset against the 5x wait the top sphere's bounce?

    python studies/settling/rest_window.py run A FIRST_BED END_BED   # appends to rest-window/A<A>.jsonl
    python studies/settling/rest_window.py summary                   # writes rest-window/summary.md

For each bed of the reproduction scene as its settling study ran it (``reproduction/scene.toml``:
the rule before the scene took the rest window; its replicas' seeds, as ``tapsuite settle``
makes them: prepared, two warm-up taps under the rule, one more tap) this measures V at the
rule's stop and after a plain wait of 5x the rule's time (the settling study's reference),
each at that instant and as its smallest value over the next W = 0.25, 0.5, 1 and 2 time
units (sampled every 0.01), and the events those windows cost. The records of A' = 4.8 were
made by this script's first version, which kept the 2-unit window only (``rule_min``,
``plain_min``: the same measurement). docs/settling.md, "The rest window", reads the result.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

HERE = Path(__file__).resolve().parent / "rest-window"
W, DT = 2.0, 0.01
#: the scene the probe ran: the reproduction scene's rule before it took the rest window (the
#: study's folder keeps it), so the rule's stop is measured at its instant and its events are its own
SCENE = Path(__file__).resolve().parent / "reproduction" / "scene.toml"
WINDOWS = (0.25, 0.5, 1.0, 2.0)


def window(sim) -> dict:
    vs, ev = [sim.volume], 0
    for _ in range(int(round(W / DT))):
        ev += sim.advance(DT)
        vs.append(sim.volume)
    vs = np.array(vs)
    return {**{f"min{w:g}": float(vs[: int(round(w / DT)) + 1].min()) for w in WINDOWS},
            "max": float(vs.max()), "events": int(ev)}


def rule_and_wait(amplitude: float, bed: int):
    """Bed ``bed`` of the study at ``amplitude`` as ``tapsuite settle`` makes it (prepared, two
    warm-up taps under the rule, one more tap), then from that tapped state the rule's stop
    and a plain wait of 5x its time: (what the rule saw, the ruled bed, the waited bed)."""
    from edmd.ensemble import prepare_scene_bed
    from edmd.protocol import run_taps
    from edmd.scene import Scene, replica_seed
    from edmd.simulation import Simulation

    scene = Scene.load(SCENE)
    rule, t = scene.make_settling(), scene.tapping
    sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, bed))
    run_taps(sim, amplitude, taps=2, interval=t.interval, layer_height=t.bottom_layer_height, settling=rule)
    sim.tap(amplitude, t.bottom_layer_height)
    state = sim.state()
    common = dict(box=sim.box, wall=True, gravity=sim.gravity, restitution=sim.restitution)
    ruled = Simulation.from_state(state, sleep=rule.sleep, **common)
    seen = rule.settle(ruled, t.interval)
    plain = Simulation.from_state(state, **common)
    for _ in range(int(round(5 * seen.elapsed / rule.check_every))):
        plain.advance(rule.check_every)
    return seen, ruled, plain


def run(amplitude: float, beds: range) -> None:
    HERE.mkdir(exist_ok=True)
    with open(HERE / f"A{amplitude:g}.jsonl", "a") as out:
        for bed in beds:
            seen, ruled, plain = rule_and_wait(amplitude, bed)
            rec = {"A": amplitude, "bed": bed, "rule_time": seen.elapsed, "rule_events": seen.events,
                   "v_rule": ruled.volume, "v_5x": plain.volume, "rule": window(ruled), "plain": window(plain)}
            out.write(json.dumps(rec) + "\n")
            out.flush()


def _records(path: Path) -> list[dict]:
    recs = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        if "rule_min" in r:  # the first version: the 2-unit window only
            r["rule"] = {"min2": r["rule_min"], "max": r["rule_max"]}
            r["plain"] = {"min2": r["plain_min"], "max": r["plain_max"]}
        recs[r["bed"]] = r
    return [recs[b] for b in sorted(recs)]


def summary() -> str:
    lines = ["# The rest window: the converged rule's V against the 5x wait, at an instant and over a window", "",
             "Written by `python studies/settling/rest_window.py summary` from `A*.jsonl` (scenes/reproduction.toml,"
             " its rule: window 10, tolerance 2e-3; the third tap after preparation). Paired difference rule − "
             "5x wait in V (a³), mean ± s.e. over the beds, median; KS p of the two samples (as the settling study "
             "judges them, at 1 %); the range of V over the 2 time units after each.", "",
             "| A' | beds | measured | rule − 5x (± s.e.) | median | KS p | V range after the rule's stop | "
             "after the 5x wait | window events / rule's tap events |",
             "|---|---|---|---|---|---|---|---|---|"]
    for path in sorted(HERE.glob("A*.jsonl")):
        rs = _records(path)
        a = rs[0]["A"]
        rng_r = np.array([r["rule"]["max"] - r["rule"]["min2"] for r in rs])
        rng_p = np.array([r["plain"]["max"] - r["plain"]["min2"] for r in rs])
        ev = [r["rule"]["events"] / r["rule_events"] for r in rs if "events" in r["rule"]]
        cost = f"{np.mean(ev):.3f}" if ev else "not recorded"
        rows = [("at the instant", [r["v_rule"] for r in rs], [r["v_5x"] for r in rs])]
        rows += [(f"smallest over {w:g}", [r["rule"][f"min{w:g}"] for r in rs], [r["plain"][f"min{w:g}"] for r in rs])
                 for w in WINDOWS if all(f"min{w:g}" in r["rule"] for r in rs)]
        for k, (what, x, y) in enumerate(rows):
            x, y = np.array(x), np.array(y)
            d = x - y
            head = (f"| {a:g} | {len(rs)} |" if k == 0 else "| | |")
            tail = (f" {np.median(rng_r):.3f} ({rng_r.min():.3f}-{rng_r.max():.3f}) | {np.median(rng_p):.4f} "
                    f"(max {rng_p.max():.4f}) | {cost} |" if k == 0 else " | | |")
            lines.append(f"{head} {what} | {d.mean():+.3f} ± {d.std(ddof=1) / np.sqrt(len(d)):.3f} | "
                         f"{np.median(d):+.3f} | {stats.ks_2samp(x, y).pvalue:.2g} |{tail}")
    text = "\n".join(lines) + "\n"
    (HERE / "summary.md").write_text(text)
    return text


if __name__ == "__main__":
    if sys.argv[1:2] == ["run"]:
        run(float(sys.argv[2]), range(int(sys.argv[3]), int(sys.argv[4])))
    else:
        print(summary())

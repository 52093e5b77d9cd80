"""Where every shipped scene stands against the settled-state acceptance, from the studies' own
summaries: ``python studies/settling/status.py`` writes ``studies/settling/status.md``.

For each shipped scene (``scenes/*.toml``) and each of its amplitudes: the settling study that
judges it (a folder below, checked to hold a study of the scene's physics as it ships,
``edmd.settle_study.physics``), the beds it has against the beds the acceptance asks for (the
scene's replica count, at most 64; at N = 1000 the paired mean at 8 or more), and the study's
verdicts on V and the bulk volume against the 5x plain wait. Nothing is simulated: rerun it
after a study grows (its ``tapsuite settle`` command rewrites the study's ``settling.json``).
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from edmd.scene import Scene
from edmd.settle_study import physics

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
#: the study that judges each shipped scene as it ships (reproduction-1000 has the paper
#: scene's bed, law, rule, cap and seed: the paper study's beds are its beds)
STUDIES = {"demo": "demo-rest", "validation": "validation", "sweep": "sweep",
           "reproduction": "reproduction-rest", "reproduction-1000": "paper", "paper": "paper"}
KS_BEDS_MAX = 64      # "KS at the scene's replica count (or 64 beds where the scene has more)"
MEAN_BEDS_N1000 = 8   # "paper and reproduction scenes checked at N = 1000 on at least 8 beds"
MEASURES = (("volumes", "V"), ("bulk_volumes", "bulk V"))


def _cell(c: dict) -> str:
    return (f"{c['difference']:+.3g} ± {c['difference_error']:.2g} ({100 * c['relative_difference']:+.2f} %; "
            f"tol. {c['tolerance']:.3g}, {c['tolerance_kind']}), KS p {c['ks_pvalue']:.2g}{_seen(c)}: **{c['verdict']}**")


def _seen(c: dict) -> str:
    """KS's power at these beds: the normal shift it rejects ~80 % of the time."""
    seen = c.get("ks_shift_seen", math.nan)
    return "" if math.isnan(seen) or math.isinf(seen) else f" (sees ~{seen:.2g} sd)"


def status(c5: dict, beds: int, ks_beds: int, mean_beds: int) -> str:
    """One amplitude's standing from its two 5x comparisons (``settling.json``'s
    ``comparisons["5x"]``): *fails* if either measure fails; *holds* when both pass on the
    beds asked for; else what holds and what is owed."""
    cmp = [c5[m] for m, _ in MEASURES]
    verdicts = {c["verdict"] for c in cmp}
    means_ok = all(c["mean_verdict"] == "within tolerance" for c in cmp)
    if "fails" in verdicts:
        return "fails"
    if beds >= ks_beds and verdicts == {"passes"}:
        return "holds"
    if beds >= ks_beds and means_ok and all(c["ks_critical"] >= 1 for c in cmp):
        return (f"means hold; KS at the scene's {ks_beds} replicas can reject nothing "
                f"(critical D {cmp[0]['ks_critical']:.2f})")
    if beds >= mean_beds and means_ok:
        return f"means hold at {beds} beds; KS at {ks_beds} beds owed"
    if beds < mean_beds:
        return f"cannot tell at {beds} beds (needs {mean_beds})"
    tell = [c["beds_to_tell"] for c in cmp if c.get("beds_to_tell")]
    return f"cannot tell at {beds} beds" + (f" (~{max(tell)} would tell)" if tell else "")


def scene_rows(name: str, scene: Scene, folder: Path) -> list[str]:
    summary = folder / "settling.json"
    ks_beds = min(scene.ensemble.replicas, KS_BEDS_MAX)
    n = scene.system.n_particles
    mean_beds = MEAN_BEDS_N1000 if n >= 1000 else ks_beds
    if not summary.exists():
        return [f"| {name} | {n} | all | {ks_beds} | `{folder.name}` | 0 | | | no summary yet |"]
    if physics(Scene.load(folder / "scene.toml")) != physics(scene):
        raise SystemExit(f"{folder} is not a study of {scene.source} as it ships: map the scene to its study")
    amps = json.loads(summary.read_text())["amplitudes"]
    rows = []
    for a in scene.tapping.amplitudes:
        s = amps.get(repr(float(a))) or amps.get(f"{float(a):g}")
        if not s:
            rows.append(f"| {name} | {n} | {a:g} | {ks_beds} | `{folder.name}` | 0 | | | no records |")
            continue
        cmp5 = s["comparisons"]["5x"]
        beds = s["beds"]
        state = status(cmp5, beds, ks_beds, mean_beds)
        unsettled = f"{s['unsettled']}/{beds}"
        rows.append(f"| {name} | {n} | {a:g} | {ks_beds} | `{folder.name}` | {beds} | {unsettled} | "
                    + " | ".join(_cell(cmp5[m]) for m, _ in MEASURES) + f" | {state} |")
    return rows


#: the study whose records give the N = 1000 cost, and the scene it projects
COST_STUDY, COST_SCENE = "paper", "paper"
#: the old unsettled tap the cost goal was set against: plain dynamics for this long after the tap
OLD_INTERVAL = 20.0
#: the latest records whose events per CPU second give this host's (loaded) rate
LATEST = 10


#: the goal of the settled-state work: a settled N = 1000 tap for no more than the old unsettled
#: tap's CPU time on the host of its day (0.58 s), and the paper scene's projection for no more
#: than the 2.0e4 core-hours projected then for those old taps
GOAL_CORE_HOURS = 2.0e4


def _sci(x: float) -> str:
    """3.1e6, not 3.1e+06."""
    m, e = f"{x:.2e}".split("e")
    return f"{float(m):.3g}e{int(e)}"


def _records(folder: Path) -> list[dict]:
    recs = [json.loads(line) for line in (folder / "records.jsonl").read_text().splitlines() if line.strip()]
    design = json.loads((folder / "study.json").read_text()).get("design", "independent")
    return [r for r in recs if r.get("design", "independent") == design]


def cost_lines() -> list[str]:
    """The cost of a settled N = 1000 tap from the study's records, and the paper scene's projection."""
    scene = Scene.load(ROOT / "scenes" / f"{COST_SCENE}.toml")
    recs = _records(HERE / COST_STUDY)
    by_a: dict[float, list[dict]] = {}
    for r in recs:
        by_a.setdefault(float(r["amplitude"]), []).append(r)
    amps = [a for a in scene.tapping.amplitudes if a in by_a and len(by_a[a]) >= 2]
    missing = [a for a in scene.tapping.amplitudes if a not in amps]
    means = [float(np.mean([r["rule_events"] for r in by_a[a]])) for a in amps]
    ses = [float(np.std([r["rule_events"] for r in by_a[a]], ddof=1) / math.sqrt(len(by_a[a]))) for a in amps]
    # the scene runs every amplitude alike, so its cost per tap is the mean over amplitudes
    per_tap, per_tap_se = float(np.mean(means)), math.sqrt(sum(x * x for x in ses)) / len(ses)
    old = float(np.mean([next(x["events"] for x in r["plain"] if x["t"] == OLD_INTERVAL) for r in recs]))
    kernel = json.loads((ROOT / "benchmarks" / "results" / "kernel.json").read_text())
    bench = next(b for b in kernel["beds"] if b["scene"] == f"{COST_SCENE}.toml")
    rates = [(_sci(bench["events_per_tap"] / bench["paired_cpu_s_per_tap"]),
              bench["events_per_tap"] / bench["paired_cpu_s_per_tap"],
              f"`benchmarks/results/kernel.json` ({kernel['machine']['cpu_model']}, {kernel['time'][:10]})")]
    latest = recs[-LATEST:]
    rate = sum(r["reference"]["5x"]["events"] for r in latest) / sum(r["reference"]["5x"]["cpu"] for r in latest)
    rates.append((_sci(rate), rate, f"the study's latest {len(latest)} records' 5x waits (shared host, loaded)"))
    paired = bench["ratio_paired_vs_scalar_baseline"]
    taps = len(scene.tapping.amplitudes) * scene.ensemble.replicas * scene.tapping.taps
    traj = len(scene.trajectory_amplitudes()) * scene.trajectory.taps if scene.trajectory else 0
    lines = ["", f"## Cost of a settled tap at N = {scene.system.n_particles}", "",
             f"From `{COST_STUDY}`'s {len(recs)} records (events are the engine's, the same on any host): the "
             "scene rule's events per settled tap, mean ± s.e. over the beds of each amplitude.", "",
             "| A | beds | time after the tap (mean, max) | events per settled tap |", "|---|---|---|---|"]
    for a, m, e in zip(amps, means, ses):
        t = [r["rule_time"] for r in by_a[a]]
        lines.append(f"| {a:g} | {len(by_a[a])} | {np.mean(t):.1f}, {max(t):g} | {_sci(m)} ± {_sci(e)} |")
    lines += ["", f"**{_sci(per_tap)} ± {_sci(per_tap_se)} events per settled tap**, the mean over "
              f"{len(amps)} amplitudes" + (f" (none yet at {', '.join(f'{a:g}' for a in missing)}: the mean is over "
                                           "those with records)" if missing else "")
              + f"; the same records' plain wait to t = {OLD_INTERVAL:g} (the old unsettled tap) has {_sci(old)}: "
              f"**{per_tap / old:.1f}x** the events. Against the goal (a settled tap for no more than the old "
              f"tap's CPU time on the old tap's host and kernel; the paired kernel does each event in "
              f"{paired:.2f}x the scalar one's time, `kernel.json`): **missed by {per_tap / old * paired:.1f}x**. "
              f"The paper scene's projection on that host would be {per_tap / old * paired:.1f} x the "
              f"{_sci(GOAL_CORE_HOURS)} core-hours of the goal = {_sci(per_tap / old * paired * GOAL_CORE_HOURS)} "
              "(an extrapolation: that host's rate with the paired kernel was never measured); on the hosts "
              "measured:", "",
              f"`scenes/{COST_SCENE}.toml` in full ({_sci(taps)} settled taps in the ensemble"
              + (f", {_sci(traj)} in its trajectories" if traj else "") + "; preparations not counted, ~0.4 %):", "",
              "| host rate (events per CPU s) | from | CPU s per tap | ensemble core-hours | trajectories core-hours |",
              "|---|---|---|---|---|"]
    k = sum(not r["rule_settled"] for r in recs)
    ci = stats.binomtest(k, len(recs)).proportion_ci(0.95)  # Clopper-Pearson
    lines_cap = ["", f"Taps that reach the cap ({scene.tapping.interval:g}) unsettled: {k} of {len(recs)} records, "
                 f"{100 * k / len(recs):.1f} % (95 % interval {100 * ci.low:.2g}-{100 * ci.high:.2g} %): a full run "
                 f"would flag about {_sci(k / len(recs) * taps)} of its {_sci(taps)} taps (each is recorded and "
                 "warned of, never silently measured: docs/settling.md, Definition)."]
    for label, r, src in rates:
        lines.append(f"| {label} | {src} | {per_tap / r:.2g} | {_sci(per_tap * taps / r / 3600)} | "
                     f"{_sci(per_tap * traj / r / 3600)} |")
    return lines + lines_cap


def render() -> str:
    """The text of ``status.md`` from the studies as they are now."""
    lines = ["# The settled state, scene by scene", "",
             "Generated by `python studies/settling/status.py` from the studies' `settling.json` (do not edit).",
             "Each row: the scene's amplitude, the beds the acceptance asks for (the scene's replica count, at most",
             f"{KS_BEDS_MAX}; at N = 1000 the paired mean on {MEAN_BEDS_N1000} or more), the study that judges it and",
             "its beds, the taps that reached the cap unsettled, and per measure the rule's value minus the same",
             "bed's 5x plain wait (a³, mean ± s.e. over beds, relative, the tolerance and which kind applied), KS",
             "at 1 % with the normal shift it sees (in ensemble sd, rejected ~80 % of the time: KS at 8 beds",
             "sees only shifts of ~2.6 sd, so a pass there bounds the distribution little beyond the mean test)",
             "and the verdict (docs/settling.md, \"The study\"). *holds*: both measures pass at the size",
             "asked for.", "",
             "| scene | N | A | beds asked | study | beds | unsettled | V: rule − 5x wait | bulk V: rule − 5x wait | status |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name in STUDIES:
        scene = Scene.load(ROOT / "scenes" / f"{name}.toml")
        lines += scene_rows(name, scene, HERE / STUDIES[name])
    lines += cost_lines()
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    (HERE / "status.md").write_text(render())
    print(f"wrote {HERE / 'status.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

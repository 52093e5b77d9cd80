"""The settling study: is the scene's settling rule a measurement of the settled state?

For each amplitude and each of ``beds`` beds (the scene's own replicas 0, 1, ...): prepare
the bed, tap it ``warmup`` times under the scene's rule, tap once more, and from that one
tapped state run two branches:

* the **rule**: the scene's settling rule (sleep until every sphere sleeps, at most the
  interval; or the fixed interval), as ``run_taps`` measures every tap;
* the **plain reference**: the plain engine (no sleeping, no shortcut) for ``factors`` x
  the rule's time (2x and 5x by default), sampled on a time grid on the way, which also
  gives V, bulk volume and kinetic energy against time after the tap.

Each (amplitude, bed) record is appended to ``DIR/records.jsonl`` as it finishes, so an
interrupted study resumes where it stopped; :func:`summarise` turns the records into the
verdicts (analysis.settling), ``DIR/settling.json``, ``DIR/settling.md`` and the figure.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from analysis.convergence import mean_se
from analysis.settling import compare_paired, creep_beyond, plot_settling
from edmd import schema as _schema
from edmd.ensemble import prepare_scene_bed
from edmd.executors import SerialExecutor
from edmd.interrupts import sigint_flag
from edmd.protocol import run_taps
from edmd.scene import Scene, replica_seed
from edmd.simulation import Simulation
from edmd.settling import Converged, rest_measure

#: The fixed intervals the scenes used before the settling rule: the study reports what
#: they measured, relative to the longest plain wait.
OLD_INTERVALS = (15.0, 20.0)
#: Plain-wait sampling times after the tap (time units), besides the factors x rule time.
TIME_GRID = (1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 80.0, 100.0, 150.0, 200.0, 300.0)
MEASURES = ("volumes", "bulk_volumes")


def _measure(sim: Simulation) -> dict:
    return {"volumes": sim.volume, "bulk_volumes": sim.bulk_volume, "kinetic": sim.kinetic_energy / sim.n}


def _as_measured(measured: tuple[float, float, float], n: int) -> dict:
    v, bulk, ke = measured
    return {"volumes": v, "bulk_volumes": bulk, "kinetic": ke / n}


def study_one(scene: Scene, amplitude: float, bed: int, *, warmup: int, factors: tuple[float, ...]) -> dict:
    """One (amplitude, bed) record: the rule's measurement and the plain wait's."""
    rule = scene.make_settling()
    sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, bed))
    t = scene.tapping
    if warmup:
        run_taps(sim, amplitude, taps=warmup, interval=t.interval, layer_height=t.bottom_layer_height,
                 settling=rule)
    sim.tap(amplitude, t.bottom_layer_height)
    state = sim.state()
    common = dict(box=sim.box, wall=True, gravity=sim.gravity, restitution=sim.restitution)

    ruled = Simulation.from_state(state, sleep=rule.sleep, **common)
    c0 = time.process_time()
    seen = rule.settle(ruled, t.interval)
    rule_time = seen.elapsed
    rec = {"amplitude": amplitude, "bed": bed, "rule_time": rule_time, "rule_events": int(seen.events),
           "rule_cpu": time.process_time() - c0, "rule_settled": bool(seen.settled), **_measure(ruled)}
    window = getattr(rule, "volume_window", None)
    if window is not None:  # the rule measures over a rest window: the reference is measured alike
        rec["rule_instant"] = _measure(ruled)
        rec.update(_as_measured(seen.measured, ruled.n))
        rec["volume_window"] = window

    # The plain wait. For a rule that runs the plain engine itself (converged: advances of
    # check_every; fixed: one of the interval) it advances in the rule's own steps, so it is
    # the rule's own trajectory, bitwise, up to the rule's stop, and then the same bed waited
    # longer: the paired difference is the drift the rule missed. For the sleep rule it is an
    # independent realisation from the same tapped state, sampled on TIME_GRID.
    plain = Simulation.from_state({k: v for k, v in state.items() if k != "asleep"}, **common)
    step = getattr(rule, "check_every", None) or (t.interval if rule.name == "fixed" else None)
    if step is not None and rule.sleep is None:
        k_max = int(round(max(factors) * rule_time / step))
        targets = [step * k for k in range(1, k_max + 1)]
        rec["design"] = "continued"
    else:
        targets = sorted({x for x in TIME_GRID if x < max(factors) * rule_time} | {f * rule_time for f in factors})
        rec["design"] = "independent"
    samples, done, ev, c0 = [], 0.0, 0, time.process_time()
    at_factors = {f * rule_time for f in factors}
    for target in targets:
        ev += plain.advance(step if rec["design"] == "continued" else target - done)
        done = target
        samples.append({"t": target, "events": ev, "cpu": time.process_time() - c0, **_measure(plain)})
        if window is not None and target in at_factors:  # the reference over the same rest window
            samples[-1]["rest"], _ = rest_measure(plain, window)
    if rec["design"] == "continued":  # the same realisation: the rule's state at its stop, bitwise
        at = next(x for x in samples if x["t"] == rule_time)
        stop = rec.get("rule_instant", rec)
        rec["same_realisation"] = bool(at["volumes"] == stop["volumes"] and at["bulk_volumes"] == stop["bulk_volumes"])
    rec["plain"] = samples  # the instants (the creep figure, the old intervals, the tuning replay)
    rec["reference"] = {f"{f:g}x": next(x for x in samples if x["t"] == f * rule_time) for f in factors}
    if window is not None:
        for fk, x in rec["reference"].items():
            rec["reference"][fk] = {**x, **_as_measured(x["rest"], plain.n)}
        for x in samples:
            x.pop("rest", None)
    return rec


def study_task(scene_text: str, source: str, amplitude: float, bed: int, warmup: int,
               factors: tuple[float, ...]) -> dict:
    """:func:`study_one` from the scene's text: a picklable work unit for an executor's worker
    (a process of the local pool or a Dask worker), as ``edmd.ensemble.run_unit`` is."""
    return study_one(Scene.loads(scene_text, source=source), amplitude, bed, warmup=warmup, factors=factors)


def read_records(path: Path) -> list[dict]:
    """The records of ``path`` in (amplitude, bed) order, whatever order they finished in (a
    pool or a cluster appends them as they come), so every summary of one set is the same."""
    recs = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    return sorted(recs, key=lambda r: (float(r["amplitude"]), int(r["bed"])))


def physics(scene: Scene) -> dict:
    """What the study's records depend on: the scene less its sizes and labels."""
    d = scene.to_dict()
    for k in ("name", "description", "ensemble", "trajectory", "snapshots", *_schema.foreign_tables("edmd")):
        d.pop(k, None)
    d["tapping"] = {k: v for k, v in d["tapping"].items() if k not in ("taps", "amplitudes")}
    d["seed"] = scene.ensemble.seed
    return d


def _check_same_scene(outdir: Path, scene: Scene) -> None:
    before = physics(Scene.load(outdir / "scene.toml"))
    differ = sorted(k for k in set(before) | set(physics(scene)) if before.get(k) != physics(scene).get(k))
    if differ:
        raise ValueError(f"{outdir} holds a study of another scene (it differs in {', '.join(differ)}; "
                         f"its scene is {outdir / 'scene.toml'}): use another directory")


def _done(path: Path) -> set[tuple[float, int]]:
    if not path.exists():
        return set()
    out = set()
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            out.add((float(r["amplitude"]), int(r["bed"])))
    return out


def run_study(scene: Scene, out: str | os.PathLike, *, beds: int, amplitudes=None, warmup: int = 2,
              factors: tuple[float, ...] = (2.0, 5.0), log: Callable = print, quiet: bool = False,
              executor=None) -> Path:
    """Run (or continue) the study into ``out``; returns the records file.

    ``executor`` (``edmd.executors``: a local pool, a Dask cluster) runs the (amplitude, bed)
    records in parallel, each in one worker; this process appends each to the records file as
    it finishes. None runs them here, one after the other. A record is the same whichever
    runs it (its CPU seconds are its worker's)."""
    from tqdm import tqdm

    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    amps = tuple(float(a) for a in (amplitudes or scene.tapping.amplitudes))
    records = outdir / "records.jsonl"
    meta = {"beds": beds, "warmup": warmup, "factors": list(factors), "amplitudes": list(amps),
            "design": "continued" if scene.settling.rule != "sleep" else "independent"}
    meta_path = outdir / "study.json"
    if records.exists() and (outdir / "scene.toml").exists():
        old = json.loads(meta_path.read_text())
        if (old["warmup"], old["factors"], old.get("design", "independent")) != (warmup, list(factors), meta["design"]):
            raise ValueError(f"{outdir} holds a study with warmup {old['warmup']} and factors {old['factors']}; "
                             f"this one asks for {warmup} and {list(factors)}: use another directory")
        _check_same_scene(outdir, scene)
        meta["amplitudes"] = sorted(set(old["amplitudes"]) | set(amps))
        meta["beds"] = max(old["beds"], beds)
    else:
        (outdir / "scene.toml").write_text(scene.to_toml())
    meta_path.write_text(json.dumps(meta, indent=1))
    done = _done(records)
    todo = [(a, b) for a in amps for b in range(beds) if (a, b) not in done]
    ex = executor if executor is not None else SerialExecutor()
    log(f"tapsuite settle: {len(todo)} of {len(amps) * beds} (amplitude, bed) records to run "
        f"(N = {scene.system.n_particles}, rule {scene.settling.rule!r}, plain waits x{', x'.join(f'{f:g}' for f in factors)}) "
        f"on {ex.description}")
    bar = tqdm(total=len(amps) * beds, initial=len(amps) * beds - len(todo), disable=quiet, unit="bed",
               desc="settling study", dynamic_ncols=True)
    text, source = scene.to_toml(), str(scene.source)
    tasks = (((a, b), (text, source, a, b, warmup, tuple(factors))) for a, b in todo)
    with sigint_flag() as stop:
        try:
            for (a, b), rec, err in ex.imap_unordered(study_task, tasks):
                if err is not None:
                    raise RuntimeError(f"settling record A = {a:g}, bed {b} failed: {type(err).__name__}: {err}; "
                                       f"the records finished so far are in {records} (rerun to continue)") from err
                with open(records, "a") as fh:
                    fh.write(json.dumps(rec) + "\n")
                bar.update(1)
                if stop.is_set():
                    raise KeyboardInterrupt
        except BaseException:
            bar.close()
            ex.close(cancel=True)  # (a pool's workers stop with their records unwritten: rerun to redo them)
            raise
    bar.close()
    return records


def summarise(out: str | os.PathLike, scene: Scene) -> dict:
    """Verdicts per amplitude and measure, cost, and the figure, from the records."""
    outdir = Path(out)
    recs = read_records(outdir / "records.jsonl")
    meta = json.loads((outdir / "study.json").read_text())
    recs = [r for r in recs if r.get("design", "independent") == meta.get("design", "independent")]
    by_a: dict[float, list] = {}
    for r in recs:
        by_a.setdefault(float(r["amplitude"]), []).append(r)
    result = {"scene": scene.name, "n_particles": scene.system.n_particles, "rule": scene.settling.rule,
              "settling": dataclasses.asdict(scene.settling), "interval": scene.tapping.interval, **meta,
              "records": len(recs), "amplitudes": {}}
    curves, marks = {}, {}
    for a, rs in sorted(by_a.items()):
        rs = sorted(rs, key=lambda r: r["bed"])
        entry = {"beds": len(rs),
                 "rule_time": _mean_sd([r["rule_time"] for r in rs]),
                 "rule_cpu_per_tap": _mean_sd([r["rule_cpu"] for r in rs]),
                 "rule_events_per_tap": _mean_sd([r["rule_events"] for r in rs]),
                 "unsettled": int(sum(not r["rule_settled"] for r in rs)),
                 "comparisons": {}}
        for fk in (f"{f:g}x" for f in meta["factors"]):
            entry[f"plain_cpu_{fk}"] = _mean_sd([r["reference"][fk]["cpu"] for r in rs])
            entry[f"plain_events_{fk}"] = _mean_sd([r["reference"][fk]["events"] for r in rs])
            if len(rs) >= 2:
                entry["comparisons"][fk] = {
                    m: compare_paired(np.array([r[m] for r in rs]), np.array([r["reference"][fk][m] for r in rs])).to_dict()
                    for m in MEASURES}
        fs, fl = min(meta["factors"]), max(meta["factors"])
        # is the longest wait a reference: does the creep slow, and what is left of it (on one
        # trajectory only: an independent realisation's drift would be realisation noise)
        if meta.get("design") == "continued" and len(rs) >= 3 and fs < fl:
            entry["creep_beyond"] = {
                m: creep_beyond(np.array([r[m] for r in rs]), np.array([r["reference"][f"{fs:g}x"][m] for r in rs]),
                                np.array([r["reference"][f"{fl:g}x"][m] for r in rs]), (fs, fl)).to_dict()
                for m in MEASURES}
        entry["fixed_interval_bias"] = {}
        for t_old in OLD_INTERVALS:  # plain(t_old) / plain(longest) - 1, in %, per bed
            at = [(next((x for x in r["plain"] if x["t"] == t_old), None), r["plain"][-1]) for r in rs]
            at = [(x, last) for x, last in at if x is not None]
            if at:
                entry["fixed_interval_bias"][f"{t_old:g}"] = {
                    m: _mean_se([100.0 * (x[m] / last[m] - 1.0) for x, last in at]) for m in MEASURES}
        result["amplitudes"][f"{a:g}"] = entry
        grid = sorted({s["t"] for r in rs for s in r["plain"]
                       if s["t"] in TIME_GRID or r.get("design") == "continued"})
        curves[a] = {"t": grid, **{k: [[next((s[k] for s in r["plain"] if s["t"] == t), np.nan) for t in grid]
                                       for r in rs] for k in ("volumes", "bulk_volumes", "kinetic")},
                     **{f"{k}_reference": [r["plain"][-1][k] for r in rs] for k in MEASURES}}
        marks[a] = {"t": [r["rule_time"] for r in rs], "volumes": [r["volumes"] for r in rs],
                    "bulk_volumes": [r["bulk_volumes"] for r in rs]}
    if curves:
        plot_settling(outdir / "settling.png", curves, marks,
                      title=f"{scene.name}: N = {scene.system.n_particles}, {len(recs)} (amplitude, bed) records: "
                            f"the plain wait after one tap (lines, mean ± s.e. over beds) and the {scene.settling.rule} "
                            f"rule (points), relative to each bed's longest plain wait",
                      rule=scene.settling.rule)
    (outdir / "settling.json").write_text(json.dumps(result, indent=1))
    (outdir / "settling.md").write_text(render_markdown(result))
    return result


def _mean_se(x) -> dict:
    return dict(zip(("mean", "se", "n"), mean_se(x)))


def _mean_sd(x) -> dict:
    x = np.asarray(x, dtype=float)
    return {"mean": float(x.mean()), "sd": float(x.std(ddof=1)) if x.size > 1 else math.nan,
            "max": float(x.max())}


def _bound_cell(c: dict) -> str:
    b = c["remaining_bound"]
    if math.isnan(b):
        return "n/a (no decaying law)"
    return "inf" if math.isinf(b) else f"{b:.2g} ({100 * c['relative_remaining_bound']:.3f} %)"


def _ks_cell(c: dict) -> str:
    seen = c.get("ks_shift_seen", math.nan)
    return f"{c['ks_pvalue']:.2g} ({c['ks_critical']:.2f}; " + ("none" if math.isinf(seen) else f"{seen:.2g} sd") + ")"


def render_markdown(result: dict) -> str:
    params = result["settling"]["params"]
    rule = (f"{result['rule']} ({', '.join(f'{k} {v:g}' for k, v in params.items())}), cap {result['interval']:g}"
            if result["rule"] != "fixed" else f"fixed interval {result['interval']:g}")
    ref = f"{max(result['factors']):g}x"  # the longest plain wait is the reference
    lines = [f"# Settling study: {result['scene']} (N = {result['n_particles']})", "",
             f"Rule: {rule}. {result['warmup']} warm-up taps under the rule, then one tap measured by the "
             f"rule and by plain waits of {', '.join(f'{f:g}x' for f in result['factors'])} the rule's time "
             "from the same tapped state; the reference is the longest.",
             "Verdict: the paired mean difference (± one standard error) within the tolerance max(0.3 % of "
             "the mean, sd/4) at Student t 97.5 % (an equivalence test), and KS at 1 % not rejecting; "
             "'beds to tell': beds that would decide an undecided mean at 80 % power. KS has no tolerance: "
             "at 8-10 beds it needs a distance D above the critical one to reject anything, and on a nearly "
             "degenerate distribution it rejects shifts far below the tolerance. 'shift it sees': the normal "
             "shift, in ensemble sd, at which the two CDFs differ by the critical D (KS rejects it ~80 % of "
             "the time; the tolerance sd / 4 would need ~540 beds). 'KS p, offset removed': KS once the paired median difference is taken off the rule's values, a diagnostic beside the "
             "verdict (not part of it): whether KS sees a common offset, which the mean test bounds, or "
             "a difference of shape.",
             "", f"| A | beds | settle time (max) | unsettled | CPU s / tap, rule | CPU s, plain {ref} | measure | "
             f"rule - plain {ref} (± s.e.) | relative | tolerance (kind) | mean | KS p (critical D; shift it sees) | verdict | "
             "beds to tell | KS p, offset removed |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for a, e in result["amplitudes"].items():
        comp = e["comparisons"].get(ref, {})
        for k, m in enumerate(MEASURES):
            c = comp.get(m)
            if c is None:
                continue
            head = (f"| {a} | {e['beds']} | {e['rule_time']['mean']:.1f} ({e['rule_time']['max']:.0f}) | "
                    f"{e['unsettled']}/{e['beds']} | {e['rule_cpu_per_tap']['mean']:.3g} | "
                    f"{e.get('plain_cpu_' + ref, {}).get('mean', math.nan):.3g} |"
                    if k == 0 else "| | | | | | |")
            lines.append(f"{head} {'V' if m == 'volumes' else 'bulk V'} | {c['difference']:+.3g} ± "
                         f"{c['difference_error']:.2g} | {100 * c['relative_difference']:+.2f} % | "
                         f"{c['tolerance']:.3g} ({c['tolerance_kind']}) | {c['mean_verdict']} | "
                         f"{_ks_cell(c)} | **{c['verdict']}** | "
                         f"{c['beds_to_tell'] or ''} | {c.get('ks_shape_pvalue', math.nan):.2g} |")
    shorter = [f"{f:g}x" for f in result["factors"] if f"{f:g}x" != ref]
    for fk in shorter:  # the shorter waits too: how the rule's offset grows towards the reference
        lines += ["", f"The rule against the {fk} wait (the same beds; the reference above is the {ref} wait):", "",
                  f"| A | measure | rule - plain {fk} (± s.e.) | relative | mean | KS p (critical D; shift it sees) | verdict |",
                  "|---|---|---|---|---|---|---|"]
        for a, e in result["amplitudes"].items():
            comp = e["comparisons"].get(fk, {})
            for k, m in enumerate(MEASURES):
                c = comp.get(m)
                if c is None:
                    continue
                lines.append(f"| {a if k == 0 else ''} | {'V' if m == 'volumes' else 'bulk V'} | "
                             f"{c['difference']:+.3g} ± {c['difference_error']:.2g} | "
                             f"{100 * c['relative_difference']:+.2f} % | {c['mean_verdict']} | "
                             f"{_ks_cell(c)} | **{c['verdict']}** |")
    creep = [(a, e["creep_beyond"]) for a, e in result["amplitudes"].items() if "creep_beyond" in e]
    if creep:
        short = f"{creep[0][1]['volumes']['factors'][0]:g}x"
        lines += ["", f"Is the {ref} wait a reference? The paired drifts rule - {short} and {short} - {ref} on the "
                  "same beds, their rate per e-fold of time (second interval / first: ~1 for a logarithmic creep, "
                  "which never ends), and what a power law V_inf + C t^-alpha through the three means leaves "
                  f"beyond the {ref} wait, with its 97.5 % bootstrap bound over beds (analysis.settling.creep_beyond):",
                  "", f"| A | measure | rule - {short} | {short} - {ref} | rate ratio | alpha | left beyond {ref} | "
                  "bound (relative) | verdict |", "|---|---|---|---|---|---|---|---|---|"]
        for a, cb in creep:
            for k, m in enumerate(MEASURES):
                c = cb[m]
                lines.append(f"| {a if k == 0 else ''} | {'V' if m == 'volumes' else 'bulk V'} | "
                             f"{c['drift_first']:+.3g} ± {c['drift_first_error']:.2g} | "
                             f"{c['drift_second']:+.3g} ± {c['drift_second_error']:.2g} | "
                             f"{c['log_rate_ratio']:.2f} | {'' if math.isnan(c['exponent']) else format(c['exponent'], '.2g')} | "
                             f"{'' if math.isnan(c['exponent']) else format(c['remaining'], '+.2g')} | "
                             f"{_bound_cell(c)} | {c['verdict']} |")
    lines += ["", "What the old fixed intervals measured: the plain wait at t = 15 and 20 after the tap, "
              f"relative to the plain wait of {ref} the rule's time on the same bed (mean ± s.e. over beds, "
              "%; a lower bound where the bed was still compacting at the reference):", "",
              "| A | V at t = 15 | bulk V at t = 15 | V at t = 20 | bulk V at t = 20 |", "|---|---|---|---|---|"]
    for a, e in result["amplitudes"].items():
        b = e.get("fixed_interval_bias", {})
        cells = [f"{b[t][m]['mean']:+.2f} ± {b[t][m]['se']:.2f}" if t in b else "" for t in ("15", "20")
                 for m in MEASURES]
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    lines += ["", "![settling](settling.png)", ""]
    return "\n".join(lines)


# =========================================================================== tuning
#: The converged rules that ``tune`` replays: windows and tolerances around the default.
#: The rules --tune replays: looser than the default (cheaper) and stricter (a scene whose
#: default rule fails a verdict, as the demo's thin bed does on KS, needs a longer wait).
TUNE_WINDOWS = (5.0, 10.0, 15.0, 20.0, 30.0, 40.0)
TUNE_TOLERANCES = (2e-4, 5e-4, 1e-3, 2e-3, 3e-3, 5e-3)


def replay(rule, rec: dict, cap: float) -> dict | None:
    """A converged rule on a continued record's plain wait: the sample at which it stops.

    Exact: a continued record's plain wait is the scene rule's own trajectory, advanced in
    steps of ``check_every`` (bitwise, ``same_realisation``), and a converged rule with the same
    ``check_every`` sees the same samples, decided by the same
    :meth:`edmd.settling.Converged.settled_at`. Another step would be another trajectory
    (advancing 2 then 2 is not bitwise advancing 4: the event sequence is cut elsewhere), so
    it is refused. Returns the sample (with ``settled``), or None when the recorded wait ends
    before the rule decides (it would need a longer record).
    """
    samples = rec["plain"]
    step = samples[0]["t"]
    if rule.check_every != step:
        raise ValueError(f"check_every = {rule.check_every!r} is not the record's step {step!r}: "
                         "a replay is exact only in the record's own steps")
    checks = []
    for s in samples:
        if s["t"] > cap + 1e-9:
            return {**checks[-1][3], "settled": False} if checks else None
        checks.append((s["volumes"], s["bulk_volumes"], s["kinetic"], s))
        if rule.settled_at(checks):
            return {**s, "settled": True}
    if checks and checks[-1][3]["t"] >= cap - 1e-9:
        return {**checks[-1][3], "settled": False}
    return None


def tune(out: str | os.PathLike, scene: Scene, *, windows=TUNE_WINDOWS, tolerances=TUNE_TOLERANCES) -> dict:
    """Cost against accuracy of converged rules other than the scene's, from a continued study.

    Every candidate (window x tolerance, the scene's check_every and kinetic bound) is
    replayed on the study's records (:func:`replay`) and judged like the scene's rule: per
    amplitude and measure, its measurement against the record's longest plain wait (5x the
    scene rule's time) by :func:`analysis.settling.compare_paired`. Writes ``tuning.json``
    and ``tuning.md``. No simulation: seconds.
    """

    outdir = Path(out)
    if scene.settling.rule != "converged":
        raise ValueError(f"tuning replays converged rules on a converged study; {scene.name!r} uses "
                         f"rule {scene.settling.rule!r}")
    path = outdir / "records.jsonl"
    if not path.exists():
        raise ValueError(f"{outdir} holds no study records (records.jsonl): run `tapsuite settle` into it first")
    _check_same_scene(outdir, scene)
    recs = [r for r in read_records(path) if r.get("design") == "continued"]
    if not recs:
        raise ValueError(f"{path} holds no continued records: tuning needs the scene rule's own trajectory")
    base = scene.make_settling()
    cap = scene.tapping.interval
    for r in recs:  # the scene's rule must reproduce each record: else the records are not this scene's
        s = replay(base, r, cap)
        if s is None or s["t"] != r["rule_time"]:
            raise ValueError(f"{path}: the scene's rule does not reproduce record (A = {r['amplitude']:g}, "
                             f"bed {r['bed']}): the records were made with another rule")
    amps = sorted({float(r["amplitude"]) for r in recs})
    rows = []
    for window in windows:
        for tol in tolerances:
            if window > cap:
                continue
            cand = Converged(check_every=base.check_every, window=float(window), tolerance=float(tol),
                             kinetic_energy=base.kinetic_energy)
            row = {"window": float(window), "tolerance": float(tol), "scene_rule": cand == base,
                   "amplitudes": {}, "verdicts": [], "incomplete": 0}
            for a in amps:
                rs = sorted((r for r in recs if float(r["amplitude"]) == a), key=lambda r: r["bed"])
                got = [(r, replay(cand, r, cap)) for r in rs]
                row["incomplete"] += sum(s is None for _, s in got)
                got = [(r, s) for r, s in got if s is not None]
                if len(got) < 2:
                    continue
                entry = {"beds": len(got), "time": _mean_sd([s["t"] for _, s in got]),
                         "cpu": _mean_sd([s["cpu"] for _, s in got]),
                         "events": _mean_sd([s["events"] for _, s in got]),
                         "unsettled": int(sum(not s["settled"] for _, s in got)), "comparisons": {}}
                for m in MEASURES:
                    c = compare_paired(np.array([s[m] for _, s in got]), np.array([r["plain"][-1][m] for r, _ in got]))
                    entry["comparisons"][m] = c.to_dict()
                    row["verdicts"].append(c.verdict)
                row["amplitudes"][f"{a:g}"] = entry
            if row["amplitudes"]:
                es = row["amplitudes"].values()
                row["cpu_per_tap"] = float(np.mean([e["cpu"]["mean"] for e in es]))
                row["worst_relative"] = float(max(abs(c["relative_difference"]) for e in es
                                                  for c in e["comparisons"].values()))
                rows.append(row)
    ref = next((r for r in rows if r["scene_rule"]), None)
    for r in rows:
        r["cpu_ratio"] = r["cpu_per_tap"] / ref["cpu_per_tap"] if ref else math.nan
        kept = [v for v, v0 in zip(r["verdicts"], ref["verdicts"]) if v0 == "passes"] if ref else []
        r["all_pass_where_scene_passes"] = bool(kept) and all(v == "passes" for v in kept)
        r["all_pass"] = bool(r["verdicts"]) and all(v == "passes" for v in r["verdicts"])
    result = {"scene": scene.name, "n_particles": scene.system.n_particles, "records": len(recs),
              "amplitudes": amps, "check_every": base.check_every, "kinetic_energy": base.kinetic_energy,
              "cap": cap, "scene_window": base.window, "scene_tolerance": base.tolerance,
              "volume_window": base.volume_window, "candidates": rows}
    (outdir / "tuning.json").write_text(json.dumps(result, indent=1))
    (outdir / "tuning.md").write_text(render_tuning(result))
    return result


def render_tuning(result: dict) -> str:
    amps = ", ".join(f"{a:g}" for a in result["amplitudes"])
    lines = [f"# Tuning the converged rule: {result['scene']} (N = {result['n_particles']})", "",
             f"Each converged rule (check every {result['check_every']:g}, kinetic energy below "
             f"{result['kinetic_energy']:g} per sphere, cap {result['cap']:g}) replayed exactly on the "
             f"{result['records']} continued records of this study (A = {amps}): its measurement against the "
             "same bed's longest plain wait (5x the scene rule's time), judged as the study judges the scene's "
             f"rule. The scene's rule (window {result['scene_window']:g}, tolerance "
             f"{result['scene_tolerance']:g}) is marked. Verdict letters per amplitude, V then bulk V: "
             "p passes, f fails, c cannot tell. Chosen and judged on the same records: a rule picked here is "
             "confirmed on beds it was not chosen on before a scene adopts it."
             + (f" The scene's rule measures over a rest window of {result['volume_window']:g}; the records keep "
                "V only at the checks, so every rule here, the scene's too, is replayed measuring at its stop, "
                "against the longest wait's value at its instant: the study's own verdicts, over the window, "
                "are in settling.md." if result.get("volume_window") else ""), "",
             "| window | tolerance | time after the tap (max) | CPU s / tap | vs the scene's rule | worst |relative| "
             "difference | verdicts | keeps every pass | passes every verdict |", "|---|---|---|---|---|---|---|---|---|"]
    for r in result["candidates"]:
        es = list(r["amplitudes"].values())
        t = np.mean([e["time"]["mean"] for e in es])
        tmax = max(e["time"]["max"] for e in es)
        mark = " (scene)" if r["scene_rule"] else ""
        letters = " ".join("".join(v[0] for v in r["verdicts"][i:i + 2]) for i in range(0, len(r["verdicts"]), 2))
        lines.append(f"| {r['window']:g}{mark} | {r['tolerance']:g} | {t:.1f} ({tmax:.0f}) | {r['cpu_per_tap']:.3g} | "
                     f"{r['cpu_ratio']:.2f}x | {100 * r['worst_relative']:.2f} % | {letters} | "
                     f"{'yes' if r['all_pass_where_scene_passes'] else 'no'} | "
                     f"{'yes' if r['all_pass'] else 'no'} |")
    if not any(r["all_pass_where_scene_passes"] for r in result["candidates"]):
        lines += ["", "The scene's rule passes nowhere in these records (too few beds for a verdict), so no "
                      "candidate can be said to keep its passes: run more beds first."]
    lines.append("")
    return "\n".join(lines)

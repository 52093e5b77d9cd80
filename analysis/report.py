"""The analysis report: ``report.html`` (self-contained), ``report.md``, ``summary.json``, figures.

Entry point :func:`write_report` (what ``tapsuite analyze RESULTS -o DIR`` calls).
Pipeline per run:

1. load the data (:func:`analysis.io.load_volumes`: HDF5 store, CSV or NPZ);
2. per amplitude, :class:`analysis.convergence.Convergence` -> I(A), invariant
   histogram (last tap), <V>, <phi>;
3. per amplitude with a long trajectory, :class:`analysis.ergodicity.Ergodicity`
   against that amplitude's invariant histogram; burn-in: the ``burn_in``
   argument, else the scene's ``[trajectory] burn_in`` (store) or the NPZ's
   ``trajectory_burn_in``, else I(A) + 1 when the ensemble converged (the
   trajectory starts from a prepared bed, like the ensemble), else
   min(200, L // 10);
4. Edwards' test for each pair (default: neighbouring amplitudes);
5. figures 1-5 (PNG + SVG), then the three report files.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from pathlib import Path

import numpy as np

from analysis.convergence import Convergence, equilibrium_steps_differ
from analysis.edwards import EdwardsTest
from analysis.ergodicity import Ergodicity
from analysis.replica_ergodicity import replica_ergodicity
from analysis.scope import run_scope
from analysis.io import DataError, VolumeData, load_volumes, unsettled_warnings
from analysis.render import (Cell, Section, Table, columns_table, error_key, figure, format_quantity,
                             format_value, json_safe, kv_table, label, render, scene_view, verdict_class)
from analysis import figures as F

__all__ = ["write_report", "write_figures", "analyze", "format_number", "FIGURES", "FIGURE_TITLES"]

FIGURES = {
    "fig1_histograms": "Volume histograms ρᵢ(V) of the replicas at selected taps i (one amplitude): "
                       "their evolution towards the invariant histogram.",
    "fig2_ks_distances": "KS distances D[ρᵢ, ρᵢ₊ₖ] against the tap i for k = 1..K (colour: k, black to "
                         "yellow), the critical value ε* (dashed) and I(A) (solid).",
    "fig3_invariant": "The equilibrium step I(A) (an amplitude that never converges: an arrow up from its "
                      "lower bound) above the invariant mean volume ⟨V⟩(A), with its standard error.",
    "fig4_ergodicity": "D^A(n) of the long trajectories against the critical value ε*(n); per amplitude, the "
                       "trajectory's histogram over the ensemble's, V against tap, and the autocorrelation "
                       "with τ_int marked.",
    "fig5_edwards": "Overlapping histograms: per pair, the two histograms (overlap shaded) above "
                    "ln(ρ_A1/ρ_A2) against V with the linear fit (and the fit over the crossover region).",
}
#: Short titles (the contents list).
FIGURE_TITLES = {
    "fig1_histograms": "volume histograms ρᵢ(V)",
    "fig2_ks_distances": "KS distances D[ρᵢ, ρᵢ₊ₖ]",
    "fig3_invariant": "I(A) and ⟨V⟩(A)",
    "fig4_ergodicity": "ergodicity: D^A(n), histograms, V(tap), autocorrelation",
    "fig5_edwards": "overlapping histograms",
}


def format_number(x) -> str:
    """A number without an error as the reports write it (:func:`analysis.render.format_value`)."""
    return format_value(x)


def _key(a) -> str:
    return repr(float(a))


def analyze(data: VolumeData, *, K=25, alpha=0.01, c_method="paper", burn_in=None,
            edwards_pairs=None, bins="fd", min_count=20, bootstrap=200, replica_burn_in=None):
    """Run every analysis on loaded data; returns (summary dict, objects for the figures).

    ``replica_burn_in``: the test across replicas starts no earlier than this tap (and never
    before I(A) + 1): a burn-in fixed before the data, for ensembles whose I(A) is found at a
    coarse KS resolution and may come while the replicas still relax (None: I(A) + 1).

    ``bootstrap``: resamples of the replica bootstrap of I(A) (0: none); each amplitude's
    summary then has I_se, I_interval, ... and, from the second amplitude on,
    ``I_vs_previous_amplitude`` (:func:`analysis.convergence.equilibrium_steps_differ`).
    """
    notes = []
    conv = {}
    for a in data.amplitudes:
        e = np.asarray(data.ensembles[a], dtype=np.float64)
        if e.ndim == 2 and e.size and np.isnan(e).all():
            notes.append(f"A={a:g}: no completed replica (all {e.shape[0]} rows incomplete): skipped")
            continue
        if e.ndim == 2 and e.shape[1] < 2:
            raise DataError(f"{data.source}: A={a:g} has only tap 0 (the prepared beds); the analysis "
                            "needs at least taps 0 and 1 (K + 1 taps for a convergence verdict)")
        c = Convergence(data.ensembles[a], K=K, alpha=alpha, c_method=c_method,
                        n_particles=data.n_particles, amplitude=a, bootstrap=bootstrap).run().results
        conv[a] = c
        if c.n_dropped:
            notes.append(f"A={a:g}: {c.n_dropped} incomplete replica(s) dropped, {c.n_replicas} used")
        if not c.converged:
            # the reason itself is stated once, in the convergence table
            notes.append(f"A={a:g}: {c.verdict or 'never converges'}; its invariant histogram is the last tap "
                         f"({'untested' if not c.testable else 'not converged'}, interpret with care)")
    if not conv:
        raise DataError(f"{data.source}: no amplitude has a completed replica; nothing to analyse "
                        f"(amplitudes {data.amplitudes}; a trajectory-only file has no ensemble: "
                        "analyse the file of `tapsuite run`, which can hold the trajectories too)")
    erg = {}
    erg_settings = {}
    for a, traj in sorted(data.trajectories.items()):
        if a not in conv:
            notes.append(f"trajectory at A={a:g} has no ensemble to compare with: skipped")
            continue
        if burn_in is not None:
            b, origin = int(burn_in), "burn_in, --burn-in"
        elif data.trajectory_burn_in is not None:
            b, origin = int(data.trajectory_burn_in), "the scene's [trajectory] burn_in"
        elif conv[a].converged:
            b, origin = conv[a].I + 1, "I(A) + 1"
        else:
            b, origin = min(200, traj.size // 10), "min(200, taps / 10)"
        if not 0 <= b <= traj.size - 2:  # never cut silently: the verdict would rest on other taps
            msg = (f"{data.source}: burn-in {b} ({origin}) at A={a:g} is beyond the data: the "
                   f"trajectory has {traj.size} taps, so the burn-in must be at most {max(0, traj.size - 2)}")
            if burn_in is not None:
                raise DataError(msg + "; pass a smaller --burn-in")
            notes.append(f"ergodicity at A={a:g} skipped: {msg}")
            continue
        try:
            erg[a] = Ergodicity(traj, conv[a].invariant.samples, burn_in=b, alpha=alpha,
                                c_method=c_method, amplitude=a).run().results
            erg_settings[a] = b
        except ValueError as exc:
            notes.append(f"ergodicity at A={a:g} skipped: {exc}")
    rep = _replica_ergodicity(data, conv, alpha, notes, replica_burn_in)
    if edwards_pairs is None:
        amps = sorted(conv)
        edwards_pairs = list(zip(amps[:-1], amps[1:]))
    edw = []
    edw_skipped = []
    for a1, a2 in edwards_pairs:
        for a in (a1, a2):
            if a not in conv:
                raise DataError(f"Edwards pair ({a1}, {a2}): no ensemble at amplitude {a}")
        try:
            edw.append(EdwardsTest(conv[a1].invariant.samples, conv[a2].invariant.samples,
                                   amplitudes=(a1, a2), bins=bins, min_count=min_count,
                                   alpha=alpha).run().results)
        except ValueError as exc:
            edw_skipped.append({"amplitudes": [a1, a2], "reason": str(exc)})  # stated once, in the Edwards section
    warnings = unsettled_warnings(data.settling)
    summary = {
        "source": data.source, "measure": data.measure, "engine": data.engine,
        "engine_version": data.engine_version, "n_particles": data.n_particles,
        "box_lengths": list(data.box_lengths) if data.box_lengths else None,
        "scene_text": data.scene_text,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "settings": {"K": K, "alpha": alpha, "c_method": c_method, "bins": bins, "min_count": min_count,
                     "replica_burn_in": replica_burn_in},
        "amplitudes": sorted(conv),
        "convergence": {_key(a): c.summary() for a, c in conv.items()},  # + I_vs_previous_amplitude below
        "ergodicity": {_key(a): {**r.summary(), "burn_in": erg_settings[a]} for a, r in erg.items()},
        "replica_ergodicity": rep,
        "edwards": [r.summary() for r in edw],
        "edwards_skipped": edw_skipped,
        "notes": notes,
        "warnings": warnings,
        "settling": {_key(a): c for a, c in sorted(data.settling.items())},
    }
    amps = sorted(conv)
    for a0, a1 in zip(amps[:-1], amps[1:]):
        if conv[a1].bootstrap is not None or conv[a0].bootstrap is not None:
            try:
                d = equilibrium_steps_differ(conv[a1], conv[a0], labels=(f"{a1:g}", f"{a0:g}"))
            except ValueError:  # one of them has no bootstrap (over its budget): nothing to say
                continue
            summary["convergence"][_key(a1)]["I_vs_previous_amplitude"] = d
    # what the run is big enough to show (analysis.scope): stated at the top of the report
    summary["scope"] = run_scope(summary)
    summary["notes"] += [f"{x['figure']}: too small to show: {x['finding']}; to show it: {x['to_show']}"
                         for x in summary["scope"] if not x["shown"]]
    return json_safe(summary), {"conv": conv, "erg": erg, "edw": edw}


def _replica_ergodicity(data, conv, alpha, notes, replica_burn_in=None) -> dict:
    """Per amplitude, the continued replicas as trajectories (analysis.replica_ergodicity),
    from tap I(A) + 1 on (past the equilibrium step), or from the middle tap when the ensemble
    has not converged; with ``replica_burn_in`` K, from tap K on unless I(A) + 1 is later.
    Replicas still relaxing there are caught by the test's stationarity check ("cannot
    tell"), most of the time (docs/analysis.md)."""
    out = {}
    for a, c in sorted(conv.items()):
        e = np.asarray(data.ensembles[a], dtype=np.float64)
        e = e[np.isfinite(e).all(axis=1)]
        taps = e.shape[1] - 1
        if c.converged:
            b, origin = c.I + 1, "I(A) + 1"
        else:
            b, origin = (taps + 1) // 2, "half the taps (the ensemble has not converged)"
        if replica_burn_in is not None:
            if int(replica_burn_in) >= b:
                b, origin = int(replica_burn_in), "--replica-burn-in"
            else:
                origin += f" (later than --replica-burn-in {int(replica_burn_in)})"
        try:
            res = replica_ergodicity(e, burn_in=b, alpha=alpha, amplitude=a)
        except ValueError as exc:
            notes.append(f"ergodicity across replicas at A={a:g} skipped: {exc}")
            continue
        out[_key(a)] = {**res.to_dict(), "burn_in_from": origin}
    return out


def _fig1_amplitude(objs, requested=None) -> float:
    """Fig. 1's amplitude: the requested one, matched to the data's (1e-9 relative), else the
    middle of the data's amplitudes; one the data lack is bad input naming them."""
    amps = sorted(objs["conv"])
    if requested is None:
        return amps[len(amps) // 2]
    hit = [a for a in amps if math.isclose(float(a), float(requested), rel_tol=1e-9, abs_tol=1e-12)]
    if not hit:
        raise DataError(f"--fig1-amplitude {float(requested):g}: the data have no such amplitude "
                        f"(they have {', '.join(f'{float(a):g}' for a in amps)})")
    return hit[0]


def _figures(data, objs, outdir: Path, fig1_amplitude=None, histogram_taps=None) -> dict:

    made = {}
    a1 = _fig1_amplitude(objs, fig1_amplitude)
    figs = {
        "fig1_histograms": F.figure_histogram_evolution(data.ensembles[a1], histogram_taps,
                                                         amplitude=a1, measure=data.measure),
        "fig2_ks_distances": F.figure_ks_distances(objs["conv"]),
        "fig3_invariant": F.figure_invariant(objs["conv"], measure=data.measure),
    }
    if objs["erg"]:
        figs["fig4_ergodicity"] = F.figure_ergodicity(
            objs["erg"], trajectories=data.trajectories, measure=data.measure,
            invariants={a: objs["conv"][a].invariant.samples for a in objs["erg"]})
    if objs["edw"]:
        figs["fig5_edwards"] = F.figure_edwards(objs["edw"], measure=data.measure)
    for name, fig in figs.items():
        made[name] = F.save_figure(fig, outdir, name)
    return made


# ---------------------------------------------------------------------------- rendering
#: The prose of the report's sections (one copy: the HTML and the Markdown templates both show it).
PROSE = {
    "convergence": (
        "I(A) is the first tap i with D[ρᵢ, ρᵢ₊ₖ] < ε* for every k = 1..K, where "
        "ε* = c(α) √((n₁ + n₂)/(n₁ n₂)). The invariant histogram is one tap's (the last) over all "
        "replicas; ⟨V⟩ and ⟨φ⟩ average each replica over the taps past I(A), with standard errors "
        "over the independent replicas. A test that cannot fail (too few replicas or taps) is "
        "reported as 'cannot tell', never as converged."),
    "ergodicity": (
        "D^A(n) is the KS distance between n uncorrelated samples of one long trajectory (after "
        "its burn-in, subsampled at the stride) and the invariant ensemble histogram at the same "
        "amplitude, against ε*(n). The ergodicity gap is the saturation value of D^A(n) minus ε* "
        "at the largest n."),
    "edwards": (
        "Under Edwards' canonical assumption ln(ρ_A1/ρ_A2) = (1/X_A2 − 1/X_A1) V + const over the "
        "volumes both invariant histograms cover: the slope is the difference of the inverse "
        "compactivities; a significant curvature or a failed χ² rejects the linear form."),
    "no_ergodicity": "No long trajectory in the data: ergodicity not tested by trajectory.",
    "replica_ergodicity": (
        "The ensemble's replicas, past their equilibrium step, are trajectories too: if the "
        "dynamics are ergodic their time averages agree within what their own autocorrelation "
        "allows. Each replica's series is cut into batches of at least 10 τ_int and a one-way "
        "ANOVA compares the batch means between and within replicas (F), after a check that no replica "
        "still drifts (trends of its batch means; a drift gives 'cannot tell'); the spread of the "
        "replicas' averages is given in ensemble standard deviations, with its 95 % interval "
        "(the random-effects model's exact interval) and the smallest spread the test detects "
        "with 80 % probability. It compares means only: replicas whose "
        "histograms differ in shape but not in mean pass it."),
    "no_edwards": "No Edwards test (fewer than two amplitudes with an ensemble).",
}

_META = ("source", "measure", "engine", "engine_version", "n_particles", "box_lengths", "created")


def _amp_head(a) -> str:
    return f"A = {format_value(a)}"


def _overview(summary) -> Table:
    """One row per amplitude: the verdicts and the means a referee reads first."""
    settling = summary.get("settling") or {}
    cols = ["A", "I(A)", "⟨V⟩", "⟨φ⟩", "ergodicity", label("ergodicity_gap"), "ergodicity across replicas"]
    if settling:
        cols.append("measured unsettled")
    rows = []
    for a in summary["amplitudes"]:
        c = summary["convergence"][_key(a)]
        e = summary["ergodicity"].get(_key(a))
        verdict = c.get("verdict") or ("converged" if c["converged"] else "never converges")
        row = [Cell(format_value(a), "key"),
               Cell(format_value(c["I"]), "num") if c["converged"] else Cell(verdict, verdict_class(verdict)),
               Cell(format_value(c["mean_volume"], c["mean_volume_se"]), "num"),
               Cell(format_value(c["mean_phi"], c["mean_phi_se"]), "num") if c["mean_phi"] is not None
               else Cell("n/a (N unknown)", "text")]
        if e:
            gap_err = error_key("ergodicity_gap", e)  # when the analysis gives the gap an error
            row += [Cell(e["verdict"], verdict_class(e["verdict"]) or "text"),
                    Cell(format_value(e["ergodicity_gap"], e[gap_err] if gap_err else None), "num")]
        else:
            row += [Cell("no trajectory", "text"), Cell("—", "num")]
        r = (summary.get("replica_ergodicity") or {}).get(_key(a))
        short = r["verdict"].split(":")[0] if r else "—"   # the whole verdict is in its section
        row.append(Cell(short, verdict_class(short) or "text"))
        if settling:
            st = settling.get(_key(a))
            row.append(Cell(f"{st['unsettled']} of {st['measured']}" if st else "—",
                            "num bad" if st and st["unsettled"] else "num"))
        rows.append(row)
    return Table(cols, rows, caption="Per amplitude")


def _edwards_overview(summary) -> Table | None:
    rows = []
    for e in summary["edwards"]:
        a1, a2 = e["amplitudes"]
        rows.append([Cell(f"{format_value(a1)} / {format_value(a2)}", "key"),
                     Cell(e["verdict"], verdict_class(e["verdict"]) or "text"),
                     Cell(format_value(e["slope"], e.get("slope_err")), "num"),
                     Cell(format_quantity("chi2_p_value", e["chi2_p_value"]), "num"),
                     Cell(format_quantity("f_p_value", e["f_p_value"]), "num")])
    for s in summary["edwards_skipped"]:
        a1, a2 = s["amplitudes"]
        rows.append([Cell(f"{format_value(a1)} / {format_value(a2)}", "key"),
                     Cell("skipped", "unsure"), Cell("—", "num"), Cell("—", "num"), Cell("—", "num")])
    if not rows:
        return None
    return Table(["A₁ / A₂", "Edwards", label("inverse_compactivity_difference"), label("chi2_p_value"),
                  label("f_p_value")], rows, caption="Edwards' test per pair of amplitudes")


def _view(summary, figs: dict, title: str) -> dict:
    """Everything the report templates show, built once for the HTML and the Markdown."""
    amps = summary["amplitudes"]
    settings = summary["settings"]
    same = tuple(k for k in ("K", "alpha") if all(summary["convergence"][_key(a)].get(k) == settings.get(k)
                                                 for a in amps))
    conv = columns_table({_amp_head(a): summary["convergence"][_key(a)] for a in amps},
                         context="convergence", skip=same, corner="quantity",
                         order=("verdict", "I", "mean_volume", "mean_phi"), id="convergence-results")
    erg = (columns_table({_amp_head(float(k)): e for k, e in summary["ergodicity"].items()},
                         context="ergodicity", corner="quantity", order=("verdict", "ergodicity_gap"),
                         id="ergodicity-results")
           if summary["ergodicity"] else None)
    rep = (columns_table({_amp_head(float(k)): e for k, e in summary["replica_ergodicity"].items()},
                         context="replica_ergodicity", corner="quantity",
                         order=("verdict", "between_fraction", "between_low", "between_high", "detectable_fraction",
                                "p_value"),
                         id="replica-ergodicity-results")
           if summary.get("replica_ergodicity") else None)
    edw = (columns_table({f"A = {format_value(e['amplitudes'][0])} / {format_value(e['amplitudes'][1])}": e
                          for e in summary["edwards"]}, context="edwards", skip=("amplitudes",),
                         corner="quantity", order=("verdict", "slope"), id="edwards-results")
           if summary["edwards"] else None)
    skipped = [(f"A = {format_value(s['amplitudes'][0])} / {format_value(s['amplitudes'][1])}", s["reason"])
               for s in summary["edwards_skipped"]]
    meta = {k: summary[k] for k in _META if summary.get(k) is not None}
    data_tables = [kv_table(meta, caption="Provenance"),
                   kv_table(settings, caption="Analysis settings")]
    settling = summary.get("settling") or {}
    settle = (Table(["A", label("measured"), label("unsettled")],
                    [[Cell(format_value(float(k)), "key"), Cell(format_value(c["measured"]), "num"),
                      Cell(format_value(c["unsettled"]), "num bad" if c["unsettled"] else "num")]
                     for k, c in settling.items()], caption="Settling of the stored measurements")
              if settling else None)
    figures = {name: figure(figs[name]["png"], FIGURES[name], name) for name in FIGURES if name in figs}
    numbers = {name: i + 1 for i, name in enumerate(figures)}
    for name, f in figures.items():
        f.number = numbers[name]
    sections = {
        "overview": Section("overview", "Verdicts at a glance"),
        "scene": Section("scene", "The scene and the data"),
        "convergence": Section("convergence", "Convergence of the ensemble histograms"),
        "ergodicity": Section("ergodicity", "Ergodicity"),
        "edwards": Section("edwards", "Edwards' canonical assumption"),
    }
    for i, s in enumerate(sections.values()):
        s.number = i + 1

    def figs_of(*names):
        return [Section(n, f"Figure {numbers[n]}: {FIGURE_TITLES[n]}") for n in names if n in figures]

    sections["convergence"].children = figs_of("fig1_histograms", "fig2_ks_distances", "fig3_invariant") + [
        Section(conv.id, "Results per amplitude")]
    if erg:
        sections["ergodicity"].children = figs_of("fig4_ergodicity") + [Section(erg.id, "Results per amplitude")]
    if rep:
        sections["ergodicity"].children = sections["ergodicity"].children + [
            Section(rep.id, "Across the ensemble's replicas")]
    sections["edwards"].children = figs_of("fig5_edwards") + (
        [Section(edw.id, "Results per pair")] if edw else []) + (
        [Section("edwards-skipped", "Pairs not tested")] if skipped else [])
    contents = list(sections.values())
    if summary["warnings"]:
        contents.insert(0, Section("warnings", f"Warnings ({len(summary['warnings'])})"))
    src = Path(summary["source"]).name
    subtitle = " · ".join(x for x in (
        f"data {src}", f"engine {summary['engine']} {summary.get('engine_version') or ''}".strip()
        if summary.get("engine") else "", f"measure {summary['measure']}", f"written {summary['created']}") if x)
    scene = scene_view({"scene": summary.get("scene_text")})
    return dict(title=title, subtitle=subtitle, warnings=summary["warnings"], notes=summary["notes"],
                contents=contents, sec=sections, overview=_overview(summary),
                edwards_overview=_edwards_overview(summary), scene=scene, data_tables=data_tables,
                settling=settle, conv_table=conv, erg_table=erg, rep_table=rep, edw_table=edw, edw_skipped=skipped,
                figs=figures, fignum=numbers, prose=PROSE,
                footer=f"tapsuite analysis report · {src} · {summary['created']} · the numbers in full "
                       "precision are in summary.json beside this file")


def _render_html(summary, figs: dict, title: str) -> str:
    return render("report.html.j2", **_view(summary, figs, title))


def _render_md(summary, figs: dict, title: str) -> str:
    return render("report.md.j2", **_view(summary, figs, title))


def write_figures(source, outdir, *, measure: str = "volume", n_particles: int | None = None,
                  trajectory_csv=None, fig1_amplitude=None, histogram_taps=None, **options) -> dict:
    """Figs. 1-5 of a results file (or CSV / NPZ / VolumeData) as PNG and SVG in ``outdir``.

    ``options`` are those of :func:`analyze` (K, alpha, c_method, burn_in, edwards_pairs,
    bins, min_count). Returns {figure name: {"png": path, "svg": path}}.
    """
    data = source if isinstance(source, VolumeData) else load_volumes(
        source, measure=measure, trajectory_csv=trajectory_csv, n_particles=n_particles)
    _, objs = analyze(data, **options)
    return _figures(data, objs, Path(outdir), fig1_amplitude, histogram_taps)


def write_report(source, outdir, *, measure: str = "volume", K: int = 25, alpha: float = 0.01,
                 c_method: str = "paper", n_particles: int | None = None, trajectory_csv=None,
                 burn_in: int | None = None, edwards_pairs=None, bins="fd", min_count: int = 20,
                 fig1_amplitude=None, histogram_taps=None, title: str | None = None,
                 bootstrap: int = 200, replica_burn_in: int | None = None) -> dict:
    """Analyse ``source`` (a path or a VolumeData) and write the report into ``outdir``.

    Writes report.html (figures embedded), report.md, summary.json, figN_*.png/svg.
    Returns the summary dict (as written to summary.json).
    """
    data = source if isinstance(source, VolumeData) else load_volumes(
        source, measure=measure, trajectory_csv=trajectory_csv, n_particles=n_particles)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    summary, objs = analyze(data, K=K, alpha=alpha, c_method=c_method, burn_in=burn_in, bootstrap=bootstrap,
                            edwards_pairs=edwards_pairs, bins=bins, min_count=min_count,
                            replica_burn_in=replica_burn_in)
    figs = _figures(data, objs, out, fig1_amplitude, histogram_taps)
    summary["figures"] = {name: {k: Path(p).name for k, p in d.items()} for name, d in figs.items()}
    summary["settings"]["fig1_amplitude"] = float(_fig1_amplitude(objs, fig1_amplitude))
    title = title or f"tapsuite analysis: {Path(data.source).name}"
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    (out / "report.md").write_text(_render_md(summary, figs, title), encoding="utf-8")
    (out / "report.html").write_text(_render_html(summary, figs, title), encoding="utf-8")
    return summary

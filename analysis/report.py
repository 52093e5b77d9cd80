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

import base64
import datetime as _dt
import html
import json
import math
from pathlib import Path

import numpy as np

from analysis.convergence import Convergence, equilibrium_steps_differ
from analysis.edwards import EdwardsTest
from analysis.ergodicity import Ergodicity
from analysis.io import DataError, VolumeData, load_volumes

__all__ = ["write_report", "write_figures", "analyze", "format_number", "FIGURES"]

FIGURES = {
    "fig1_histograms": "Fig. 1 - volume histogram evolution rho_i(V)",
    "fig2_ks_distances": "Fig. 2 - KS distances D[rho_i, rho_i+k], k = 1..K (black to yellow), eps* dashed",
    "fig3_invariant": "Fig. 3 - equilibrium step I(A) and invariant \u27e8V\u27e9(A)",
    "fig4_ergodicity": "Fig. 4 - D^A(n) against eps*(n)",
    "fig5_edwards": "Fig. 5 - overlapping histograms: log ratios, histograms and fits",
}


def format_number(x) -> str:
    """The one way numbers are written in report.html / report.md."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if x is None:
        return "n/a"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    if math.isnan(x):
        return "NaN"
    return f"{x:.6g}"


def _clean(o):
    """JSON-safe: numpy scalars to Python, NaN/inf to None."""
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return None if not math.isfinite(float(o)) else float(o)
    return o


def _key(a) -> str:
    return repr(float(a))


def analyze(data: VolumeData, *, K=25, alpha=0.01, c_method="paper", burn_in=None,
            edwards_pairs=None, bins="fd", min_count=20, bootstrap=200):
    """Run every analysis on loaded data; returns (summary dict, objects for the figures).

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
            notes.append(f"A={a:g}: {c.reason}; its invariant histogram is the last tap "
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
            edw_skipped.append({"amplitudes": [a1, a2], "reason": str(exc)})
            notes.append(f"Edwards test A={a1:g}/{a2:g} skipped: {exc}")
    warnings = [f"A={a:g}: {c['unsettled']} of {c['measured']} measurements reached the interval cap "
                "before the settling rule saw the packing settle: those beds were measured unsettled "
                "(raise [tapping] interval; docs/settling.md)"
                for a, c in sorted(data.settling.items()) if c["unsettled"]]
    summary = {
        "source": data.source, "measure": data.measure, "engine": data.engine,
        "engine_version": data.engine_version, "n_particles": data.n_particles,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "settings": {"K": K, "alpha": alpha, "c_method": c_method, "bins": bins, "min_count": min_count},
        "amplitudes": sorted(conv),
        "convergence": {_key(a): c.summary() for a, c in conv.items()},  # + I_vs_previous_amplitude below
        "ergodicity": {_key(a): {**r.summary(), "burn_in": erg_settings[a]} for a, r in erg.items()},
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
    return _clean(summary), {"conv": conv, "erg": erg, "edw": edw}


def _figures(data, objs, outdir: Path, fig1_amplitude=None, histogram_taps=None) -> dict:
    from analysis import figures as F

    made = {}
    amps = sorted(objs["conv"])
    a1 = fig1_amplitude if fig1_amplitude is not None else amps[len(amps) // 2]
    if a1 not in data.ensembles:
        raise DataError(f"fig1 amplitude {a1} not in the data (has {amps})")
    figs = {
        "fig1_histograms": F.figure_histogram_evolution(data.ensembles[a1], histogram_taps,
                                                         amplitude=a1, measure=data.measure),
        "fig2_ks_distances": F.figure_ks_distances(objs["conv"]),
        "fig3_invariant": F.figure_invariant(objs["conv"], measure=data.measure),
    }
    if objs["erg"]:
        figs["fig4_ergodicity"] = F.figure_ergodicity(objs["erg"])
    if objs["edw"]:
        figs["fig5_edwards"] = F.figure_edwards(objs["edw"], measure=data.measure)
    for name, fig in figs.items():
        made[name] = F.save_figure(fig, outdir, name)
    return made


# ---------------------------------------------------------------------------- rendering
def _rows(d: dict, skip=()):
    for k, v in d.items():
        if k in skip:
            continue
        if isinstance(v, dict):
            for k2, v2 in _rows(v):
                yield f"{k}.{k2}", v2
        elif isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            yield k, ", ".join(format_number(x) for x in v)
        elif isinstance(v, (bool, int, float)) or v is None:
            yield k, format_number(v)
        else:
            yield k, str(v)


def _html_table(d: dict, skip=()) -> str:
    body = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in _rows(d, skip))
    return f"<table>{body}</table>"


def _md_table(d: dict, skip=()) -> str:
    lines = ["| quantity | value |", "| --- | --- |"]
    lines += [f"| {k} | {v.replace('|', '/')} |" for k, v in _rows(d, skip)]
    return "\n".join(lines)


def _overview(summary):
    rows = []
    for a in summary["amplitudes"]:
        c = summary["convergence"][_key(a)]
        e = summary["ergodicity"].get(_key(a))
        rows.append({
            "A": format_number(a),
            "I(A)": format_number(c["I"]) if c["converged"] else c.get("verdict") or "never converges",
            "\u27e8V\u27e9": f"{format_number(c['mean_volume'])} ± {format_number(c['mean_volume_se'])}",
            "\u27e8phi\u27e9": (f"{format_number(c['mean_phi'])} ± {format_number(c['mean_phi_se'])}"
                      if c["mean_phi"] is not None else "n/a (N unknown)"),
            "ergodicity": f"{e['verdict']} (gap {format_number(e['ergodicity_gap'])})" if e else "no trajectory",
        })
    return rows


CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#f4f4f4;font-weight:600}figure{margin:1em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.9em;color:#555}.verdict{font-weight:600}.note{color:#8a4b00}
.warning{color:#fff;background:#b00020;padding:.5em .8em;font-weight:600}
"""


def _render_html(summary, figs: dict, title: str) -> str:
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{CSS}</style></head><body><h1>{html.escape(title)}</h1>"]
    for w in summary["warnings"]:
        parts.append(f"<p class='warning'>WARNING: {html.escape(w)}</p>")
    meta = {k: summary[k] for k in ("source", "measure", "engine", "engine_version", "n_particles", "created")}
    parts.append(_html_table({**meta, **{"settings": summary["settings"]}}))
    ov = _overview(summary)
    parts.append("<h2>Overview</h2><table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in ov[0]) + "</tr>")
    for r in ov:
        parts.append("<tr>" + "".join(f"<td>{html.escape(v)}</td>" for v in r.values()) + "</tr>")
    parts.append("</table>")
    if summary["notes"]:
        parts.append("<ul>" + "".join(f"<li class='note'>{html.escape(n)}</li>" for n in summary["notes"]) + "</ul>")

    def fig(name):
        if name not in figs:
            return ""
        data = base64.b64encode(Path(figs[name]["png"]).read_bytes()).decode("ascii")
        return (f"<figure id='{name}'><img alt='{html.escape(FIGURES[name])}' src='data:image/png;base64,{data}'>"
                f"<figcaption>{html.escape(FIGURES[name])}</figcaption></figure>")

    parts.append("<h2>Convergence of the ensemble histograms</h2>")
    parts.append("<p>I(A) is the first tap i with D[rho_i, rho_i+k] &lt; eps* for every k = 1..K "
                 "(eps* = c(alpha) sqrt((n1+n2)/(n1 n2))). The invariant histogram is one tap's "
                 "(the last) over all replicas; &lt;V&gt; and &lt;phi&gt; average each replica over the "
                 "taps past I(A), with standard errors over the independent replicas.</p>")
    parts.append(fig("fig1_histograms") + fig("fig2_ks_distances") + fig("fig3_invariant"))
    for a in summary["amplitudes"]:
        c = summary["convergence"][_key(a)]
        state = f"I = {format_number(c['I'])}" if c["converged"] else c.get("verdict") or "never converges"
        parts.append(f"<h3>A = {format_number(a)}: <span class='verdict'>{state}</span></h3>")
        parts.append(_html_table(c))
    parts.append("<h2>Ergodicity</h2>")
    if summary["ergodicity"]:
        parts.append(fig("fig4_ergodicity"))
        for k, e in summary["ergodicity"].items():
            parts.append(f"<h3>A = {format_number(float(k))}: <span class='verdict'>{html.escape(e['verdict'])}</span>"
                         f" (gap {format_number(e['ergodicity_gap'])})</h3>")
            parts.append(_html_table(e))
    else:
        parts.append("<p>No long trajectory in the data: ergodicity not tested.</p>")
    parts.append("<h2>Edwards' canonical assumption (overlapping histograms)</h2>")
    if summary["edwards"]:
        parts.append("<p>ln(rho_A1/rho_A2) = (1/X_A2 - 1/X_A1) V + const under Edwards; the slope is "
                     "the difference of inverse compactivities.</p>")
        parts.append(fig("fig5_edwards"))
        for e in summary["edwards"]:
            a1, a2 = e["amplitudes"]
            parts.append(f"<h3>A = {format_number(a1)} / {format_number(a2)}: "
                         f"<span class='verdict'>{html.escape(e['verdict'])}</span></h3>")
            parts.append(_html_table(e))
    else:
        parts.append("<p>No Edwards test (fewer than two amplitudes, or no overlap).</p>")
    for s in summary["edwards_skipped"]:
        parts.append(f"<p class='note'>Skipped {html.escape(str(s['amplitudes']))}: {html.escape(s['reason'])}</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _render_md(summary, figs: dict, title: str) -> str:
    out = [f"# {title}", ""]
    out += [f"> **WARNING:** {w}" for w in summary["warnings"]] + ([""] if summary["warnings"] else [])
    meta = {k: summary[k] for k in ("source", "measure", "engine", "engine_version", "n_particles", "created")}
    out += [_md_table({**meta, "settings": summary["settings"]}), "", "## Overview", ""]
    ov = _overview(summary)
    out.append("| " + " | ".join(ov[0]) + " |")
    out.append("|" + " --- |" * len(ov[0]))
    out += ["| " + " | ".join(r.values()) + " |" for r in ov]
    out.append("")
    out += [f"- {n}" for n in summary["notes"]]
    for name in FIGURES:
        if name in figs:
            out += ["", f"![{FIGURES[name]}]({Path(figs[name]['png']).name})"]
    out += ["", "## Convergence", ""]
    for a in summary["amplitudes"]:
        out += [f"### A = {format_number(a)}", "", _md_table(summary["convergence"][_key(a)]), ""]
    out += ["## Ergodicity", ""]
    for k, e in summary["ergodicity"].items():
        out += [f"### A = {format_number(float(k))}: {e['verdict']}", "", _md_table(e), ""]
    out += ["## Edwards", ""]
    for e in summary["edwards"]:
        out += [f"### A = {format_number(e['amplitudes'][0])} / {format_number(e['amplitudes'][1])}: "
                f"{e['verdict']}", "", _md_table(e), ""]
    return "\n".join(out) + "\n"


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
                 bootstrap: int = 200) -> dict:
    """Analyse ``source`` (a path or a VolumeData) and write the report into ``outdir``.

    Writes report.html (figures embedded), report.md, summary.json, figN_*.png/svg.
    Returns the summary dict (as written to summary.json).
    """
    data = source if isinstance(source, VolumeData) else load_volumes(
        source, measure=measure, trajectory_csv=trajectory_csv, n_particles=n_particles)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    summary, objs = analyze(data, K=K, alpha=alpha, c_method=c_method, burn_in=burn_in, bootstrap=bootstrap,
                            edwards_pairs=edwards_pairs, bins=bins, min_count=min_count)
    figs = _figures(data, objs, out, fig1_amplitude, histogram_taps)
    summary["figures"] = {name: {k: Path(p).name for k, p in d.items()} for name, d in figs.items()}
    title = title or f"tapsuite analysis: {Path(data.source).name}"
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    (out / "report.md").write_text(_render_md(summary, figs, title), encoding="utf-8")
    (out / "report.html").write_text(_render_html(summary, figs, title), encoding="utf-8")
    return summary

"""Soft spheres towards hard ones: a DEM leg's contact-time series extrapolated to t_c -> 0.

Given a reference store (EDMD) and stores of one DEM engine run at several contact times on
the same prepared beds (the same replica seeds), :func:`contact_time_series` fits, per
amplitude and volume measure, the paired difference phi_DEM(t_c) - phi_ref with a straight
line in t_c, replica by replica (:func:`analysis.extrapolation.paired_extrapolation`), and
reports the difference at every t_c and at t_c -> 0 with its standard error, the slope, and
whether a line describes the series. A line is the leading order: the soft contact's
duration, which sets its departure from an instantaneous collision, is t_c itself.

The contact time of a store is its engine table's ``contact_time`` as the run stored it
(``metadata[engine]``). Stores of one engine whose other contact settings differ (a
recalibrated damping at each t_c keeps e(u) fixed) are one series: the settings that
differ are listed beside it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from analysis.convergence import replica_means
from analysis.extrapolation import paired_extrapolation
from analysis.render import format_value
from analysis.store import open_results

__all__ = ["contact_time", "contact_time_series", "series_markdown", "plot_series", "SIGMA"]

SIGMA = 2.0   # the t_c -> 0 difference agrees within SIGMA paired standard errors
MEASURES = ("volume", "bulk_volume")
_WORD = {"volume": "V", "bulk_volume": "bulk V"}
#: Engine-table keys that follow from the contact time (not a different contact).
_DERIVED = ("contact_time", "stiffness", "timestep", "damping_coefficient", "wall_damping_coefficient", "source")


def contact_time(results) -> float | None:
    """The contact time the store's engine ran at, or None (an engine without one: EDMD)."""
    table = (results.metadata or {}).get(results.engine)
    if not isinstance(table, dict) or table.get("contact_time") is None:
        return None
    return float(table["contact_time"])


def _phi_tails(r, amplitude, measure, first):
    v = r.volumes(amplitude) if measure == "volume" else r.bulk_volumes(amplitude)
    v = v[:, :r.taps + 1]
    nv = r.n_particles * math.pi / 6.0
    return replica_means(nv / v, first, r.completed(amplitude))


def contact_time_series(reference, stores, *, tail: int | None = None) -> list[dict]:
    """One series per engine among ``stores`` with at least two contact times.

    Returns ``[{"engine", "contact_times", "paths", "differing_settings", "tail_taps",
    "rows": [{"amplitude", "measure", "n", "phi_reference", "differences",
    "differences_se", "extrapolated", "extrapolated_se", "relative", "relative_se",
    "slope", "slope_se", "worst_residual_sigma", "line_fits", "agrees"}], "verdicts"}]``.
    """
    ref = open_results(Path(reference))
    groups: dict[str, list] = {}
    for p in stores:
        r = open_results(Path(p))
        tc = contact_time(r)
        if tc is not None:
            groups.setdefault(r.engine, []).append((tc, Path(p), r))
    out = []
    for engine, members in groups.items():
        members.sort(key=lambda m: -m[0])          # softest first
        tcs = [m[0] for m in members]
        if len(set(tcs)) < 2:
            continue
        if len(set(tcs)) != len(tcs):
            raise ValueError(f"two {engine} stores share a contact time ({tcs}): one store per t_c in a series")
        taps = min([ref.taps] + [m[2].taps for m in members])
        t = tail if tail is not None else max(1, taps // 2)
        if not 1 <= t <= taps:
            raise ValueError(f"tail must lie in [1, {taps}], not {t}")
        first = taps - t + 1
        tables = [m[2].metadata.get(engine, {}) for m in members]
        keys = sorted(set().union(*tables) - set(_DERIVED))
        differing = {k: [tb.get(k) for tb in tables] for k in keys if len({repr(tb.get(k)) for tb in tables}) > 1}
        seeds = set(ref.seeds.tolist())
        for m in members:
            seeds &= set(m[2].seeds.tolist())
        seeds = sorted(seeds)
        amps = sorted(set(ref.amplitudes).intersection(*[set(m[2].amplitudes) for m in members]))
        rows = []
        for a in amps:
            for meas in MEASURES:
                def aligned(r):
                    idx = {int(s): i for i, s in enumerate(r.seeds.tolist())}
                    vals = _phi_tails(r, a, meas, first)
                    return np.array([vals[idx[s]] for s in seeds])
                e = aligned(ref)
                y = np.vstack([aligned(m[2]) for m in members])
                try:
                    fit = paired_extrapolation(tcs, y, e)
                except ValueError:
                    continue                                  # fewer than two complete pairs yet
                phi_ref = float(np.nanmean(e))
                rows.append({
                    "amplitude": a, "measure": meas, "n": fit.n, "phi_reference": phi_ref,
                    "differences": list(fit.differences), "differences_se": list(fit.differences_se),
                    "extrapolated": fit.difference, "extrapolated_se": fit.difference_se,
                    "relative": fit.difference / phi_ref, "relative_se": fit.difference_se / phi_ref,
                    "slope": fit.slope, "slope_se": fit.slope_se,
                    "worst_residual_sigma": fit.worst_residual_sigma, "line_fits": fit.line_fits,
                    "agrees": fit.agrees(SIGMA),
                    "stiffest_agrees": bool(abs(fit.differences[-1]) <= SIGMA * fit.differences_se[-1]),
                })
        out.append({"engine": engine, "contact_times": tcs, "paths": [str(m[1]) for m in members],
                    "reference": str(reference), "reference_engine": ref.engine,
                    "differing_settings": differing, "tail_taps": t, "paired_seeds": len(seeds),
                    "rows": rows, "verdicts": _verdicts(engine, ref.engine, rows)})
    return out


def _verdicts(engine, ref_engine, rows):
    verdicts = []
    for meas in MEASURES:
        rs = [r for r in rows if r["measure"] == meas]
        if not rs:
            continue
        off = [r["amplitude"] for r in rs if not r["agrees"]]
        stiff_off = [r["amplitude"] for r in rs if not r["stiffest_agrees"]]
        bent = [r["amplitude"] for r in rs if r["line_fits"] is False]
        both = [r["amplitude"] for r in rs if not r["agrees"] and not r["stiffest_agrees"]]
        detail = ("t_c -> 0: " + ("within" if not off else "beyond") + f" {SIGMA:g} σ"
                  + ("" if not off else " at A = " + ", ".join(f"{a:g}" for a in off))
                  + "; stiffest t_c: " + ("within" if not stiff_off else "beyond") + f" {SIGMA:g} σ"
                  + ("" if not stiff_off else " at A = " + ", ".join(f"{a:g}" for a in stiff_off))
                  + ("" if not bent else "; the line does not describe the series at A = "
                     + ", ".join(f"{a:g}" for a in bent)))
        verdicts.append({"claim": f"{engine} at its stiffest contact or extrapolated to t_c -> 0 agrees with "
                                  f"{ref_engine} within {SIGMA:g} σ of the paired difference ({_WORD[meas]})",
                         "status": "fails" if both else "holds", "holds": not both, "detail": detail})
    return verdicts


def series_markdown(series: list[dict]) -> list[str]:
    """Markdown lines: per series a table of paired Δφ at each t_c and at t_c -> 0, and verdicts."""
    lines = []
    for s in series:
        tcs = s["contact_times"]
        lines += ["", f"## {s['engine']}: contact-time series against {s['reference_engine']} (t_c -> 0)", "",
                  f"Paired replicas: {s['paired_seeds']} seeds in every store; per replica the mean of φ over "
                  f"the last {s['tail_taps']} taps. Δφ = φ_{s['engine']} − φ_{s['reference_engine']} (paired "
                  "mean ± standard error); the t_c -> 0 value is the intercept of a line in t_c fitted "
                  "replica by replica; 'line' gives the largest residual of that line in standard errors.", ""]
        if s["differing_settings"]:
            lines.append("Settings that differ along the series besides t_c: "
                         + "; ".join(f"{k} = {v}" for k, v in s["differing_settings"].items()) + ".")
            lines.append("")
        head = ("| A | measure | pairs | " + " | ".join(f"Δφ at t_c = {tc:g}" for tc in tcs)
                + " | Δφ at t_c -> 0 | Δφ / φ at t_c -> 0 | line | verdict |")
        lines += [head, "|" + "---|" * (7 + len(tcs))]
        for r in s["rows"]:
            cells = [format_value(d, e) for d, e in zip(r["differences"], r["differences_se"])]
            line = ("—" if r["line_fits"] is None else
                    f"{r['worst_residual_sigma']:.2g} σ" + ("" if r["line_fits"] else " (bent)"))
            verdict = "agrees" if (r["agrees"] or r["stiffest_agrees"]) else "DIFFERS"
            lines.append(f"| {r['amplitude']:g} | {_WORD[r['measure']]} | {r['n']} | " + " | ".join(cells)
                         + f" | {format_value(r['extrapolated'], r['extrapolated_se'])} | "
                         f"{format_value(100 * r['relative'], 100 * r['relative_se'])} % | {line} | {verdict} |")
        lines.append("")
        for v in s["verdicts"]:
            lines.append(f"* **{v['status']}**: {v['claim']}: {v['detail']}")
    return lines


def plot_series(s: dict, measure: str):
    """Paired Δφ against t_c per amplitude, with the fitted line and its t_c -> 0 value."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    rows = [r for r in s["rows"] if r["measure"] == measure]
    fig, axes = plt.subplots(1, max(1, len(rows)), figsize=(3.4 * max(1, len(rows)), 3.2), squeeze=False)
    tcs = np.array(s["contact_times"])
    for ax, r in zip(axes[0], rows):
        ax.errorbar(tcs, r["differences"], yerr=r["differences_se"], marker="o", capsize=3, ls="none",
                    label=s["engine"])
        xs = np.linspace(0.0, tcs.max(), 20)
        ax.plot(xs, r["extrapolated"] + r["slope"] * xs, color="0.4", lw=1)
        ax.errorbar([0.0], [r["extrapolated"]], yerr=[r["extrapolated_se"]], marker="s", color="k", capsize=3,
                    label=r"$t_c \to 0$")
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_title(f"A = {r['amplitude']:g}")
        ax.set_xlabel(r"contact time $t_c$ / $\sqrt{a/g}$")
        ax.set_ylabel(rf"paired $\Delta\phi$ ({_WORD[measure]}), dimensionless")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return fig

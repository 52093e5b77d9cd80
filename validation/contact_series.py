"""Soft spheres towards hard ones: a DEM leg's contact-time series extrapolated to t_c -> 0.

Given a reference store (EDMD) and stores of one DEM engine run at several contact times on
the same prepared beds (the same replica seeds), :func:`contact_time_series` fits, per
amplitude and volume measure, the paired difference phi_DEM(t_c) - phi_ref with a straight
line in t_c, replica by replica (:func:`analysis.extrapolation.paired_extrapolation`), and
reports the difference at every t_c and at t_c -> 0 with its standard error, the slope, and
whether a line describes the series. A line is the assumed leading order (the soft
contact's duration, which sets its departure from an instantaneous collision, is t_c
itself); the static Hertz overlap under load goes as t_c^(5/3), so the line check matters.

The verdict per amplitude and measure judges one pre-declared estimand: the t_c -> 0
intercept when the line describes the series (its residual within the Student-t bound),
else the stiffest contact's paired difference. Consistent: |d| <= t se (t the 97.5 %
Student quantile, n - 1); resolved: t se <= RESOLUTION x phi (0.3 %). Holds when consistent
and resolved at every amplitude; fails when inconsistent at any (a difference stands at any
size); otherwise "cannot tell at this size", with the replicas that would resolve 0.3 %
(n (t se / (0.3 % phi))^2). Fewer than MIN_PAIRS complete pairs (a series still running):
no fitted row, but a pending entry that says how many pairs each store has, so a partial
report says what it waits for.

The contact time of a store is its engine table's ``contact_time`` as the run stored it
(``metadata[engine]``). Stores of one engine whose other contact settings differ (a
recalibrated damping at each t_c keeps e(u) fixed) are one series: the settings that
differ are listed beside it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import stats

from analysis.convergence import replica_means
from analysis.extrapolation import paired_extrapolation
from analysis.render import format_value
from analysis.store import open_results

__all__ = ["contact_time", "contact_time_series", "series_markdown", "plot_series", "RESOLUTION", "MIN_PAIRS"]

#: the resolution the same-physics acceptance asks of a volume measure: 0.3 % of phi
RESOLUTION = 3e-3
#: a row needs this many replicas complete at every t_c and in the reference
MIN_PAIRS = 3
MEASURES = ("volume", "bulk_volume")
_WORD = {"volume": "V", "bulk_volume": "bulk V"}
#: Engine-table keys that follow from the contact time (not a different contact).
_DERIVED = ("contact_time", "stiffness", "timestep", "damping_coefficient", "wall_damping_coefficient", "source")
#: Keys that change a measurement's sampling, not the dynamics (the trajectory is bitwise the
#: same at any value: tests/test_lammps_bed.py): listed apart, never as a different contact.
_DIAGNOSTIC = ("overlap_check_every",)


def contact_time(results) -> float | None:
    """The contact time the store's engine ran at, or None (an engine without one: EDMD)."""
    table = (results.metadata or {}).get(results.engine)
    if not isinstance(table, dict) or table.get("contact_time") is None:
        return None
    return float(table["contact_time"])


def _phi_tails(r, amplitude, measure, first, taps):
    """Per replica the mean of phi over taps first..taps (the series' common window)."""
    v = r.volumes(amplitude) if measure == "volume" else r.bulk_volumes(amplitude)
    v = v[:, :taps + 1]
    nv = r.n_particles * math.pi / 6.0
    return replica_means(nv / v, first, r.completed(amplitude))


def contact_time_series(reference, stores, *, tail: int | None = None) -> list[dict]:
    """One series per engine among ``stores`` with at least two contact times.

    Returns ``[{"engine", "contact_times", "paths", "differing_settings", "tail_taps",
    "rows": [{"amplitude", "measure", "n", "phi_reference", "differences",
    "differences_se", "extrapolated", "extrapolated_se", "relative", "relative_se",
    "slope", "slope_se", "worst_residual_sigma", "line_fits", "agrees"}], "pending": [{"amplitude",
    "measure", "complete"}], "verdicts"}]``; ``complete`` is the number of the paired seeds each
    store (the reference, then the series softest first) has finished.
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
        varies = {k: [tb.get(k) for tb in tables] for k in keys if len({repr(tb.get(k)) for tb in tables}) > 1}
        differing = {k: v for k, v in varies.items() if k not in _DIAGNOSTIC}
        diagnostics = {k: v for k, v in varies.items() if k in _DIAGNOSTIC}
        seeds = set(ref.seeds.tolist())
        for m in members:
            seeds &= set(m[2].seeds.tolist())
        seeds = sorted(seeds)
        amps = sorted(set(ref.amplitudes).intersection(*[set(m[2].amplitudes) for m in members]))
        rows, pending = [], []
        for a in amps:
            for meas in MEASURES:
                def aligned(r):
                    idx = {int(s): i for i, s in enumerate(r.seeds.tolist())}
                    vals = _phi_tails(r, a, meas, first, taps)
                    return np.array([vals[idx[s]] for s in seeds])
                e = aligned(ref)
                y = np.vstack([aligned(m[2]) for m in members])
                ok = np.all(np.isfinite(y), axis=0) & np.isfinite(e)
                if ok.sum() < MIN_PAIRS:                      # too few complete pairs yet
                    pending.append({"amplitude": a, "measure": meas,
                                    "complete": [int(np.isfinite(e).sum())]
                                    + [int(k) for k in np.isfinite(y).sum(axis=1)]})
                    continue
                fit = paired_extrapolation(tcs, y, e)
                rows.append(_row(a, meas, fit, float(e[ok].mean()), dropped=len(seeds) - int(ok.sum())))
        out.append({"engine": engine, "contact_times": tcs, "paths": [str(m[1]) for m in members],
                    "reference": str(reference), "reference_engine": ref.engine,
                    "differing_settings": differing, "differing_diagnostics": diagnostics, "tail_taps": t, "paired_seeds": len(seeds),
                    "rows": rows, "pending": pending, "verdicts": _verdicts(engine, ref.engine, rows)})
    return out


def _judge(d: float, se: float, n: int, phi: float) -> tuple[str, int | None]:
    """("consistent" | "differs" | "unresolved", replicas that would resolve RESOLUTION)."""
    t = float(stats.t.ppf(0.975, n - 1))
    if abs(d) > t * se:
        return "differs", None
    tol = RESOLUTION * abs(phi)
    if t * se <= tol:
        return "consistent", None
    return "unresolved", math.ceil(n * (t * se / tol) ** 2)


def _row(a, meas, fit, phi_ref: float, *, dropped: int) -> dict:
    t = float(stats.t.ppf(0.975, fit.n - 1))
    line = fit.line_fits is not False and not (math.isfinite(fit.worst_residual_sigma)
                                                and fit.worst_residual_sigma > t)
    d, se = ((fit.difference, fit.difference_se) if line else (fit.differences[-1], fit.differences_se[-1]))
    state, need = _judge(d, se, fit.n, phi_ref)
    return {"amplitude": a, "measure": meas, "n": fit.n, "dropped": dropped, "phi_reference": phi_ref,
            "differences": list(fit.differences), "differences_se": list(fit.differences_se),
            "extrapolated": fit.difference, "extrapolated_se": fit.difference_se,
            "relative": fit.difference / phi_ref, "relative_se": fit.difference_se / phi_ref,
            "slope": fit.slope, "slope_se": fit.slope_se, "t_quantile": t,
            "worst_residual_sigma": fit.worst_residual_sigma, "line_fits": line,
            "judged": "t_c -> 0" if line else "stiffest t_c", "judged_difference": d, "judged_se": se,
            "state": state, "replicas_to_resolve": need}


def _verdicts(engine, ref_engine, rows):
    verdicts = []
    for meas in MEASURES:
        rs = [r for r in rows if r["measure"] == meas]
        if not rs:
            continue
        def at(state):
            return [r for r in rs if r["state"] == state]
        differs, unresolved = at("differs"), at("unresolved")
        judged = sorted({r["judged"] for r in rs})
        parts = [f"judged: {', '.join(judged)}"]
        if differs:
            parts.append("differs at " + ", ".join(
                f"A = {r['amplitude']:g} ({100 * r['judged_difference'] / r['phi_reference']:+.2f} ± "
                f"{100 * r['judged_se'] / r['phi_reference']:.2f} %)" for r in differs))
        if unresolved:
            parts.append("consistent but not resolved to 0.3 % at " + ", ".join(
                f"A = {r['amplitude']:g} (t se = {100 * r['t_quantile'] * r['judged_se'] / r['phi_reference']:.2f} %; "
                f"~{r['replicas_to_resolve']} replicas would tell)" for r in unresolved))
        status = "fails" if differs else ("cannot tell" if unresolved else "holds")
        verdicts.append({"claim": f"{engine} at t_c -> 0 (or its stiffest contact where a line does not describe "
                                  f"the series) agrees with {ref_engine} within the paired error, resolved to "
                                  f"0.3 % ({_WORD[meas]})",
                         "status": status, "holds": None if status == "cannot tell" else status == "holds",
                         "detail": "; ".join(parts)})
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
                  "replica by replica; 'line' gives the largest residual of that line in standard errors. "
                  "The verdict judges the intercept where the line fits, else the stiffest t_c: agrees when "
                  "|Δφ| <= t se and t se <= 0.3 % of φ (t: Student, 97.5 %).", ""]
        if s["differing_settings"]:
            lines.append("Settings that differ along the series besides t_c: "
                         + "; ".join(f"{k} = {v}" for k, v in s["differing_settings"].items()) + ".")
            lines.append("")
        if s.get("differing_diagnostics"):
            lines.append("Measurement settings that differ (the trajectory is the same at any value): "
                         + "; ".join(f"{k} = {v}" for k, v in s["differing_diagnostics"].items()) + ".")
            lines.append("")
        head = ("| A | measure | pairs | " + " | ".join(f"Δφ at t_c = {tc:g}" for tc in tcs)
                + " | Δφ at t_c -> 0 | Δφ / φ at t_c -> 0 | line | verdict |")
        lines += [head, "|" + "---|" * (7 + len(tcs))]
        for r in s["rows"]:
            cells = [format_value(d, e) for d, e in zip(r["differences"], r["differences_se"])]
            line = ("—" if not math.isfinite(r["worst_residual_sigma"]) else
                    f"{r['worst_residual_sigma']:.2g} σ" + ("" if r["line_fits"] else " (bent)"))
            verdict = {"consistent": "agrees", "differs": "DIFFERS",
                       "unresolved": f"cannot tell (~{r['replicas_to_resolve']} replicas)"}[r["state"]]
            lines.append(f"| {r['amplitude']:g} | {_WORD[r['measure']]} | {r['n']} | " + " | ".join(cells)
                         + f" | {format_value(r['extrapolated'], r['extrapolated_se'])} | "
                         f"{format_value(100 * r['relative'], 100 * r['relative_se'])} % | {line} | {verdict} |")
        for p in s.get("pending", []):
            cells = ["—"] * len(tcs)
            done = ", ".join(f"{n}" for n in p["complete"])
            lines.append(f"| {p['amplitude']:g} | {_WORD[p['measure']]} | < {MIN_PAIRS} | " + " | ".join(cells)
                         + f" | — | — | — | pending: complete replicas {done} "
                         f"({s['reference_engine']}, then t_c = " + ", ".join(f"{tc:g}" for tc in tcs) + ") |")
        lines.append("")
        if not s["rows"]:
            lines.append(f"* **pending**: no amplitude has {MIN_PAIRS} replicas complete in every store yet; "
                         "no verdict.")
        for v in s["verdicts"]:
            lines.append(f"* **{v['status']}**: {v['claim']}: {v['detail']}")
    return lines


def plot_series(s: dict, measure: str):
    """Paired Δφ against t_c per amplitude, with the fitted line and its t_c -> 0 value;
    None when the series has no fitted row for ``measure`` yet."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    rows = [r for r in s["rows"] if r["measure"] == measure]
    if not rows:
        return None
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

"""Soft spheres towards hard ones: a DEM leg's contact-time series extrapolated to t_c -> 0.

Given a reference store (EDMD) and stores of one DEM engine run at several contact times on
the same prepared beds (the same replica seeds), :func:`contact_time_series` takes, per
amplitude and volume measure, the paired difference d(t_c) = phi_DEM(t_c) - phi_ref replica
by replica and extrapolates it to t_c -> 0 (:func:`analysis.extrapolation.paired_extrapolation`)
under three models d = c + s t_c^p (:data:`EXPONENTS`): p = 1, the contact's duration at
leading order; p = 5/3, the static Hertz overlap under load; p = 1/2, a slower approach
that three contact times cannot exclude. The models disagree most where the series is far
from converged (with t_c = 1e-2, 3e-3, 1e-3 the p = 1 intercept weighs the points -0.22,
0.51, 0.72; a true p = 1/2 puts it ~28 % of the softest difference off), so no single
model is trusted: a model whose curvature contrast the data reject (its residual beyond
the Student-t bound) is dropped, and the others must agree.

Verdict per amplitude and measure, with at least :data:`VERDICT_PAIRS` pairs (fewer give a
provisional row, no verdict; fewer than :data:`MIN_PAIRS`, a pending entry):

* **agrees** when the stiffest contact, or every admitted model's t_c -> 0 value, is
  *equivalent* to the reference: |d| + t se <= RESOLUTION x phi (0.3 %; t the 97.5 % Student
  quantile, n - 1: an equivalence test, so a true difference up to 0.3 % and no more passes).
  Either route is the acceptance's ("at the stiffest contact, or extrapolated"); taking the
  better of two at most doubles the 2.5 % false-agreement rate of one;
* **beyond** when the stiffest contact and every admitted model lie beyond the tolerance with
  one sign: |d| - t_B se > 0.3 % of phi, t_B Bonferroni-corrected over the amplitudes (the
  measure fails if any amplitude is beyond, so its false-alarm rate stays at 5 % overall);
* **differs** when they all differ from zero with one sign (|d| > t_B se) but not beyond the
  tolerance: a difference is detected whose size against 0.3 % this sample cannot tell;
* otherwise **unresolved**. Both of the last two give "cannot tell at this size", with the
  replicas that would give the equivalence test 80 % power if the true difference were 0:
  n ((t + 1.28) se / (0.3 % phi))^2, through whichever route needs fewer (the p = 1/2 model's
  intercept has the largest error: its weights on the three points have norm 1.39 against
  0.91 for p = 1).

Where the data reject all three models the stiffest contact is judged alone. A measure holds
when every amplitude agrees, fails when any is beyond, and cannot tell otherwise, also while
any amplitude is still pending.

The errors are statistical. A difference that does not vanish as t_c -> 0 (the two laws'
low-speed ends, the two legs' settled criteria, the timestep's share of e(u) at fixed
dt / t_c) is in every estimate alike: a "differs" is a difference of the two protocols,
and what causes it is the README's to argue. Capped (unsettled) measurements of each store
are counted beside the series (:func:`analysis.io.settling_counts`).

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
from analysis.io import settling_counts
from analysis.render import format_value
from analysis.store import open_results

__all__ = ["contact_time", "contact_time_series", "series_markdown", "plot_series", "judge_difference",
           "replicas_for_power", "RESOLUTION", "MIN_PAIRS", "VERDICT_PAIRS"]

#: the resolution the same-physics acceptance asks of a volume measure: 0.3 % of phi
RESOLUTION = 3e-3
#: a row needs this many replicas complete at every t_c and in the reference
MIN_PAIRS = 3
#: ... and this many for a verdict (the same-physics acceptance: at least 10 paired replicas)
VERDICT_PAIRS = 10
#: the models d = c + s t_c^p of the approach to t_c -> 0 (module doc)
EXPONENTS = (1.0, 5.0 / 3.0, 0.5)
#: the normal quantile of 80 % power (one side of a two-sided equivalence margin: Phi^-1(0.9))
_Z80 = 1.2816
MEASURES = ("volume", "bulk_volume")
_WORD = {"volume": "V", "bulk_volume": "bulk V"}
#: Engine-table keys that follow from the contact time (not a different contact).
_DERIVED = ("contact_time", "stiffness", "timestep", "damping_coefficient", "wall_damping_coefficient", "source",
            "youngs_modulus")      # LIGGGHTS' stiffness
#: Keys that change a measurement's sampling, not the contact (LAMMPS: the trajectory is
#: bitwise the same at any value, tests/test_lammps_bed.py; LIGGGHTS: its rest checks round
#: to a multiple of it, docs/lammps.md "Overlap"): listed apart, never as another contact.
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


def _pooled_series(tcs, ys, es) -> dict | None:
    """The series averaged over the amplitudes pair by pair (a pair is one bed at every
    amplitude, so its amplitudes are correlated and only a per-pair mean has an honest error):
    the stiffest contact's paired difference and the p = 1 extrapolation, over the pairs
    complete at every amplitude and contact time."""
    y, e = np.mean(np.stack(ys), axis=0), np.mean(np.stack(es), axis=0)   # NaN where any amplitude is
    ok = np.all(np.isfinite(y), axis=0) & np.isfinite(e)
    if ok.sum() < MIN_PAIRS:
        return None
    lin = paired_extrapolation(np.asarray(tcs), y, e)
    phi = float(e[ok].mean())
    return {"n": lin.n, "amplitudes": len(ys), "phi_reference": phi,
            "stiffest": lin.differences[-1], "stiffest_se": lin.differences_se[-1],
            "extrapolated": lin.difference, "extrapolated_se": lin.difference_se,
            "relative": lin.difference / phi, "relative_se": lin.difference_se / phi}


def contact_time_series(reference, stores, *, tail: int | None = None) -> list[dict]:
    """One series per engine among ``stores`` with at least two contact times.

    Returns ``[{"engine", "contact_times", "paths", "differing_settings", "tail_taps",
    "rows": [{"amplitude", "measure", "n", "phi_reference", "differences",
    "differences_se", "extrapolated", "extrapolated_se", "relative", "relative_se",
    "slope", "slope_se", "worst_residual_sigma", "line_fits", "stiffest", "models", "state",
    "replicas_to_resolve"}], "pending": [{"amplitude",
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
        stacks: dict = {meas: ([], []) for meas in MEASURES}    # per measure: y and e at every amplitude
        for a in amps:
            for meas in MEASURES:
                def aligned(r):
                    idx = {int(s): i for i, s in enumerate(r.seeds.tolist())}
                    vals = _phi_tails(r, a, meas, first, taps)
                    return np.array([vals[idx[s]] for s in seeds])
                e = aligned(ref)
                y = np.vstack([aligned(m[2]) for m in members])
                stacks[meas][0].append(y)
                stacks[meas][1].append(e)
                ok = np.all(np.isfinite(y), axis=0) & np.isfinite(e)
                if ok.sum() < MIN_PAIRS:                      # too few complete pairs yet
                    pending.append({"amplitude": a, "measure": meas,
                                    "complete": [int(np.isfinite(e).sum())]
                                    + [int(k) for k in np.isfinite(y).sum(axis=1)]})
                    continue
                fits = {q: paired_extrapolation(np.asarray(tcs) ** q, y, e) for q in EXPONENTS}
                rows.append(_row(a, meas, fits, float(e[ok].mean()), dropped=len(seeds) - int(ok.sum()),
                                 amplitudes=len(amps)))
        pooled = {meas: _pooled_series(tcs, *stacks[meas]) for meas in MEASURES if len(stacks[meas][0]) >= 2}
        out.append({"engine": engine, "contact_times": tcs, "paths": [str(m[1]) for m in members],
                    "pooled": {k: v for k, v in pooled.items() if v},
                    "reference": str(reference), "reference_engine": ref.engine,
                    "differing_settings": differing, "differing_diagnostics": diagnostics, "tail_taps": t, "paired_seeds": len(seeds),
                    "capped": [settling_counts(r) for r in [ref] + [m[2] for m in members]],
                    "rows": rows, "pending": pending, "verdicts": _verdicts(engine, ref.engine, rows, pending)})
    return out


def judge_difference(d: float, se: float, n: int, phi: float, t_b: float) -> dict:
    """One estimate of the paired difference judged: equivalent (|d| + t se <= 0.3 % phi),
    differs (|d| > t_B se, t_B Bonferroni over the amplitudes), beyond (|d| - t_B se > 0.3 % phi)."""
    t = float(stats.t.ppf(0.975, n - 1))
    tol = RESOLUTION * abs(phi)
    return {"difference": d, "se": se, "equivalent": bool(abs(d) + t * se <= tol),
            "differs": bool(abs(d) > t_b * se), "beyond": bool(abs(d) - t_b * se > tol),
            "sign": int(np.sign(d))}


def replicas_for_power(n: int, se: float, tol: float) -> int:
    """Replicas m at which the equivalence test |d| + t_(m-1) se_m <= tol passes a true
    difference of 0 with 80 % power, se_m = se sqrt(n / m): m = n ((t + z) se / tol)^2,
    iterated because t falls with m."""
    m = n
    for _ in range(6):
        t = float(stats.t.ppf(0.975, max(m, 2) - 1))
        m = max(2, math.ceil(n * ((t + _Z80) * se / tol) ** 2))
    return m


def _row(a, meas, fits: dict, phi_ref: float, *, dropped: int, amplitudes: int) -> dict:
    lin = fits[1.0]
    n = lin.n
    t = float(stats.t.ppf(0.975, n - 1))
    t_b = float(stats.t.ppf(1.0 - 0.025 / max(1, amplitudes), n - 1))
    stiff = judge_difference(lin.differences[-1], lin.differences_se[-1], n, phi_ref, t_b)
    models = {}
    for q, f in fits.items():
        admitted = f.line_fits is not False          # None (two points) or not rejected
        models[q] = dict(judge_difference(f.difference, f.difference_se, n, phi_ref, t_b),
                         worst_residual_sigma=f.worst_residual_sigma, admitted=admitted)
    admitted = [m for m in models.values() if m["admitted"]]
    every = [stiff] + admitted
    one_sign = all(m["sign"] == stiff["sign"] for m in admitted)
    if n < VERDICT_PAIRS:
        state = "provisional"
    elif stiff["equivalent"] or (admitted and all(m["equivalent"] for m in admitted)):
        state = "consistent"
    elif one_sign and all(m["beyond"] for m in every):
        state = "beyond"
    elif one_sign and all(m["differs"] for m in every):
        state = "differs"
    else:
        state = "unresolved"
    tol = RESOLUTION * abs(phi_ref)

    def replicas(se):       # the equivalence test's 80 % power at a true difference of 0
        return replicas_for_power(n, se, tol)
    routes = [replicas(stiff["se"])] + ([replicas(max(m["se"] for m in admitted))] if admitted else [])
    need = None if state in ("consistent", "beyond") else min(routes)
    return {"amplitude": a, "measure": meas, "n": n, "dropped": dropped, "phi_reference": phi_ref,
            "differences": list(lin.differences), "differences_se": list(lin.differences_se),
            "extrapolated": lin.difference, "extrapolated_se": lin.difference_se,
            "relative": lin.difference / phi_ref, "relative_se": lin.difference_se / phi_ref,
            "slope": lin.slope, "slope_se": lin.slope_se, "t_quantile": t, "t_bonferroni": t_b,
            "worst_residual_sigma": lin.worst_residual_sigma, "line_fits": models[1.0]["admitted"],
            "stiffest": stiff, "models": {f"{q:.4g}": m for q, m in models.items()},
            "state": state, "replicas_to_resolve": need}


def _pct(r, d, se=None):
    v = f"{100 * d / r['phi_reference']:+.2f}"
    return v if se is None else f"{v} ± {100 * se / r['phi_reference']:.2f}"


def _verdicts(engine, ref_engine, rows, pending_all=()):
    verdicts = []
    for meas in MEASURES:
        rs = [r for r in rows if r["measure"] == meas]
        if not rs:
            continue
        def at(state):
            return [r for r in rs if r["state"] == state]
        beyond, differs, unresolved, provisional = at("beyond"), at("differs"), at("unresolved"), at("provisional")
        pending = [p for p in pending_all if p["measure"] == meas]
        parts = []
        if beyond:
            parts.append("beyond 0.3 % at " + ", ".join(
                f"A = {r['amplitude']:g} (stiffest {_pct(r, r['stiffest']['difference'], r['stiffest']['se'])} %, "
                f"t_c -> 0 {_pct(r, r['extrapolated'], r['extrapolated_se'])} %)" for r in beyond))
        if differs:
            parts.append("a difference detected, its size against 0.3 % not told, at " + ", ".join(
                f"A = {r['amplitude']:g} (stiffest {_pct(r, r['stiffest']['difference'], r['stiffest']['se'])} %, "
                f"t_c -> 0 {_pct(r, r['extrapolated'], r['extrapolated_se'])} %; "
                f"~{r['replicas_to_resolve']} replicas would tell)" for r in differs))
        if unresolved:
            parts.append("neither shown equivalent within 0.3 % nor different at " + ", ".join(
                f"A = {r['amplitude']:g} (t_c -> 0 {_pct(r, r['extrapolated'], r['extrapolated_se'])} %; "
                f"~{r['replicas_to_resolve']} replicas for 80 % power if the true difference were 0)"
                for r in unresolved))
        if provisional:
            parts.append(f"fewer than {VERDICT_PAIRS} pairs (provisional, no verdict) at "
                         + ", ".join(f"A = {r['amplitude']:g} ({r['n']} pairs)" for r in provisional))
        if pending:
            parts.append(f"still pending (fewer than {MIN_PAIRS} pairs) at "
                         + ", ".join(f"A = {p['amplitude']:g}" for p in pending))
        status = ("fails" if beyond else
                  "cannot tell" if differs or unresolved or provisional or pending else "holds")
        verdicts.append({"claim": f"{engine} at its stiffest contact, or at t_c -> 0 under every admitted model, "
                                  f"is equivalent to {ref_engine} within 0.3 % ({_WORD[meas]})",
                         "status": status, "holds": None if status == "cannot tell" else status == "holds",
                         "detail": "; ".join(parts) or "equivalent at every amplitude"})
    return verdicts


def _capped_line(s) -> str | None:
    """'... edmd 0/120, t_c = 0.01 8/90, ...' (analysis.io.settling_counts of each store), or None."""
    cells = []
    for label, counts in zip([s["reference_engine"]] + [f"t_c = {tc:g}" for tc in s["contact_times"]],
                             s.get("capped", [])):
        if counts:
            k = sum(c["unsettled"] for c in counts.values())
            n = sum(c["measured"] for c in counts.values())
            cells.append(f"{label} {k}/{n}")
    return ("Measurements that reached the interval cap unsettled: " + ", ".join(cells)
            + f" ({s['reference_engine']} counts its prepared beds too, the DEM legs their taps only)."
            if cells else None)


def series_markdown(series: list[dict]) -> list[str]:
    """Markdown lines: per series a table of paired Δφ at each t_c and at t_c -> 0, and verdicts."""
    lines = []
    for s in series:
        tcs = s["contact_times"]
        lines += ["", f"## {s['engine']}: contact-time series against {s['reference_engine']} (t_c -> 0)", "",
                  f"Paired replicas: {s['paired_seeds']} seeds in every store; per replica the mean of φ over "
                  f"the last {s['tail_taps']} taps. Δφ = φ_{s['engine']} − φ_{s['reference_engine']} (paired "
                  "mean ± standard error). The t_c -> 0 values extrapolate Δφ = c + s t_c^p replica by "
                  "replica for p = 1, 5/3 and 1/2; a model whose curvature contrast the data reject "
                  "(residual beyond the Student t bound, in the 'curvature' column) is not admitted "
                  "(in brackets). **agrees**: the stiffest contact, or every admitted model, is equivalent "
                  "within 0.3 % of φ (|Δφ| + t se <= 0.3 %; t Student 97.5 %); **DIFFERS beyond 0.3 %**: "
                  "the stiffest and every admitted model lie beyond it with one sign (|Δφ| − t se > 0.3 %, "
                  "t Bonferroni-corrected over the amplitudes); **differs**: they all differ from zero "
                  "(|Δφ| > t se) but not shown beyond 0.3 %; replicas: for the equivalence test's 80 % power "
                  f"at a true difference of 0; fewer than {VERDICT_PAIRS} pairs: provisional. The errors are "
                  "statistical: what does not vanish as t_c -> 0 (the laws' low-speed ends, the settled "
                  "criteria, the timestep's share of e(u)) is in every estimate alike.", ""]
        if s["differing_settings"]:
            lines.append("Settings that differ along the series besides t_c: "
                         + "; ".join(f"{k} = {v}" for k, v in s["differing_settings"].items()) + ".")
            lines.append("")
        if s.get("differing_diagnostics"):
            lines.append("Measurement settings that differ (not the contact; docs/lammps.md, \"Overlap\"): "
                         + "; ".join(f"{k} = {v}" for k, v in s["differing_diagnostics"].items()) + ".")
            lines.append("")
        capped = _capped_line(s)
        if capped:
            lines += [capped, ""]
        head = ("| A | measure | pairs | " + " | ".join(f"Δφ at t_c = {tc:g}" for tc in tcs)
                + " | t_c -> 0, p = 1 | p = 5/3 | p = 1/2 | Δφ / φ, p = 1 | curvature, p = 1 | verdict |")
        lines += [head, "|" + "---|" * (9 + len(tcs))]
        for r in s["rows"]:
            cells = [format_value(d, e) for d, e in zip(r["differences"], r["differences_se"])]
            models = []
            for q in ("1", "1.667", "0.5"):
                m = r["models"][q]
                v = format_value(m["difference"], m["se"])
                models.append(v if m["admitted"] else f"[{v}]")
            line = ("—" if not math.isfinite(r["worst_residual_sigma"]) else
                    f"{r['worst_residual_sigma']:.2g} σ" + ("" if r["line_fits"] else " (rejected)"))
            verdict = {"consistent": "agrees", "beyond": "DIFFERS beyond 0.3 %", "provisional": "provisional",
                       "differs": f"differs; size not told (~{r['replicas_to_resolve']} replicas)",
                       "unresolved": f"cannot tell (~{r['replicas_to_resolve']} replicas)"}[r["state"]]
            lines.append(f"| {r['amplitude']:g} | {_WORD[r['measure']]} | {r['n']} | " + " | ".join(cells + models)
                         + f" | {format_value(100 * r['relative'], 100 * r['relative_se'])} % | {line} | {verdict} |")
        for p in s.get("pending", []):
            cells = ["—"] * (len(tcs) + 3)
            done = ", ".join(f"{n}" for n in p["complete"])
            lines.append(f"| {p['amplitude']:g} | {_WORD[p['measure']]} | < {MIN_PAIRS} | " + " | ".join(cells)
                         + f" | — | — | pending: complete replicas {done} "
                         f"({s['reference_engine']}, then t_c = " + ", ".join(f"{tc:g}" for tc in tcs) + ") |")
        lines.append("")
        for meas, p in (s.get("pooled") or {}).items():
            lines.append(f"* pooled over the {p['amplitudes']} amplitudes, pair by pair ({_WORD[meas]}, {p['n']} pairs): "
                         f"Δφ = {format_value(p['stiffest'], p['stiffest_se'])} at t_c = {tcs[-1]:g}, "
                         f"{format_value(p['extrapolated'], p['extrapolated_se'])} at t_c -> 0 (p = 1), "
                         f"{100 * p['relative']:+.2f} ± {100 * p['relative_se']:.2f} % of φ")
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
    from matplotlib.ticker import MaxNLocator

    rows = [r for r in s["rows"] if r["measure"] == measure]
    if not rows:
        return None
    fig, axes = plt.subplots(1, max(1, len(rows)), figsize=(3.4 * max(1, len(rows)), 3.6), squeeze=False)
    tcs = np.array(s["contact_times"])
    for ax, r in zip(axes[0], rows):
        ax.errorbar(tcs, r["differences"], yerr=r["differences_se"], marker="o", capsize=3, ls="none",
                    label=s["engine"])
        xs = np.linspace(0.0, tcs.max(), 20)
        ax.plot(xs, r["extrapolated"] + r["slope"] * xs, color="0.4", lw=1)
        ax.errorbar([0.0], [r["extrapolated"]], yerr=[r["extrapolated_se"]], marker="s", color="k", capsize=3,
                    label=r"$t_c \to 0$, $p = 1$")
        for q, mk, dx, lab in (("1.667", "^", 0.04, "5/3"), ("0.5", "v", -0.04, "1/2")):
            m = r["models"][q]
            ax.errorbar([dx * tcs.max()], [m["difference"]], yerr=[m["se"]], marker=mk, capsize=2, ls="none",
                        color="0.35" if m["admitted"] else "0.75", mfc="none",
                        label=rf"$p = {lab}$" + ("" if m["admitted"] else " (rejected)"))
        band = RESOLUTION * r["phi_reference"]
        ax.axhspan(-band, band, color="0.9", zorder=0, label="±0.3 % of φ")
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_title(f"A = {r['amplitude']:g}")
        ax.set_xlabel(r"contact time $t_c$ / $\sqrt{a/g}$")
        ax.set_ylabel(rf"paired $\Delta\phi$ ({_WORD[measure]}), dimensionless")
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 2))
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    return fig

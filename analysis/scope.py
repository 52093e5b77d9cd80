"""What a run is big enough to show: each of the paper's five results, judged from an analysis summary.

A small run (the demo: 24 replicas x 16 taps) produces every stage of the analysis, but not
every result means something at its size. :func:`run_scope` reads the summary that
``analysis.report.analyze`` returns and says, per figure, whether the run resolves what the
figure exists to show, and if not, what size would: from the run's own KS constant
(eps* sqrt(n / 2) at its level), the ergodicity test's stated needs, and the Edwards test's
count rule. The sizes are lower bounds for the test to have power, not guarantees of a
result; the reproduction study's minimum statistics (Fig. 1 ~500 replicas, Figs. 2-3 >= 2000
replicas, Fig. 4 ~1000 uncorrelated trajectory values, Fig. 5 5000-10000 replicas) are
the numbers a referee would ask for.
"""
from __future__ import annotations

import math

#: The KS resolution at which the histograms' evolution (Figs. 1-3) is resolved: the
#: paper's eps* with ~2000 replicas per amplitude is 0.05; 0.1 resolves its coarse features.
RESOLVED_EPS = 0.1
PAPER_EPS = 0.05
#: The resolution at which the equilibrium step I(A) shows the paper's slow relaxation (Figs.
#: 2-3 shown; claims 2 and 3b judged): 1.5 x the paper's eps*.
I_RESOLVED_EPS = 1.5 * PAPER_EPS
#: Fig. 5 needs this many bins of the overlap with min_count in both histograms (the Edwards test's rule).
EDWARDS_BINS = 4
#: Replicas per amplitude for the curvature of the log ratio to be detectable (method review).
EDWARDS_CURVATURE_REPLICAS = (5000, 10000)


def replicas_for_eps(eps_target: float, eps_now: float, n_now: int) -> int:
    """Replicas (per ensemble, n1 = n2) at which eps* falls to eps_target: eps* ~ c sqrt(2 / n)."""
    c = eps_now * math.sqrt(n_now / 2.0)
    return int(math.ceil(2.0 * (c / eps_target) ** 2))


def run_scope(summary: dict) -> list[dict]:
    """Per figure: {"figure", "shown" (bool), "finding", "to_show"} (to_show empty when shown)."""
    conv = summary.get("convergence", {})
    out = []
    if conv:
        eps = max(float(c["eps_star"]) for c in conv.values())
        n = min(int(c["n_replicas"]) for c in conv.values())
        never_moved = [a for a, c in conv.items() if c.get("I") == 0]
        fine = eps <= RESOLVED_EPS
        need, need_paper = replicas_for_eps(RESOLVED_EPS, eps, n), replicas_for_eps(PAPER_EPS, eps, n)
        if fine and not never_moved:
            f1 = f"the histograms change from rho_0 by more than eps* = {eps:.2g} ({n} replicas) before they converge"
        elif fine:
            f1 = (f"eps* = {eps:.2g} ({n} replicas), yet at A = {', '.join(never_moved)} the histograms never differ "
                  "from rho_0 by more: no narrowing to show there")
        else:
            f1 = (f"with {n} replicas the KS test resolves only distances above eps* = {eps:.2g}: "
                  + (f"I(A) = 0 at A = {', '.join(never_moved)} says the ensemble changed by less than that, "
                     "not that it converged at once" if never_moved else "the narrowing is seen only coarsely"))
        out.append({"figure": "Fig. 1 (histograms narrow from rho_0)", "shown": fine, "finding": f1,
                    "to_show": "" if fine else f"about {need} replicas per amplitude resolve a distance of "
                                                f"{RESOLVED_EPS:g} (the reproduction's ~500 for Fig. 1)"})
        i_err = [c for c in conv.values() if "I_se" in c and c.get("I_se") is not None]
        found = [c.get("I") for c in conv.values()]
        f2 = ((f"I(A) = " + ", ".join("none" if i is None else f"{i}" for i in found) + f" taps at eps* = {eps:.2g}"
               if any(i is not None for i in found) else f"no amplitude has an equilibrium step at eps* = {eps:.2g}")
              + (" (bootstrap errors in the table)" if i_err else ""))
        out.append({"figure": "Figs. 2-3 (KS distances, I(A) and <V>(A))", "shown": eps <= I_RESOLVED_EPS,
                    "finding": f2, "to_show": "" if eps <= I_RESOLVED_EPS else
                    f"the paper's eps* ~ {PAPER_EPS:g} needs about {need_paper} replicas per amplitude and "
                    ">= 250 taps, at >= 6 amplitudes"})
    erg = summary.get("ergodicity", {})
    if erg:
        for a, e in erg.items():
            outcome = e.get("outcome") or e.get("verdict", "")
            shown = not str(outcome).startswith(("inconclusive", "cannot tell"))
            needs = []
            if e.get("n_uncorrelated_needed"):
                needs.append(f"{e['n_uncorrelated_needed']} uncorrelated trajectory values"
                             + (f" (~{e['trajectory_taps_needed']} taps at this correlation)"
                                if e.get("trajectory_taps_needed") else ""))
            if e.get("n_ensemble_needed"):
                needs.append(f"{e['n_ensemble_needed']} replicas in the ensemble")
            out.append({"figure": f"Fig. 4 (ergodicity, A = {float(a):g})", "shown": shown,
                        "finding": f"{outcome} ({e.get('n_uncorrelated', '?')} uncorrelated values against "
                                   f"{e.get('n_ensemble', '?')} replicas)",
                        "to_show": "" if shown else ("; ".join(needs) or "more uncorrelated values and replicas")
                        + " (the reproduction asks ~1000 values per amplitude)"})
    rep = summary.get("replica_ergodicity", {})
    decided = {a: r for a, r in rep.items() if not str(r.get("verdict", "")).startswith("cannot tell")}
    for a, r in decided.items():
        out.append({"figure": f"Fig. 4 across replicas (A = {float(a):g})", "shown": True,
                    "finding": str(r["verdict"]).split(":")[0] + f" ({r['replicas']} replicas x {r['taps']} taps)",
                    "to_show": ""})
    if not erg and not decided:
        longest = max((r.get("taps", 0) for r in rep.values()), default=0)
        out.append({"figure": "Fig. 4 (ergodicity)", "shown": False,
                    "finding": "no long trajectory in the data"
                               + (f", and {longest} taps per replica after the burn-in are too few for the test "
                                  "across replicas" if rep else ""),
                    "to_show": "a trajectory per amplitude (`tapsuite trajectory`), ~1000 uncorrelated values; or "
                               "the ensemble's replicas tapped >= 40 autocorrelation times past I(A) "
                               "(analysis.replica_ergodicity)"})
    edw, skipped = summary.get("edwards", []), summary.get("edwards_skipped", [])
    min_count = int(summary.get("settings", {}).get("min_count", 20))
    if edw:
        out.append({"figure": "Fig. 5 (Edwards' overlapping histograms)", "shown": True,
                    "finding": f"{len(edw)} pair(s) tested", "to_show":
                    f"its curvature needs {EDWARDS_CURVATURE_REPLICAS[0]}-{EDWARDS_CURVATURE_REPLICAS[1]} "
                    "replicas per amplitude to be detectable"})
    else:
        n = min((int(c["n_replicas"]) for c in conv.values()), default=0)
        out.append({"figure": "Fig. 5 (Edwards' overlapping histograms)", "shown": False,
                    "finding": (f"not drawn: no pair has {EDWARDS_BINS} bins with >= {min_count} counts in both "
                                f"histograms of {n} replicas" if skipped else "fewer than two amplitudes"),
                    "to_show": f"at least {EDWARDS_BINS * min_count} replicas per amplitude even with complete overlap; "
                               f"{EDWARDS_CURVATURE_REPLICAS[0]}-{EDWARDS_CURVATURE_REPLICAS[1]} for its curvature"})
    return out


def scope_lines(scope: list[dict]) -> list[str]:
    """One line per figure, for a console or a text file."""
    lines = []
    for s in scope:
        lines.append(f"{s['figure']}: {'shown' if s['shown'] else 'too small to show'}: {s['finding']}"
                     + (f"; to show it: {s['to_show']}" if s["to_show"] and not s["shown"] else ""))
    return lines

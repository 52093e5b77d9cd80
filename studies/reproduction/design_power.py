"""Power of the replica-ergodicity test (claim 4) for candidate designs, by simulation:
``python studies/reproduction/design_power.py`` writes ``design_power.json`` and prints a table.

The study's N = 250 run is R replicas x T taps per amplitude, tested after a burn-in of T / 2
(``analysis.claims``: no equilibrium step can be found at this size) by
``analysis.replica_ergodicity``. For each design, on synthetic replicas with independent
taps (tau_int ~ 1 tap, as measured at N = 250: README, "Status") the script estimates

* for ergodic replicas (no spread): the chance that the spread's upper bound at 1 - 0.05 / 2
  (claim 4c's two amplitudes) falls below the 0.04 sd bar (``PAPER_GAP_BAR_SD``), i.e. that
  4c could read "holds", and the median bound;
* the 80 %-power detectable spread (the test's own ``detectable_fraction``, median);
* for replicas whose asymptotic means spread by 0.04 and 0.1 sd: the chance that the test
  rejects equal averages at 1 % (claim 4a's "nonergodic" evidence) at the bar itself and at a
  spread the paper's own test would see 28 % of the time (analysis.claims).

Nothing of the study's data is read: the designs are compared on cost (replicas x taps) and
power only, before any verdict of the run they size. Seeded: the same table every run.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from analysis.claims import PAPER_GAP_BAR_SD
from analysis.replica_ergodicity import replica_ergodicity, spread_bound

HERE = Path(__file__).resolve().parent
#: (replicas, taps per replica): the sized design, designs of half its cost, and larger ones
DESIGNS = [(80, 250), (40, 250), (24, 400), (16, 600), (8, 1200), (160, 500), (80, 1000)]
SIMULATIONS = 200
SEED = 20261218


def one_design(rng, replicas: int, taps: int, spread: float, sims: int = SIMULATIONS) -> dict:
    bounds, detect, reject = [], [], []
    for _ in range(sims):
        x = rng.normal(size=(replicas, taps)) + spread * rng.normal(size=(replicas, 1))
        r = replica_ergodicity(x, burn_in=taps // 2)
        if not math.isfinite(r.f_statistic):
            continue
        bounds.append(spread_bound(r.f_statistic, replicas, r.batches, r.within_fraction, 0.025))
        detect.append(r.detectable_fraction)
        reject.append(r.p_value < r.alpha)
    return {"bound_below_bar": float(np.mean(np.asarray(bounds) < PAPER_GAP_BAR_SD)),
            "median_bound": float(np.median(bounds)), "median_detectable": float(np.median(detect)),
            "rejects": float(np.mean(reject)), "simulations": len(bounds)}


def main() -> int:
    rng = np.random.default_rng(SEED)
    rows = []
    print("| replicas | taps | taps per amplitude | ergodic: P(bound < 0.04) | median bound (sd) | "
          "detectable (sd) | P(reject), spread 0.04 sd | P(reject), spread 0.1 sd |")
    print("|---|---|---|---|---|---|---|---|")
    for r, t in DESIGNS:
        row = {"replicas": r, "taps": t, "ergodic": one_design(rng, r, t, 0.0),
               "spread_0.04": one_design(rng, r, t, 0.04), "spread_0.1": one_design(rng, r, t, 0.1)}
        rows.append(row)
        e = row["ergodic"]
        print(f"| {r} | {t} | {r * t} | {e['bound_below_bar']:.2f} | {e['median_bound']:.3f} | "
              f"{e['median_detectable']:.3f} | {row['spread_0.04']['rejects']:.2f} | "
              f"{row['spread_0.1']['rejects']:.2f} |", flush=True)
    (HERE / "design_power.json").write_text(json.dumps(
        {"simulations": SIMULATIONS, "seed": SEED, "bar_sd": PAPER_GAP_BAR_SD, "tau_int_taps": 1.0,
         "burn_in": "taps // 2", "designs": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

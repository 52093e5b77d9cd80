"""Which N = 250 amplitude gives a bed the tap that a bed of N = 1000 gets at A?
``python studies/reproduction/amplitude_map.py`` writes ``amplitude_map.json`` and prints a table.

The reproduction maps the paper's amplitudes to its smaller bed (README, "Design"). Simple
arguments give different maps: the same flight height A^2 / 2 of the tapped layer per bed
depth H (or the same tap energy per sphere) gives A' = A sqrt(H_250 / H_1000) = 0.80 A; the
tapped layer's momentum shared by the bed gives 0.64 A for the same centre-of-mass flight and
0.51 A for the same flight relative to the depth. This probe measures the whole bed's
response to one tap at both N: on
``BEDS`` beds of each scene (``scenes/reproduction.toml`` and ``scenes/reproduction-1000.toml``,
their own preparation and rule, one warm-up tap at the scene's first amplitude), each
settled bed is copied, tapped once at A and followed every ``DT`` for ``2 A + 3`` time
units (past the tapped layer's ballistic flight 2 A): the largest rise of the bed's centre of
mass over its depth, max_t [z_cm(t) - z_cm(0)] / H, H = 2 <z>(0) (the bulk measure's depth).

The map that equalises this response is then read off: for each N = 1000 amplitude, the
N = 250 amplitude with the same response (linear interpolation in A' of the mean response;
its error from the two sides' standard errors, propagated through the local slope). A
response is one measure of "the same tap", not the only one (the fraction of spheres lifted,
the energy per sphere), so the factor it gives supports a map on this measure only.
Seeded (the scenes' seeds): the same table every run. ~10 CPU minutes.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from edmd.ensemble import prepare_scene_bed
from edmd.protocol import run_taps
from edmd.scene import Scene, replica_seed

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
BEDS = 4
DT = 0.05
AMPLITUDES = {250: (2.0, 2.3, 2.9, 3.6, 4.2, 4.8, 5.6, 6.4, 7.2), 1000: (4.5, 6.0, 8.0)}
SCENES = {250: "scenes/reproduction.toml", 1000: "scenes/reproduction-1000.toml"}


def response(sim, amplitude: float, layer: float) -> float:
    """max_t [z_cm(t) - z_cm(0)] / (2 z_cm(0)) over one tap of a copy of ``sim``."""
    bed = sim.copy()
    z0 = float(np.mean(bed.positions[:, 2]))
    bed.tap(amplitude, layer)
    rise = 0.0
    for _ in range(int(math.ceil((2 * amplitude + 3) / DT))):
        bed.advance(DT)
        rise = max(rise, float(np.mean(bed.positions[:, 2])) - z0)
    return rise / (2 * z0)


def measure(n: int) -> dict:
    scene = Scene.load(ROOT / SCENES[n])
    t = scene.tapping
    out = {a: [] for a in AMPLITUDES[n]}
    depth = []
    for b in range(BEDS):
        sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, b))
        run_taps(sim, float(t.amplitudes[0]), taps=1, interval=t.interval, layer_height=t.bottom_layer_height,
                 settling=scene.make_settling())
        depth.append(2 * float(np.mean(sim.positions[:, 2])))
        for a in AMPLITUDES[n]:
            out[a].append(response(sim, a, t.bottom_layer_height))
        print(f"N = {n}, bed {b}: depth {depth[-1]:.2f}, " + ", ".join(f"A {a:g}: {out[a][-1]:.4f}" for a in out),
              flush=True)
    return {"depth": depth, "response": {repr(a): v for a, v in out.items()}}


def matched(small: dict, target: float, target_se: float) -> tuple[float, float]:
    """The N = 250 amplitude whose mean response is ``target`` (linear interpolation), ± error."""
    amps = sorted(float(a) for a in small)
    mean = np.array([np.mean(small[repr(a)]) for a in amps])
    se = np.array([np.std(small[repr(a)], ddof=1) / math.sqrt(len(small[repr(a)])) for a in amps])
    i = int(np.searchsorted(mean, target))
    if i == 0 or i == len(amps):
        return math.nan, math.nan
    slope = (mean[i] - mean[i - 1]) / (amps[i] - amps[i - 1])
    a = amps[i - 1] + (target - mean[i - 1]) / slope
    w = (a - amps[i - 1]) / (amps[i] - amps[i - 1])
    err = math.sqrt(target_se ** 2 + ((1 - w) * se[i - 1]) ** 2 + (w * se[i]) ** 2) / abs(slope)
    return a, err


def main() -> int:
    res = {n: measure(n) for n in SCENES}
    rows = []
    print("| A (N = 1000) | response (N = 1000) | matched A' (N = 250) | A' / A |")
    print("|---|---|---|---|")
    for a in AMPLITUDES[1000]:
        v = res[1000]["response"][repr(a)]
        m, s = float(np.mean(v)), float(np.std(v, ddof=1) / math.sqrt(len(v)))
        ap, err = matched(res[250]["response"], m, s)
        rows.append({"amplitude": a, "response": m, "response_se": s, "matched": ap, "matched_se": err,
                     "factor": ap / a, "factor_se": err / a})
        print(f"| {a:g} | {m:.4f} ± {s:.4f} | {ap:.2f} ± {err:.2f} | {ap / a:.3f} ± {err / a:.3f} |", flush=True)
    depth = {n: (float(np.mean(r["depth"])), float(np.std(r["depth"], ddof=1) / math.sqrt(BEDS))) for n, r in res.items()}
    print(f"depths: N = 250 {depth[250][0]:.2f} ± {depth[250][1]:.2f}, N = 1000 {depth[1000][0]:.2f} ± {depth[1000][1]:.2f}; "
          f"the assumed map sqrt(H_250 / H_1000) = {math.sqrt(depth[250][0] / depth[1000][0]):.3f}")
    (HERE / "amplitude_map.json").write_text(json.dumps(
        {"beds": BEDS, "dt": DT, "measure": "max_t [z_cm(t) - z_cm(0)] / (2 z_cm(0))", "depth": depth,
         "raw": {str(n): r for n, r in res.items()}, "matched": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

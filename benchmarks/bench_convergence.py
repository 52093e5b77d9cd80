"""Benchmark: the convergence matrix for 300 taps x K = 25 x 50000 replicas (acceptance 5).

Prints one JSON object: wall time of ``Convergence(...).run()`` (sorting + all
D[rho_i, rho_i+k] + I(A) + invariant averages), the peak memory it allocated
(tracemalloc, in a second run) and the process's peak RSS, and the ratio against
a baseline computed in the same process: ``scipy.stats.ks_2samp`` pair by pair on
a random subset of the same pairs, scaled to all pairs. Never a timed test.

    python benchmarks/bench_convergence.py [--taps 300] [--replicas 50000] [--K 25] [--baseline-pairs 40]
"""

from __future__ import annotations

import argparse
import resource
import tracemalloc

from _common import add_json_argument, dump, header, ratio, timed, write_json

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from analysis.convergence import Convergence  # noqa: E402


def synthetic(taps: int, replicas: int, seed: int = 1) -> np.ndarray:
    """Relaxing ensemble: mean 1800 + 60 exp(-i/40), replicas AR(1) across taps (phi = 0.8)."""
    rng = np.random.default_rng(seed)
    v = np.empty((replicas, taps + 1))
    z = rng.normal(size=replicas)
    for i in range(taps + 1):
        if i:
            z = 0.8 * z + 0.6 * rng.normal(size=replicas)
        v[:, i] = 1800.0 + 60.0 * np.exp(-i / 40.0) + 8.0 * z
    return v


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--taps", type=int, default=300)
    ap.add_argument("--replicas", type=int, default=50000)
    ap.add_argument("--K", type=int, default=25)
    ap.add_argument("--baseline-pairs", type=int, default=40)
    ap.add_argument("--no-memory-run", action="store_true", help="skip the tracemalloc run")
    add_json_argument(ap, "convergence")
    a = ap.parse_args(argv)
    out = header("convergence_matrix")  # the load average at the start

    v = synthetic(a.taps, a.replicas)
    with timed() as t:
        res = Convergence(v, K=a.K).run().results
    elapsed = t.wall
    n_pairs = int(np.isfinite(res.D).sum())

    # baseline: scipy.stats.ks_2samp on a random subset of the same pairs, scaled
    rng = np.random.default_rng(0)
    ii = rng.integers(0, a.taps - a.K, a.baseline_pairs)
    kk = rng.integers(1, a.K + 1, a.baseline_pairs)
    with timed() as tb:
        ref = np.array([stats.ks_2samp(v[:, i], v[:, i + k]).statistic for i, k in zip(ii, kk)])
    base_per_pair = tb.wall / a.baseline_pairs
    max_err = float(np.abs(ref - res.D[ii, kk - 1]).max())

    peak_traced = None
    if not a.no_memory_run:
        tracemalloc.start()
        Convergence(v, K=a.K).run()
        peak_traced = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB

    cpus = out["cpus"]
    out.update({
        "taps": a.taps, "replicas": a.replicas, "K": a.K, "pairs": n_pairs,
        "seconds": round(elapsed, 3),
        "baseline": "scipy.stats.ks_2samp per pair, scaled from %d pairs" % a.baseline_pairs,
        "baseline_seconds_scaled": round(base_per_pair * n_pairs, 3),
        "speedup_vs_baseline": round(ratio(base_per_pair * n_pairs, elapsed), 2),
        "max_abs_diff_vs_baseline": max_err,
        "peak_traced_bytes_analysis": peak_traced,
        "peak_traced_MiB_analysis": None if peak_traced is None else round(peak_traced / 2**20, 1),
        "input_MiB": round(v.nbytes / 2**20, 1),
        "peak_rss_MiB_process": round(rss / 2**20, 1),
        "I": res.I,
        "numpy": np.__version__, "cpu_count": cpus,
    })
    print(dump(out, indent=2))
    write_json(out, a.json, indent=2)
    return out


if __name__ == "__main__":
    main()

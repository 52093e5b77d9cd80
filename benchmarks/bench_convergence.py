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
import json
import os
import platform
import resource
import sys
import time
import tracemalloc

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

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
    a = ap.parse_args(argv)

    v = synthetic(a.taps, a.replicas)
    t0 = time.perf_counter()
    res = Convergence(v, K=a.K).run().results
    elapsed = time.perf_counter() - t0
    n_pairs = int(np.isfinite(res.D).sum())

    # baseline: scipy.stats.ks_2samp on a random subset of the same pairs, scaled
    from scipy import stats

    rng = np.random.default_rng(0)
    ii = rng.integers(0, a.taps - a.K, a.baseline_pairs)
    kk = rng.integers(1, a.K + 1, a.baseline_pairs)
    tb = time.perf_counter()
    ref = np.array([stats.ks_2samp(v[:, i], v[:, i + k]).statistic for i, k in zip(ii, kk)])
    base_per_pair = (time.perf_counter() - tb) / a.baseline_pairs
    max_err = float(np.abs(ref - res.D[ii, kk - 1]).max())

    peak_traced = None
    if not a.no_memory_run:
        tracemalloc.start()
        Convergence(v, K=a.K).run()
        peak_traced = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB

    out = {
        "benchmark": "convergence_matrix",
        "taps": a.taps, "replicas": a.replicas, "K": a.K, "pairs": n_pairs,
        "seconds": round(elapsed, 3),
        "baseline": "scipy.stats.ks_2samp per pair, scaled from %d pairs" % a.baseline_pairs,
        "baseline_seconds_scaled": round(base_per_pair * n_pairs, 3),
        "speedup_vs_baseline": round(base_per_pair * n_pairs / elapsed, 2),
        "max_abs_diff_vs_baseline": max_err,
        "peak_traced_bytes_analysis": peak_traced,
        "peak_traced_MiB_analysis": None if peak_traced is None else round(peak_traced / 2**20, 1),
        "input_MiB": round(v.nbytes / 2**20, 1),
        "peak_rss_MiB_process": round(rss / 2**20, 1),
        "I": res.I,
        "python": platform.python_version(), "numpy": np.__version__, "cpu_count": os.cpu_count(),
    }
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()

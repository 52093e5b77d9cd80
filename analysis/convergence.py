"""Convergence of a sequence of ensemble volume histograms (paper Sec. II.C, Figs. 1-3).

Input: ``volumes[replica, tap]`` for one amplitude (tap 0 = prepared bed). The
histogram of tap i is rho_i = the replicas' volumes at tap i.

* D[i, k-1] = D[rho_i, rho_{i+k}] for every tap i and k = 1..K (NaN when i + k
  is past the last tap).
* The equilibrium step I(A) is the first i for which all K distances are below
  eps*(n_i, n_{i+k}) (the paper's criterion; only taps with all K partners are
  eligible, i.e. i <= T - K). If no tap qualifies the sequence never converges:
  ``I = None``, ``converged = False`` and ``reason`` says why.
* A test that cannot fail is not reported as passed: with eps* >= 1 (too few replicas:
  a KS distance never exceeds 1, so every distance would be "below" it) or fewer than K
  taps after tap 0, ``verdict = "cannot tell"`` (``converged = False``, ``I = None``,
  ``testable = False``); otherwise ``verdict`` is "converged" or "never converges".
* Invariant histogram: the histogram of **one** tap, the last one (T), by
  default. Its samples are the n independent replicas, so eps*(n, .) with
  n = replicas is the right critical value when it is compared with anything
  else (ergodicity, Edwards). Pooling taps i > I would multiply the sample count
  by the number of taps while the samples of one replica at successive taps are
  strongly correlated: the effective n would be far smaller than the nominal one
  and eps* would be understated, rejecting true null hypotheses. The last tap is
  the one furthest past I(A), so least affected by residual relaxation.
* <V> and <phi> use every tap past I(A): each replica's time average over taps
  I < i <= T, then the mean and the standard error over replicas — replicas are
  independent, so this error is honest whatever the correlation between taps.
* The error of I(A) (``Convergence(..., bootstrap=200)``, :func:`bootstrap_equilibrium_step`):
  I is a noisy first passage (in a stationary ensemble 3-10 % of taps fail the 25-lag
  criterion by chance), so it is bootstrapped over replicas: draw n replicas with
  replacement (whole rows: a replica's taps stay together), recompute I with the same
  eps*(n, n) on the resampled histograms, repeat B times (seeded numpy Generator, default
  seed :data:`BOOTSTRAP_SEED`: the same numbers on every run). Reported: the standard
  deviation of the B values (``I_se``), the percentile interval at ``level`` (95 %, the
  empirical quantiles of the B values: integers), B and how many resamples never met the
  criterion (the interval's upper end is then None when more than (1 - level)/2 of them
  did not: "beyond the last testable tap"). The interval is for an ensemble of this n:
  eps* shrinks with n, so a larger ensemble resolves later relaxation and has a later I.
  **It is conservative**: a resample's duplicated replicas make the KS distance between two
  histograms that are nearly the same larger than in an ensemble of n distinct replicas
  (the resample holds ~0.63 n of them), so chance failures of the criterion past I are more
  frequent in resamples, and the interval reaches further up than the sampling spread of I.
  Measured on synthetic ensembles with a known answer (tests/test_analysis_convergence.py,
  docs/analysis.md): a relaxation that ends abruptly at tap t0 gives I = t0 in 93-99 % of
  independent ensembles (sd of I 0.2-0.3 taps at n = 100-200, K = 5-10), a bootstrap sd of
  0.9-2.5 taps, and a 95 % interval that covers t0 in 60 of 60 seeds; a gradual relaxation
  (exponential, sd of I over ensembles 2.8 taps) gives a bootstrap sd of ~4 taps and covers
  the median I of independent ensembles in 57 of 60 seeds. :func:`equilibrium_steps_differ` compares two
  amplitudes' I through their bootstrap distributions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis.arrays import clean_ensemble
from analysis.ks import eps_star, ks_distances_sorted

__all__ = ["BOOTSTRAP_SEED", "Convergence", "ConvergenceResults", "EquilibriumStepBootstrap",
           "InvariantEnsemble", "binned_distances", "bootstrap_equilibrium_step", "clean_ensemble",
           "equilibrium_steps_differ", "first_passage", "histogram_series", "mean_se", "replica_means"]

#: Default seed of the replica bootstrap of I(A): the same error bars on every run.
BOOTSTRAP_SEED = 20120601
#: Work (resamples x 2 replicas x (I + K)) above which Convergence skips its bootstrap with a
#: note unless ``bootstrap_budget=None``: ~10 min of one core at the measured 0.5-1.3e-7 s per
#: unit (the paper's 50000 replicas, I ~ 100, K = 25, 200 resamples: 2.5e9, ~4 min).
BOOTSTRAP_BUDGET = 6e9


def replica_means(v: np.ndarray, first_tap: int, done: np.ndarray | None = None) -> np.ndarray:
    """Per replica (row of ``v[replica, tap]``), the mean over taps ``first_tap``..end: the
    tail mean every <V> and <phi> of the suite starts from. NaN for a row not ``done`` or with a
    missing (non-finite) tap in the tail."""
    v = np.asarray(v, dtype=np.float64)
    ok = np.all(np.isfinite(v[:, first_tap:]), axis=1)
    if done is not None:
        ok &= np.asarray(done, dtype=bool)
    if ok.all():
        return v[:, first_tap:].mean(axis=1)
    out = np.full(v.shape[0], np.nan)
    out[ok] = v[ok, first_tap:].mean(axis=1)
    return out


def mean_se(x: np.ndarray) -> tuple[float, float, int]:
    """(mean, standard error, n) over the finite entries of ``x`` (independent replicas'
    tail means); the error is NaN for n < 2, both NaN for n = 0."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return float("nan"), float("nan"), 0
    se = float(x.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return float(x.mean()), se, n


def histogram_series(volumes, taps, *, bins=60, range=None):
    """Densities of rho_i on common bins for the given taps: (edges, densities [len(taps), bins])."""
    v = np.asarray(volumes, dtype=np.float64)
    taps = list(taps)
    data = v[:, taps]
    edges = np.histogram_bin_edges(data, bins=bins, range=range)
    dens = np.stack([np.histogram(data[:, c], bins=edges, density=True)[0] for c in np.arange(len(taps))])
    return edges, dens


def binned_distances(volumes, pairs, bins) -> np.ndarray:
    """KS distances between binned histograms of taps (common edges over all taps)."""
    edges = np.histogram_bin_edges(volumes, bins=bins)
    cdf = np.empty((volumes.shape[1], edges.size - 1))
    for i in range(volumes.shape[1]):
        c = np.histogram(volumes[:, i], bins=edges)[0]
        cdf[i] = np.cumsum(c) / c.sum()
    return np.abs(cdf[pairs[:, 0]] - cdf[pairs[:, 1]]).max(axis=1)


def first_passage(volumes, K: int, eps: float, weights=None) -> np.ndarray:
    """I for each row of ``weights``: the first tap i <= T - K with D < eps for all k = 1..K.

    ``volumes`` [n, taps+1] (finite), ``weights`` [B, n] integer counts per replica (a
    resample: replica r taken weights[b, r] times; default one row of ones, the ensemble
    itself). D is the exact raw-sample KS distance between the weighted histograms of
    taps i and i + k (ties included: CDFs compared after the last of equal values).
    Returns int64 [B], -1 where no tap qualifies. Taps are examined in order and a row
    stops at its first passage: the work is ~ B x 2n x (mean I + a few K) element operations.
    """
    v = np.asarray(volumes, dtype=np.float64)
    n, ntap = v.shape
    T = ntap - 1
    W = np.ones((1, n), dtype=np.int32) if weights is None else np.asarray(weights, dtype=np.int32)
    if W.ndim != 2 or W.shape[1] != n:
        raise ValueError(f"weights must be [resamples, {n}], got shape {W.shape}")
    totals = W.sum(axis=1)
    if (totals <= 0).any():
        raise ValueError("every resample needs at least one replica")
    out = np.full(W.shape[0], -1, dtype=np.int64)
    alive = np.arange(W.shape[0])
    signed = np.concatenate([W, -W], axis=1)  # [B, 2n]: +count at tap i, -count at tap i + k
    chunk = max(1, (1 << 23) // (2 * n))  # resamples per block: ~32 MB of int32 temporaries
    # D < eps  <=>  max |count difference| < eps * total (strictly: a D on the lattice of
    # count / total equal to eps, as with c_method="exact", is not below it)
    limit = eps * totals * (1.0 - 1e-12)
    for i in range(T - K + 1):
        if alive.size == 0:
            break
        ok = np.ones(alive.size, dtype=bool)
        for k in range(1, K + 1):
            pooled = np.concatenate([v[:, i], v[:, i + k]])
            order = np.argsort(pooled, kind="stable")
            sv = pooled[order]
            ends = np.flatnonzero(np.append(sv[1:] != sv[:-1], True))  # last of equal values
            idx = np.flatnonzero(ok)
            for c0 in range(0, idx.size, chunk):
                rows = alive[idx[c0:c0 + chunk]]
                diff = np.cumsum(signed[np.ix_(rows, order)], axis=1, dtype=np.int32)
                ok[idx[c0:c0 + chunk]] = np.abs(diff[:, ends]).max(axis=1) < limit[rows]
            if not ok.any():
                break
        out[alive[ok]] = i
        alive = alive[~ok]
    return out


@dataclass
class EquilibriumStepBootstrap:
    """The replica bootstrap of I(A) (see the module docstring for the method)."""

    I: int | None                 # the ensemble's own first passage
    draws: np.ndarray = field(repr=False)   # I of each resample, -1 where none
    resamples: int = 0
    never: int = 0                # resamples in which no tap met the criterion
    se: float | None = None       # standard deviation of the draws that converged
    interval: tuple = (None, None)  # percentile interval (upper None: beyond the last testable tap)
    level: float = 0.95
    seed: int | None = BOOTSTRAP_SEED
    method: str = ""

    def summary(self) -> dict:
        return {"I": self.I, "I_se": self.se, "I_interval": list(self.interval),
                "I_interval_level": self.level, "I_resamples": self.resamples,
                "I_resamples_never_converged": self.never, "I_bootstrap_seed": self.seed,
                "I_error_method": self.method}


def _quantiles(x: np.ndarray, level: float) -> tuple:
    """Percentile interval of integer draws (inf = never), as data values (inverted CDF)."""
    q = np.quantile(x, [(1.0 - level) / 2.0, (1.0 + level) / 2.0], method="inverted_cdf")
    return tuple(None if not np.isfinite(e) else int(e) for e in q)


def bootstrap_equilibrium_step(volumes, *, K: int = 25, alpha: float = 0.01, c_method: str = "paper",
                               resamples: int = 200, level: float = 0.95, seed: int | None = BOOTSTRAP_SEED,
                               amplitude=None) -> EquilibriumStepBootstrap:
    """Bootstrap of I over replicas: ``resamples`` draws of n replicas with replacement.

    ``volumes`` [replica, tap] as for :class:`Convergence` (all-NaN rows dropped). Each
    resample's I uses the same eps*(n, n) as the ensemble's (n = replicas); ``seed`` seeds
    a numpy Generator (resample b is drawn b-th from it, so the first B of a larger run are
    the same B). See the module docstring for what the interval means and its calibration.
    """
    v, _ = clean_ensemble(volumes, amplitude=amplitude)
    n = v.shape[0]
    resamples = int(resamples)
    if resamples < 1:
        raise ValueError(f"resamples must be >= 1, got {resamples}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    eps = float(eps_star(n, n, alpha, c_method))
    own = int(first_passage(v, K, eps)[0])
    rng = np.random.default_rng(seed)
    W = np.empty((resamples, n), dtype=np.int32)
    for b in range(resamples):
        W[b] = np.bincount(rng.integers(0, n, n), minlength=n)
    draws = first_passage(v, K, eps, W)
    done = draws >= 0
    x = np.where(done, draws, np.inf).astype(np.float64)
    se = float(draws[done].std(ddof=1)) if done.sum() >= 2 else None
    method = (f"bootstrap over replicas: {resamples} resamples of the {n} replicas with replacement "
              f"(seed {seed}), I recomputed with the same eps*(n, n) = {eps:.4g}; I_se = sd of the "
              f"resamples' I, I_interval = their {100 * level:g} % percentile interval (conservative: "
              f"duplicated replicas make chance failures past I more frequent)")
    return EquilibriumStepBootstrap(I=own if own >= 0 else None, draws=draws, resamples=resamples,
                                    never=int((~done).sum()), se=se, interval=_quantiles(x, level),
                                    level=float(level), seed=seed, method=method)


def equilibrium_steps_differ(a, b, *, level: float = 0.95, labels=("A1", "A2")) -> dict:
    """Does I differ between two amplitudes beyond the errors?

    ``a``, ``b``: :class:`ConvergenceResults` run with ``bootstrap`` > 0 (or
    :class:`EquilibriumStepBootstrap`). The two ensembles are independent, so the
    distribution of I_a - I_b is that of every pair (draw of a, draw of b); the verdict
    is "differ" when its percentile interval at ``level`` excludes 0. A resample that
    never converges counts as I = +inf (so a pair of them is a difference of 0: undecided).
    Returns differ (bool, or None when either I is undefined), difference, interval,
    level, resamples and a sentence.
    """
    boots, missing = [], []
    for r, lab in zip((a, b), labels):
        bs = r if isinstance(r, EquilibriumStepBootstrap) else getattr(r, "bootstrap", None)
        if bs is None and getattr(r, "I", 0) is None:  # never converged (or cannot tell): no I at all
            missing.append(lab)
        elif bs is None:
            raise ValueError(f"{lab}: no bootstrap of I (run Convergence with bootstrap=200)")
        elif bs.I is None:
            missing.append(lab)
        boots.append(bs)
    if missing:
        return {"differ": None, "difference": None, "interval": [None, None], "level": level,
                "resamples": [0 if bs is None else bs.resamples for bs in boots],
                "statement": f"cannot compare I: no equilibrium step at {', '.join(missing)}"}
    ba, bb = boots
    la, lb = labels
    xa = np.where(ba.draws >= 0, ba.draws, np.inf).astype(np.float64)
    xb = np.where(bb.draws >= 0, bb.draws, np.inf).astype(np.float64)
    with np.errstate(invalid="ignore"):
        d = (xa[:, None] - xb[None, :]).ravel()
    d[np.isnan(d)] = 0.0  # both never converged: no information on the difference
    lo, hi = np.quantile(d, [(1.0 - level) / 2.0, (1.0 + level) / 2.0], method="inverted_cdf")
    differ = bool(lo > 0 or hi < 0)
    diff = ba.I - bb.I
    fmt = lambda e: ("-inf" if e < 0 else "+inf") if not np.isfinite(e) else f"{int(e)}"  # noqa: E731
    statement = (f"I({la}) - I({lb}) = {diff}, {100 * level:g} % bootstrap interval [{fmt(lo)}, {fmt(hi)}]: "
                 + ("I differs beyond the errors" if differ else "no difference beyond the errors"))
    return {"differ": differ, "difference": diff,
            "interval": [None if not np.isfinite(lo) else int(lo), None if not np.isfinite(hi) else int(hi)],
            "level": level, "resamples": [ba.resamples, bb.resamples], "statement": statement}


@dataclass
class InvariantEnsemble:
    """The invariant ensemble beyond I(A)."""

    tap: int                 # the tap whose histogram is the invariant histogram
    samples: np.ndarray      # its n volumes (one per replica)
    n: int
    mean_volume: float       # <V>: replica time averages over taps (first_tap..T], then mean
    mean_volume_se: float    # standard error over replicas
    first_tap: int           # first tap included in the averages (I + 1, or the last tap)
    mean_phi: float | None = None
    mean_phi_se: float | None = None
    tap_mean: float = float("nan")   # mean of the single invariant tap, for reference
    tap_std: float = float("nan")


@dataclass
class ConvergenceResults:
    D: np.ndarray                 # [taps+1, K]: D[rho_i, rho_{i+k}] at [i, k-1], NaN past the end
    eps_star: np.ndarray          # [taps+1, K] critical values for the same pairs
    K: int
    alpha: float
    c_method: str
    n_replicas: int
    n_dropped: int
    taps: int                     # T (last tap index)
    I: int | None                 # equilibrium step, None if never converges
    converged: bool
    reason: str
    first_k1_below: int | None    # first i with D[rho_i, rho_{i+1}] < eps* (the weaker criterion)
    invariant: InvariantEnsemble
    verdict: str = ""                    # "converged" | "never converges" | "cannot tell"
    testable: bool = True                # False: the criterion cannot fail with these data
    later_fraction: float | None = None  # fraction of eligible taps i >= I that also meet the criterion
    mean_volume_by_tap: np.ndarray = field(repr=False, default=None)   # ensemble mean per tap
    mean_volume_se_by_tap: np.ndarray = field(repr=False, default=None)
    bootstrap: EquilibriumStepBootstrap | None = field(repr=False, default=None)  # the error of I
    bootstrap_note: str = ""             # why there is none, when asked for and not computed

    @property
    def I_se(self) -> float | None:
        return None if self.bootstrap is None else self.bootstrap.se

    @property
    def I_interval(self) -> tuple:
        return (None, None) if self.bootstrap is None else self.bootstrap.interval

    def summary(self) -> dict:
        inv = self.invariant
        if self.bootstrap is not None:
            err = {k: v for k, v in self.bootstrap.summary().items() if k != "I"}
        else:
            err = {"I_se": None, "I_interval": [None, None], "I_resamples": 0,
                   "I_error_method": self.bootstrap_note or "not computed (Convergence(bootstrap=0))"}
        return {**self._summary(inv), **err}

    def _summary(self, inv) -> dict:
        return {
            "I": self.I, "converged": self.converged, "verdict": self.verdict,
            "testable": self.testable, "reason": self.reason,
            "K": self.K, "alpha": self.alpha, "eps_star": float(np.nanmax(self.eps_star)),
            "n_replicas": self.n_replicas, "n_dropped_replicas": self.n_dropped,
            "taps": self.taps, "first_k1_below": self.first_k1_below,
            "fraction_of_later_taps_meeting_criterion": self.later_fraction,
            "invariant_tap": inv.tap, "averages_from_tap": inv.first_tap,
            "mean_volume": inv.mean_volume, "mean_volume_se": inv.mean_volume_se,
            "mean_phi": inv.mean_phi, "mean_phi_se": inv.mean_phi_se,
        }


class Convergence:
    """KS convergence analysis of one amplitude's ensemble.

    Parameters
    ----------
    volumes : array [replicas, taps+1]; all-NaN rows (incomplete replicas) are
        dropped and counted, any other NaN is an error.
    K : number of lags k = 1..K (paper: 25).
    alpha, c_method : level and c(alpha) determination for eps* (see analysis.ks).
    n_particles : if given, <phi> = N pi/6 <1/V> is reported.
    invariant_tap : "last" (default) or an explicit tap index > I for the invariant histogram.
    amplitude : label used in error messages.
    bins : None (default) for the exact raw-sample distance; an int or an array of
        edges for the distance between binned histograms on common bins over all
        taps (analysis.ks.ks_distance_binned: CDFs compared at bin edges only).
    bootstrap : resamples of the replica bootstrap of I (0, the default: none; the report
        uses 200). Computed when the ensemble converged and the distances are raw-sample
        ones; results.bootstrap, I_se, I_interval (see :func:`bootstrap_equilibrium_step`).
    seed, level : the bootstrap's seed (default :data:`BOOTSTRAP_SEED`) and interval level.
    bootstrap_budget : largest work (resamples x 2 replicas x (I + K)) the bootstrap may take
        (default :data:`BOOTSTRAP_BUDGET`, ~10 min); beyond it the bootstrap is skipped with
        a note (``bootstrap_note``); None: no limit.
    """

    def __init__(self, volumes, *, K: int = 25, alpha: float = 0.01, c_method: str = "paper",
                 n_particles: int | None = None, invariant_tap="last", amplitude=None,
                 bins=None, grid_size: int = 16384, bootstrap: int = 0, seed: int | None = BOOTSTRAP_SEED,
                 level: float = 0.95, bootstrap_budget: float | None = BOOTSTRAP_BUDGET):
        self.volumes = volumes
        self.K = int(K)
        if self.K < 1:
            raise ValueError(f"K must be >= 1, got {K}")
        self.alpha = float(alpha)
        self.c_method = c_method
        self.n_particles = n_particles
        self.invariant_tap = invariant_tap
        self.amplitude = amplitude
        self.bins = bins
        self.grid_size = grid_size
        self.bootstrap = int(bootstrap)
        if self.bootstrap < 0:
            raise ValueError(f"bootstrap must be >= 0 resamples, got {bootstrap}")
        self.seed = seed
        self.level = float(level)
        self.bootstrap_budget = bootstrap_budget
        self.results: ConvergenceResults | None = None

    def run(self) -> "Convergence":
        v, dropped = clean_ensemble(self.volumes, amplitude=self.amplitude)
        n_rep, ntap = v.shape
        T = ntap - 1
        K = self.K
        pairs = [(i, i + k) for i in range(ntap) for k in range(1, K + 1) if i + k <= T]
        D = np.full((ntap, K), np.nan)
        E = np.full((ntap, K), np.nan)
        if pairs:
            pairs = np.array(pairs)
            if self.bins is None:
                samples = [np.sort(v[:, i]) for i in range(ntap)]
                d = ks_distances_sorted(samples, pairs, grid_size=self.grid_size)
                del samples
            else:
                d = binned_distances(v, pairs, self.bins)
            D[pairs[:, 0], pairs[:, 1] - pairs[:, 0] - 1] = d
            E[pairs[:, 0], pairs[:, 1] - pairs[:, 0] - 1] = eps_star(n_rep, n_rep, self.alpha, self.c_method)
        below = D < E  # False where NaN
        eligible = np.arange(ntap) <= T - K
        ok = below.all(axis=1) & eligible
        k1 = np.flatnonzero(below[:, 0])
        first_k1 = int(k1[0]) if k1.size else None
        eps0 = float(eps_star(n_rep, n_rep, self.alpha, self.c_method))
        testable = True
        if T < K:
            testable = False
            I, reason = None, (f"cannot tell: only {T} taps, and the criterion needs at least K={K} "
                               f"taps after the equilibrium step (lower -K or run more taps)")
        elif eps0 >= 1.0:
            testable = False
            I, reason = None, (f"cannot tell: with n = {n_rep} replica(s) eps* = {eps0:.3g} >= 1, so no "
                               f"KS distance (at most 1) can exceed it and the test cannot fail "
                               f"(run more replicas)")
        elif ok.any():
            I = int(np.flatnonzero(ok)[0])
            reason = (f"first tap i with D[rho_i, rho_i+k] < eps* for all k = 1..{K} "
                      f"(eps* = {E[0, 0]:.4g}, n = {n_rep})")
        else:
            worst = np.nanmin(np.where(eligible[:, None], D - E, np.nan).max(axis=1)[eligible])
            I, reason = None, (
                f"never converges: no tap i <= {T - K} has all {K} distances below eps* = "
                f"{E[0, 0]:.4g}; the closest tap exceeds it by {worst:.3g}")
        converged = I is not None
        verdict = "converged" if converged else "never converges" if testable else "cannot tell"
        inv_tap = T if self.invariant_tap == "last" else int(self.invariant_tap)
        if not 0 <= inv_tap <= T:
            raise ValueError(f"invariant_tap {inv_tap} out of range [0, {T}]")
        if converged and inv_tap <= I:
            raise ValueError(f"invariant_tap {inv_tap} must be past the equilibrium step I = {I}")
        first = (I + 1) if converged else T
        mean_v, se, _ = mean_se(replica_means(v, first))
        inv = InvariantEnsemble(
            tap=inv_tap, samples=v[:, inv_tap].copy(), n=n_rep,
            mean_volume=mean_v, mean_volume_se=se, first_tap=first,
            tap_mean=float(v[:, inv_tap].mean()), tap_std=float(v[:, inv_tap].std(ddof=1)) if n_rep > 1 else float("nan"),
        )
        if self.n_particles:
            inv.mean_phi, inv.mean_phi_se, _ = mean_se(replica_means(self.n_particles * np.pi / 6.0 / v, first))
        self.results = ConvergenceResults(
            D=D, eps_star=E, K=K, alpha=self.alpha, c_method=self.c_method, n_replicas=n_rep,
            n_dropped=dropped, taps=T, I=I, converged=converged, reason=reason,
            first_k1_below=first_k1, invariant=inv, verdict=verdict, testable=testable,
            later_fraction=float(ok[I:T - K + 1].mean()) if converged else None,
            mean_volume_by_tap=v.mean(axis=0),
            mean_volume_se_by_tap=v.std(axis=0, ddof=1) / np.sqrt(n_rep) if n_rep > 1 else np.full(ntap, np.nan),
        )
        if self.bootstrap:
            self._bootstrap(v, I, n_rep)
        return self

    def _bootstrap(self, v, I, n_rep) -> None:
        res = self.results
        work = float(self.bootstrap) * 2 * n_rep * ((I or 0) + self.K)
        if not res.converged:
            res.bootstrap_note = f"not computed: {res.verdict} (no equilibrium step to put an error on)"
        elif self.bins is not None:
            res.bootstrap_note = "not computed: the bootstrap uses raw-sample distances (bins=None)"
        elif self.bootstrap_budget is not None and work > self.bootstrap_budget:
            res.bootstrap_note = (f"not computed: {self.bootstrap} resamples x 2 x {n_rep} replicas x "
                                  f"(I + K = {I + self.K}) ~ {work:.2g} units of work (~1e-7 s each), "
                                  f"over the budget {self.bootstrap_budget:.2g} (bootstrap_budget=None "
                                  f"runs it)")
        else:
            res.bootstrap = bootstrap_equilibrium_step(
                v, K=self.K, alpha=self.alpha, c_method=self.c_method, resamples=self.bootstrap,
                level=self.level, seed=self.seed, amplitude=self.amplitude)

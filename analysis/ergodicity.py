"""Ergodicity test: a long single trajectory against the invariant ensemble (Sec. III.A, Fig. 4).

Steps, each a plain function:

1. :func:`autocorrelation` — normalised autocorrelation of the volume series by FFT.
2. :func:`integrated_time` — integrated autocorrelation time
   tau_int = 1 + 2 sum_{t=1}^{M} rho(t) with Sokal's automatic window: the
   smallest M with M >= c tau_int(M) (c = 5).
3. :func:`uncorrelated_subsample` — every s-th value, s = ceil(2 tau_int) taps apart
   (the spacing at which a series carries one independent sample; Sokal 1997).
4. D^A(n) = D[first n of the subsample, invariant ensemble histogram] for a
   geometric ladder of n, against eps*(n, n_ens) (paper Eq. 2).

Saturation and verdict (criteria stated in ``ErgodicityResults.criterion``):

* **saturated** when the log-log slope of D^A(n) over the upper half of the
  ladder is above -1/4 (halfway between the ergodic -1/2, D ~ n^-1/2, and a
  plateau's 0) *and* D^A(n) > eps*(n) on every rung of that upper half;
* the **saturation value** D_sat is the mean of D^A(n) over that upper half;
* the **ergodicity gap** is D_sat - eps*(n_max, n_ens) at the largest n of the
  ladder (paper: "the difference between the saturation value of D^A(n) and the
  curve eps*(n) at a fixed n"); it is reported for every amplitude and is
  positive for a nonergodic trajectory;
* the test's **power**: ``detectable_distance`` is the smallest true KS distance
  between the trajectory's distribution and the ensemble's that D^A(n_max) exceeds
  eps*(n_max) with probability >= 80 % (:func:`analysis.ks.detectable_distance`:
  Massey's bound, valid for any pair of distributions, with n = n_max uncorrelated
  trajectory values and the n_ens replicas); ``detectable_gap`` is the same in the units
  of the gap, detectable_distance - eps*(n_max) (a trajectory at that distance has a gap
  of about that much): gaps at least this large would have been seen;
* verdict (``outcome`` is its first words):

  - **nonergodic** if D^A(n) > eps*(n) on each of the top ``reject_rungs`` (3)
    rungs: ergodicity is rejected at level alpha repeatedly, not by one chance excess;
  - **consistent with ergodic (could detect gaps >= X)** if D^A(n_max) <= eps*(n_max)
    and the test had the power to see a gross violation: detectable_distance <=
    ``MAX_DETECTABLE`` = 2 Phi(1/2) - 1 = 0.383, the KS distance between a normal and the
    same normal offset by one standard deviation (a trajectory stuck one ensemble sd from
    the ensemble's mean is grossly nonergodic; a test that would miss it more than 20 % of
    the time cannot vouch for ergodicity). With the paper's c this needs
    (1.63 + 0.42) sqrt(1/n + 1/n_ens) <= 0.383: n >= 29 with an endless ensemble, n >= 52
    with 64 replicas, and never with fewer than 29 replicas;
  - **inconclusive: too few independent samples (...)** below that floor, and whenever
    the test cannot fail at all: fewer than ``MIN_UNCORRELATED`` (10, the ladder's lowest
    rung) uncorrelated values (the autocorrelation time itself is then unreliable), or
    eps*(n_max, n_ens) >= 1 (a KS distance never exceeds 1). The text says how many
    uncorrelated values (and taps) would do, or that the ensemble is too small;
  - **inconclusive: D^A(n_max) > eps* but not on each of the top 3 rungs** otherwise.

  A 3-tap trajectory is never "consistent with ergodic".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from analysis.arrays import check_series
from analysis.ks import POWER, detectable_distance, eps_star, ks_distance_sorted, shift_of_distance, sorted_samples

#: Fewest uncorrelated trajectory samples the verdict is given for (the ladder's lowest rung).
MIN_UNCORRELATED = 10
#: Largest detectable KS distance (at :data:`analysis.ks.POWER`) with which the test may say
#: "consistent with ergodic": 2 Phi(1/2) - 1, the distance of a one-sd offset of a normal.
MAX_DETECTABLE = float(2.0 * stats.norm.cdf(0.5) - 1.0)

__all__ = [
    "MAX_DETECTABLE",
    "MIN_UNCORRELATED",
    "smallest_sufficient_n",
    "autocorrelation",
    "integrated_time",
    "uncorrelated_subsample",
    "n_ladder",
    "Ergodicity",
    "ErgodicityResults",
    "check_series",
]


def autocorrelation(x) -> np.ndarray:
    """Normalised autocorrelation rho(t), t = 0..N-1 (FFT, zero padded; rho(0) = 1)."""
    a = check_series(x)
    a = a - a.mean()
    n = a.size
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(a, size)
    acov = np.fft.irfft(f * np.conj(f), size)[:n]
    if acov[0] <= 0:
        raise ValueError("trajectory is constant: its autocorrelation is undefined")
    return acov / acov[0]


def integrated_time(rho, c: float = 5.0) -> tuple[float, int]:
    """(tau_int, window M) with Sokal's automatic windowing (smallest M >= c tau(M))."""
    rho = np.asarray(rho, dtype=np.float64)
    taus = 2.0 * np.cumsum(rho) - 1.0  # tau(M) = 1 + 2 sum_{1..M} rho
    m = np.arange(rho.size)
    ok = m >= c * taus
    M = int(np.argmax(ok)) if ok.any() else rho.size - 1
    return float(max(taus[M], 1.0)), M


def uncorrelated_subsample(x, tau_int: float) -> tuple[np.ndarray, int]:
    """(every s-th value, s) with s = ceil(2 tau_int)."""
    s = max(1, int(math.ceil(2.0 * tau_int)))
    return np.asarray(x)[::s], s


def n_ladder(n_max: int, n_min: int = 10, points: int = 14) -> np.ndarray:
    """Geometric ladder of distinct integers from n_min to n_max (inclusive)."""
    if n_max < 1:
        raise ValueError("the subsample is empty")
    n_min = min(n_min, n_max)
    lad = np.unique(np.round(np.geomspace(n_min, n_max, points)).astype(np.int64))
    return lad


_ENDLESS = 10 ** 12  # "an endless sample" in :func:`smallest_sufficient_n`


def smallest_sufficient_n(n_other, *, alpha: float = 0.01, c_method: str = "paper", power: float = POWER,
                          limit: float = MAX_DETECTABLE) -> int | None:
    """Fewest samples n with detectable_distance(n, n_other) <= limit (None if none up to 1e12).

    ``n_other`` is the other sample's size (``None``: endless). Bisection on n; the
    detectable distance falls with n (exactly for the c(alpha) formulas, up to lattice
    steps for ``c_method="exact"``).
    """
    m = _ENDLESS if n_other is None else int(n_other)

    def ok(n):
        return detectable_distance(n, m, alpha, c_method, power) <= limit

    if not ok(_ENDLESS):
        return None
    lo, hi = 1, _ENDLESS
    while lo < hi:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid + 1
    return lo


@dataclass
class ErgodicityResults:
    acf: np.ndarray = field(repr=False)
    tau_int: float
    window: int
    stride: int
    burn_in: int
    n_trajectory: int
    n_uncorrelated: int
    n_ensemble: int
    n: np.ndarray
    D: np.ndarray
    eps_star: np.ndarray
    slope_upper: float
    saturated: bool
    saturation_value: float | None
    gap: float
    verdict: str
    criterion: str
    alpha: float = 0.01
    c_method: str = "paper"
    outcome: str = ""                     # "nonergodic" | "consistent with ergodic" | "inconclusive"
    power: float = POWER
    detectable_distance: float = math.nan   # true KS distance seen with probability >= power
    detectable_gap: float = math.nan        # detectable_distance - eps*(n_max): in the gap's units
    detectable_shift_sd: float = math.nan   # the same distance as an offset of a normal, in sd
    max_detectable: float = MAX_DETECTABLE  # the floor: larger detectable distances are inconclusive
    n_uncorrelated_needed: int | None = None  # fewest uncorrelated values meeting the floor (None: never)
    trajectory_taps_needed: int | None = None  # the same in taps at this stride (after the burn-in)
    n_ensemble_needed: int | None = None      # fewest replicas with which an endless trajectory meets it

    def summary(self) -> dict:
        return {
            "verdict": self.verdict, "outcome": self.outcome, "criterion": self.criterion,
            "ergodicity_gap": self.gap, "saturated": self.saturated,
            "saturation_value": self.saturation_value, "loglog_slope_upper_half": self.slope_upper,
            "tau_int": self.tau_int, "acf_window": self.window, "stride": self.stride,
            "burn_in": self.burn_in, "n_trajectory": self.n_trajectory,
            "n_uncorrelated": self.n_uncorrelated, "n_ensemble": self.n_ensemble,
            "n_max": int(self.n[-1]), "D_at_n_max": float(self.D[-1]),
            "eps_star_at_n_max": float(self.eps_star[-1]),
            "power": self.power, "detectable_distance": self.detectable_distance,
            "detectable_gap": self.detectable_gap, "detectable_shift_sd": self.detectable_shift_sd,
            "max_detectable_distance": self.max_detectable,
            "n_uncorrelated_needed": self.n_uncorrelated_needed,
            "trajectory_taps_needed": self.trajectory_taps_needed,
            "n_ensemble_needed": self.n_ensemble_needed,
        }


class Ergodicity:
    """D^A(n) between a long trajectory and the invariant ensemble histogram.

    Parameters
    ----------
    trajectory : 1-d volume series of one system (tap by tap).
    invariant : 1-d invariant ensemble sample (e.g. ``Convergence.results.invariant.samples``).
    burn_in : taps dropped from the start of the trajectory (paper: 200).
    ladder : values of n (default: geometric from 10 to the subsample size).
    alpha, c_method : eps* settings (analysis.ks).
    window_c : Sokal's c for the automatic window.
    reject_rungs : number of top rungs that must all exceed eps* for "nonergodic".
    power : power at which the detectable distance and gap are quoted (default 0.8).
    max_detectable : the largest detectable distance with which the test may say
        "consistent with ergodic" (default :data:`MAX_DETECTABLE`, a one-sd offset).
    """

    def __init__(self, trajectory, invariant, *, burn_in: int = 0, ladder=None, alpha: float = 0.01,
                 c_method: str = "paper", window_c: float = 5.0, reject_rungs: int = 3,
                 amplitude=None, power: float = POWER, max_detectable: float = MAX_DETECTABLE):
        self.trajectory = trajectory
        self.invariant = invariant
        self.burn_in = int(burn_in)
        self.ladder = ladder
        self.alpha = alpha
        self.c_method = c_method
        self.window_c = window_c
        self.reject_rungs = int(reject_rungs)
        self.amplitude = amplitude
        self.power = float(power)
        self.max_detectable = float(max_detectable)
        if not 0.0 < self.max_detectable <= 1.0:
            raise ValueError(f"max_detectable must be in (0, 1], got {max_detectable}")
        self.results: ErgodicityResults | None = None

    def run(self) -> "Ergodicity":
        x = check_series(self.trajectory, amplitude=self.amplitude)
        if not 0 <= self.burn_in < x.size - 1:
            raise ValueError(f"burn_in {self.burn_in} leaves fewer than 2 of the trajectory's {x.size} taps")
        x = x[self.burn_in:]
        ens = sorted_samples(check_series(self.invariant, "invariant ensemble sample", self.amplitude),
                             "invariant ensemble sample")
        rho = autocorrelation(x)
        tau, M = integrated_time(rho, self.window_c)
        sub, stride = uncorrelated_subsample(x, tau)
        lad = (n_ladder(sub.size) if self.ladder is None
               else np.unique(np.asarray(self.ladder, dtype=np.int64)))
        if lad.size == 0 or lad[0] < 1 or lad[-1] > sub.size:
            raise ValueError(f"ladder must lie in [1, {sub.size}] (the uncorrelated subsample), got {lad}")
        D = np.array([ks_distance_sorted(np.sort(sub[:n]), ens) for n in lad])
        eps = np.asarray(eps_star(lad, ens.size, self.alpha, self.c_method), dtype=np.float64).reshape(-1)
        upper = slice(lad.size // 2, None) if lad.size >= 4 else slice(0, None)
        ln_n, ln_d = np.log(lad[upper]), np.log(np.maximum(D[upper], 1e-300))
        slope = float(np.polyfit(ln_n, ln_d, 1)[0]) if ln_n.size >= 2 else float("nan")
        above_upper = bool(np.all(D[upper] > eps[upper]))
        saturated = bool(slope > -0.25 and above_upper)
        d_sat = float(D[upper].mean()) if saturated else None
        gap = (d_sat if saturated else float(D[-1])) - float(eps[-1])
        r = min(self.reject_rungs, lad.size)
        n_max, n_ens = int(lad[-1]), int(ens.size)
        detect = float(detectable_distance(n_max, n_ens, self.alpha, self.c_method, self.power))
        detect_gap = detect - float(eps[-1])
        need = smallest_sufficient_n(n_ens, alpha=self.alpha, c_method=self.c_method, power=self.power,
                                     limit=self.max_detectable)
        need_ens = smallest_sufficient_n(None, alpha=self.alpha, c_method=self.c_method, power=self.power,
                                         limit=self.max_detectable)
        pw = f"{100 * self.power:g} %"
        sizes = f"n = {n_max} uncorrelated trajectory values, {n_ens} replicas"
        if need is None:
            more = (f"the ensemble of {n_ens} replicas is too small: even an endless trajectory would "
                    f"need {need_ens} replicas" if need_ens is not None else "no sample size would do")
        else:
            more = (f"about {need} uncorrelated values ({need * stride} taps at stride {stride}) "
                    f"would do with these {n_ens} replicas")
        if sub.size < MIN_UNCORRELATED or eps[-1] >= 1.0:
            outcome = "inconclusive"
            why = (f"fewer than {MIN_UNCORRELATED} uncorrelated values" if sub.size < MIN_UNCORRELATED
                   else f"eps*(n_max) = {eps[-1]:.3g} >= 1: the test cannot fail")
            verdict = f"inconclusive: too few independent samples ({sizes}: {why}; {more})"
        elif np.all(D[-r:] > eps[-r:]):
            outcome = verdict = "nonergodic"
        elif D[-1] > eps[-1]:
            outcome = "inconclusive"
            verdict = (f"inconclusive: D^A(n_max) = {D[-1]:.3g} > eps* = {eps[-1]:.3g} but not on each "
                       f"of the top {r} rungs")
        elif detect > self.max_detectable:
            outcome = "inconclusive"
            verdict = (f"inconclusive: too few independent samples ({sizes}: could detect only gaps >= "
                       f"{detect_gap:.3g}, a KS distance {detect:.3g} > {self.max_detectable:.3g}, "
                       f"at {pw} power; {more})")
        else:
            outcome = "consistent with ergodic"
            verdict = (f"consistent with ergodic (could detect gaps >= {detect_gap:.3g}: a KS distance "
                       f">= {detect:.3g} from the ensemble, at {pw} power, alpha = {self.alpha:g}; {sizes})")
        criterion = (
            f"nonergodic if D^A(n) > eps*(n, n_ens) (alpha={self.alpha}, c method {self.c_method!r}) "
            f"on each of the top {r} rungs of the n ladder; consistent with ergodic if "
            f"D^A(n_max) <= eps*(n_max) and the smallest KS distance detected with {pw} power "
            f"(eps* + z sqrt(1/n + 1/n_ens) / 2, Massey's bound for any alternative) is <= "
            f"{self.max_detectable:.3g} (a one-sd offset of a normal); inconclusive otherwise, and "
            f"with fewer than {MIN_UNCORRELATED} uncorrelated samples or eps*(n_max) >= 1 (the test "
            f"cannot fail). Saturated if the log-log slope over "
            f"the upper half of the ladder > -1/4 and D > eps* there; gap = D_sat - eps*(n_max) "
            f"with D_sat the mean of D over the upper half (D(n_max) when not saturated)."
        )
        self.results = ErgodicityResults(
            acf=rho, tau_int=tau, window=M, stride=stride, burn_in=self.burn_in,
            n_trajectory=x.size, n_uncorrelated=sub.size, n_ensemble=ens.size, n=lad, D=D,
            eps_star=eps, slope_upper=slope, saturated=saturated, saturation_value=d_sat,
            gap=float(gap), verdict=verdict, criterion=criterion, alpha=self.alpha, c_method=self.c_method,
            outcome=outcome, power=self.power, detectable_distance=detect, detectable_gap=detect_gap,
            detectable_shift_sd=shift_of_distance(detect), max_detectable=self.max_detectable,
            n_uncorrelated_needed=need, trajectory_taps_needed=None if need is None else need * stride,
            n_ensemble_needed=need_ens,
        )
        return self

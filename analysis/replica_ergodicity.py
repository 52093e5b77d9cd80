"""Ergodicity from many continued replicas: do their long-time averages agree?

The paper tests ergodicity with one long trajectory per amplitude against the invariant
ensemble (:mod:`analysis.ergodicity`, Fig. 4). An ensemble run that taps every replica well
past its equilibrium step holds a stronger and cheaper design: R trajectories, one per
replica. If the dynamics are ergodic, every replica's time average tends to the same
ensemble mean, and the scatter of the replicas' averages is only what their own
autocorrelation predicts; if a replica stays in its own part of configuration space (the
paper's nonergodicity), the averages differ by more.

The test is a one-way random-effects ANOVA on **batch means** (Sokal 1997; Gelman & Rubin
1992 use the same decomposition):

1. each replica's series after ``burn_in`` is cut into ``b`` batches of ``m`` taps, with
   ``m >= BATCH_TAUS`` integrated autocorrelation times (pooled over the replicas,
   :func:`analysis.ergodicity.integrated_time`), so that batch means are nearly independent;
2. ``F = MS_between / MS_within`` of the batch means, with (R - 1, R (b - 1)) degrees of
   freedom; under ergodicity F ~ F(R - 1, R (b - 1)), and its p-value is the verdict's;
3. the effect is the standard deviation ``sigma_r`` of the replicas' asymptotic means,
   estimated as sqrt(max(0, (MS_between - MS_within) / b)), reported in units of the
   ensemble's standard deviation (``between_fraction``);
4. the power: with a true sigma_r, F ~ lambda F(R - 1, R (b - 1)) with
   lambda = 1 + b sigma_r^2 / sigma_batch^2, so the smallest sigma_r detected with 80 %
   probability at level alpha is sqrt((lambda* - 1) MS_within / b), lambda* =
   F_crit(1 - alpha) / F(1 - power) (``detectable_fraction``, in ensemble sd);
5. the spread's confidence interval (``between_low``, ``between_high``, 95 %): the exact
   interval of the variance ratio theta = sigma_r^2 / sigma_batch^2 of the balanced one-way
   random-effects model, from F / (1 + b theta) ~ F(R - 1, R (b - 1)) (Scheffe 1959,
   sec. 7.2): theta in [(F / F_hi - 1) / b, (F / F_lo - 1) / b], clipped at 0, then
   sigma_r = sqrt(theta MS_within) in ensemble sd (MS_within taken as sigma_batch^2, which
   its R (b - 1) degrees of freedom make nearly exact). It is what compares spreads at two
   amplitudes (the paper's gap growing as A falls, analysis.claims).

Before the comparison, a **stationarity check**: per replica, the least-squares trend of its
batch means against the batch index, against the variance stationary series give that slope
(sigma_batch^2 / sum k^2); a replica still relaxing from its own start, or a drift common to
all, fails it, and the verdict is "cannot tell" (a longer
burn-in or more taps would tell). A rejection of equal averages is worded for what it shows:
the replica averages disagree over the taps tested, which is broken ergodicity *or* mixing
slower than the window (a slow relaxation that Sokal's window misses makes batch means
correlated and inflates F: an AR(1) with a 10 %-variance component of tau ~ 400 taps is
flagged in most ensembles of 1500 taps). It is a Gelman-Rubin-type check of the sample,
not a proof of nonergodicity.

What it can and cannot see: it compares first moments only. Replicas whose averages agree
but whose histograms differ in shape pass it; the trajectory test of
:mod:`analysis.ergodicity` compares whole distributions. Batches shorter than
``BATCH_TAUS`` tau_int would make correlated batch means look like agreement within a
replica and inflate F, so such a series is refused as too short rather than tested.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from analysis.ergodicity import autocorrelation, integrated_time

#: Batches span at least this many integrated autocorrelation times, so that neighbouring
#: batch means are nearly independent. Measured on 600 ergodic AR(1) ensembles (32 replicas
#: x 1500 taps, tau_int = 9): 7 alarms at alpha = 0.01 (6 expected), 43 at 0.05 (30
#: expected); at 20 tau_int 4 and 31, at the price of twice the taps. The verdict's level is
#: 0.01, where 10 is calibrated.
BATCH_TAUS = 10.0
MIN_BATCHES = 4
MAX_BATCHES = 20
ALPHA = 0.01
POWER = 0.8
#: Coverage of the spread's confidence interval.
INTERVAL = 0.95


@dataclass(frozen=True)
class ReplicaErgodicity:
    replicas: int
    taps: int                  # taps per replica used (after burn-in)
    burn_in: int
    tau_int: float             # pooled integrated autocorrelation time, taps
    batches: int
    batch_taps: int
    f_statistic: float
    p_value: float
    drift_statistic: float     # F of the replicas' batch-mean trends against their stationary variance
    drift_p_value: float       # < alpha: the replicas still drift in the window: cannot tell
    alpha: float
    between_fraction: float    # sd of the replicas' asymptotic means / ensemble sd (estimate)
    detectable_fraction: float  # the smallest such fraction seen with 80 % probability
    between_low: float         # the spread's INTERVAL confidence interval (ensemble sd)
    between_high: float
    within_fraction: float     # sqrt(MS_within) / ensemble sd: with F, R and b, any other interval
    ensemble_sd: float
    verdict: str

    def to_dict(self) -> dict:
        return asdict(self)


def spread_bound(f: float, replicas: int, batches: int, within_fraction: float, q: float) -> float:
    """The spread sigma_r (ensemble sd) at which the observed F is the q-quantile of its law
    F / (1 + b theta) ~ F(R - 1, R (b - 1)), clipped at 0: q = 0.975 gives the 95 % interval's
    lower end, q = 0.025 its upper end, q = 0.05 / k a one-sided upper bound at 1 - 0.05 / k
    (Scheffe 1959, sec. 7.2; MS_within as sigma_batch^2)."""
    d1, d2 = replicas - 1, replicas * (batches - 1)
    theta = (f / stats.f.ppf(q, d1, d2) - 1.0) / batches
    return math.sqrt(max(0.0, theta)) * within_fraction


def pooled_tau(series: np.ndarray) -> float:
    """tau_int of the replicas' pooled autocorrelation (their mean rho(t)), Sokal's window."""
    rho = np.mean([autocorrelation(row) for row in series if np.ptp(row) > 0], axis=0)
    return integrated_time(rho)[0]


def replica_ergodicity(volumes, *, burn_in: int, alpha: float = ALPHA, power: float = POWER,
                       name: str = "volumes", amplitude=None) -> ReplicaErgodicity:
    """The batch-means ANOVA of ``volumes`` (replicas x taps, tap 0 the prepared bed)."""
    where = name + (f" at A={amplitude!r}" if amplitude is not None else "")
    v = np.asarray(volumes, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError(f"{where} must be a replicas x taps array, got shape {v.shape}")
    if not 0 <= burn_in < v.shape[1]:
        raise ValueError(f"{where}: burn_in = {burn_in!r} must be in [0, {v.shape[1]})")
    x = v[:, burn_in:]
    bad = ~np.isfinite(x)
    if bad.any():
        r, t = np.argwhere(bad)[0]
        raise ValueError(f"{where}: NaN or infinite value at replica {r}, tap {burn_in + t} "
                         "(an incomplete run: test the replicas that finished)")
    r_count, taps = x.shape
    if r_count < 2:
        raise ValueError(f"{where}: {r_count} replica; the test compares at least 2")
    tau = pooled_tau(x)
    b = min(MAX_BATCHES, int(taps // math.ceil(BATCH_TAUS * tau)))
    sd = float(x.std(ddof=1))
    if b < MIN_BATCHES:
        need = int(math.ceil(MIN_BATCHES * BATCH_TAUS * tau))
        return ReplicaErgodicity(r_count, taps, burn_in, tau, b, 0, math.nan, math.nan, math.nan, math.nan,
                                 alpha, math.nan, math.nan, math.nan, math.nan, math.nan, sd, f"cannot tell: {taps} taps after burn-in are "
                                 f"{taps / tau:.0f} autocorrelation times (tau_int = {tau:.1f}); "
                                 f"the test needs {need} taps ({MIN_BATCHES} batches of {BATCH_TAUS:g} tau_int)")
    m = taps // b
    means = x[:, taps - b * m:].reshape(r_count, b, m).mean(axis=2)   # the latest b*m taps
    grand = means.mean()
    ms_between = b * np.sum((means.mean(axis=1) - grand) ** 2) / (r_count - 1)
    ms_within = np.sum((means - means.mean(axis=1, keepdims=True)) ** 2) / (r_count * (b - 1))
    d1, d2 = r_count - 1, r_count * (b - 1)
    if ms_within <= 0:
        raise ValueError(f"{where}: every batch mean equals its replica's: the series are constant")
    f = float(ms_between / ms_within)
    p = float(stats.f.sf(f, d1, d2))
    # Stationarity: each replica's least-squares trend of its batch means over the batch
    # index. Stationary series give slopes of variance sigma_batch^2 / sum k^2 whatever each
    # replica's own mean; a replica still relaxing from its own start, or a drift common to
    # all, inflates them. F(R, R (b - 1)) against the within-replica batch variance.
    k = np.arange(b) - (b - 1) / 2.0
    slopes = means @ k / np.sum(k * k)
    f_drift = float(np.mean(slopes ** 2) / (ms_within / np.sum(k * k)))
    p_drift = float(stats.f.sf(f_drift, r_count, d2))
    lam = stats.f.ppf(1 - alpha, d1, d2) / stats.f.ppf(1 - power, d1, d2)
    detectable = math.sqrt((lam - 1.0) * ms_within / b) / sd
    between = math.sqrt(max(0.0, (ms_between - ms_within) / b)) / sd
    within = math.sqrt(ms_within) / sd
    low = spread_bound(f, r_count, b, within, 0.5 + INTERVAL / 2)
    high = spread_bound(f, r_count, b, within, 0.5 - INTERVAL / 2)
    if p_drift < alpha:
        verdict = (f"cannot tell: the replicas still drift within the {b * m} taps tested (drift F = "
                   f"{f_drift:.2f}, p = {p_drift:.2g}): a longer burn-in or more taps")
    elif p < alpha:
        verdict = (f"replica averages disagree (F = {f:.2f}, p = {p:.2g}): their spread is {between:.2f} "
                   f"ensemble sd over {b * m} taps: nonergodic, or mixing slower than the window")
    else:
        verdict = (f"consistent with ergodic (p = {p:.2g}): could detect replica averages spread by "
                   f">= {detectable:.2f} ensemble sd")
    return ReplicaErgodicity(r_count, taps, burn_in, tau, b, m, f, p, f_drift, p_drift, alpha, between,
                             detectable, low, high, within, sd, verdict)

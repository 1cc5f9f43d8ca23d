"""Statistics over the runs of a study: averaged consistency, drift bands, paired differences.

Consistency over N Monte Carlo runs (Bar-Shalom, Li & Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, 2001, sec. 5.4.2): at each time ``k`` the average
pose NEES ``(1/N) sum_i e_i^T P_i^-1 e_i`` of a consistent estimator is distributed as
``chi2(N n_x) / N`` (``n_x = 3``), so it lies inside the two-sided 95 % interval of that
distribution 95 % of the time; the average NIS of the ``M`` observations matched at about the
same time likewise against ``chi2(M n_z) / M`` (``n_z = 2``).  An average above the band says the
covariance is too small for the errors (the estimator is *optimistic*), below it too large
(*pessimistic*).  The verdict is *consistent* when the average is inside the band for at least
:data:`CONSISTENT_SHARE` of the time, else the side it leaves the band to more often.

Runs are put on one time grid: the grid step is the median sample spacing of the runs (made
coarser so that the grid has at most :data:`MAX_POINTS` points), and each run contributes its
sample nearest to each grid time (within half a step), so that every average is one of
independent runs at one time.  The paired difference of two estimators is taken run by run
(the same recording) with a bootstrap confidence interval of its mean
(:func:`scipy.stats.bootstrap`, BCa; Efron & Tibshirani, *An Introduction to the Bootstrap*,
1993, ch. 14).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.stats import bootstrap, chi2

from twinslam.compare.metrics import CONFIDENCE
from twinslam.frontend.types import FloatArray

#: share of time inside the band at or above which an estimator is called consistent
CONSISTENT_SHARE = 0.9
#: most points of the common time grid
MAX_POINTS = 2000
#: time bins of the average NIS
NIS_BINS = 200

Verdict = Literal["consistent", "optimistic", "pessimistic", "unknown"]


@dataclass(frozen=True)
class AveragedChi2:
    """An average over runs against time with its chi-square band at each time.

    ``count[k]`` values went into ``mean[k]`` (runs for NEES, observations for NIS);
    ``lo[k], hi[k]`` is the two-sided :data:`CONFIDENCE` band of ``chi2(count dof) / count``.
    """

    dof: int
    times_s: FloatArray
    mean: FloatArray
    count: FloatArray
    lo: FloatArray
    hi: FloatArray

    @property
    def _valid(self) -> FloatArray:
        out: FloatArray = ((self.count > 0) & np.isfinite(self.mean)).astype(np.float64)
        return out

    def share(self, where: Literal["inside", "above", "below"]) -> float | None:
        """Share of the grid times (with data) at which the average is inside/above/below."""
        v = self._valid > 0
        if not np.any(v):
            return None
        m, lo, hi = self.mean[v], self.lo[v], self.hi[v]
        hit = {"inside": (m >= lo) & (m <= hi), "above": m > hi, "below": m < lo}[where]
        return float(np.mean(hit))

    @property
    def verdict(self) -> Verdict:
        inside = self.share("inside")
        if inside is None:
            return "unknown"
        if inside >= CONSISTENT_SHARE:
            return "consistent"
        above, below = self.share("above") or 0.0, self.share("below") or 0.0
        return "optimistic" if above >= below else "pessimistic"


def mean_band(dof: int, count: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two-sided :data:`CONFIDENCE` band of the mean of ``count`` chi2(dof) values (NaN for 0)."""
    n = np.asarray(count, dtype=np.float64)
    tail = (1.0 - CONFIDENCE) / 2.0
    safe = np.where(n > 0, n, 1.0)
    lo = np.where(n > 0, chi2.ppf(tail, dof * safe) / safe, np.nan)
    hi = np.where(n > 0, chi2.ppf(1.0 - tail, dof * safe) / safe, np.nan)
    return lo, hi


def time_grid(stamps: Sequence[FloatArray]) -> FloatArray:
    """The common time grid of several runs' stamps (module docstring)."""
    runs = [np.asarray(s, dtype=np.float64) for s in stamps if len(s)]
    if not runs:
        return np.zeros(0)
    spacings = [float(np.median(np.diff(s))) for s in runs if len(s) > 1]
    step = float(np.median(spacings)) if spacings else 1.0
    t0 = min(float(s[0]) for s in runs)
    t1 = max(float(s[-1]) for s in runs)
    step = max(step, (t1 - t0) / (MAX_POINTS - 1), 1e-9)
    count = int(np.floor((t1 - t0) / step + 1e-9)) + 1
    out: FloatArray = t0 + step * np.arange(count, dtype=np.float64)
    return out


def on_grid(grid: FloatArray, stamps: FloatArray, values: FloatArray) -> FloatArray:
    """Each grid time's nearest sample of one run (NaN where none is within half a step)."""
    out = np.full(len(grid), np.nan)
    if len(stamps) == 0 or len(grid) == 0:
        return out
    half = 0.5 * (float(grid[1] - grid[0]) if len(grid) > 1 else 1.0)
    i = np.clip(np.searchsorted(stamps, grid), 1, max(len(stamps) - 1, 1))
    prev = np.clip(i - 1, 0, len(stamps) - 1)
    i = np.clip(i, 0, len(stamps) - 1)
    nearest = np.where(np.abs(stamps[prev] - grid) <= np.abs(stamps[i] - grid), prev, i)
    close = np.abs(stamps[nearest] - grid) <= half + 1e-12
    out[close] = values[nearest[close]]
    return out


def average_nees(runs: Sequence[tuple[FloatArray, FloatArray]], dof: int = 3) -> AveragedChi2:
    """The average over runs of ``(stamps_s, nees)`` against time (module docstring)."""
    grid = time_grid([t for t, _ in runs])
    stack = np.array([on_grid(grid, t, v) for t, v in runs]).reshape(len(runs), len(grid))
    finite = np.isfinite(stack)
    count = finite.sum(axis=0).astype(np.float64)
    total = np.where(finite, stack, 0.0).sum(axis=0)
    mean = np.where(count > 0, total / np.where(count > 0, count, 1.0), np.nan)
    lo, hi = mean_band(dof, count)
    return AveragedChi2(dof, grid, mean, count, lo, hi)


def average_nis(runs: Sequence[tuple[FloatArray, FloatArray]], dof: int = 2) -> AveragedChi2:
    """The pooled average NIS of the observations of every run in each of :data:`NIS_BINS`
    time bins, against ``chi2(M dof) / M`` for the ``M`` observations of the bin (bins
    without observations left out)."""
    stamps = [np.asarray(t, dtype=np.float64) for t, _ in runs if len(t)]
    if not stamps:
        empty = np.zeros(0)
        return AveragedChi2(dof, empty, empty, empty, empty, empty)
    t0 = min(float(t.min()) for t in stamps)
    t1 = max(float(t.max()) for t in stamps)
    edges = np.linspace(t0, t1 + 1e-9, NIS_BINS + 1)
    total = np.zeros(NIS_BINS)
    count = np.zeros(NIS_BINS)
    for t, v in runs:
        v = np.asarray(v, dtype=np.float64)
        keep = np.isfinite(v)
        b = np.clip(np.searchsorted(edges, np.asarray(t)[keep], side="right") - 1, 0, NIS_BINS - 1)
        np.add.at(total, b, v[keep])
        np.add.at(count, b, 1.0)
    have = count > 0  # bins without an observation are left out, not drawn as gaps
    mean, count = total[have] / count[have], count[have]
    lo, hi = mean_band(dof, count)
    return AveragedChi2(dof, 0.5 * (edges[:-1] + edges[1:])[have], mean, count, lo, hi)


@dataclass(frozen=True)
class Band:
    """Median and the central 90 % of a quantity over runs, against ``x``."""

    x: FloatArray
    median: FloatArray
    low: FloatArray
    high: FloatArray
    count: FloatArray


def drift_band(runs: Sequence[tuple[FloatArray, FloatArray]], points: int = 100) -> Band:
    """Position error against distance travelled, ``(distance_m, error_m)`` per run, on one
    distance grid (each run interpolated up to its own distance, not beyond)."""
    runs = [
        (np.asarray(d, dtype=np.float64), np.asarray(e, dtype=np.float64))
        for d, e in runs
        if len(d) > 1
    ]
    if not runs:
        z = np.zeros(0)
        return Band(z, z, z, z, z)
    x = np.linspace(0.0, max(float(d[-1]) for d, _ in runs), points)
    stack = np.array([np.where(x <= d[-1], np.interp(x, d, e), np.nan) for d, e in runs]).reshape(
        len(runs), points
    )
    count = np.isfinite(stack).sum(axis=0).astype(np.float64)
    with np.errstate(all="ignore"):
        q = np.full((3, points), np.nan)
        have = count > 0
        q[:, have] = np.nanpercentile(stack[:, have], [50.0, 5.0, 95.0], axis=0)
    return Band(x, q[0], q[1], q[2], count)


@dataclass(frozen=True)
class PairedDifference:
    """Mean of ``a - b`` over the runs both finished, with its bootstrap 95 % interval."""

    runs: int
    mean: float | None
    low: float | None
    high: float | None
    a_better: float | None  # share of runs in which a's value is the smaller


def paired_difference(a: Sequence[float], b: Sequence[float], *, seed: int = 0) -> PairedDifference:
    """The paired difference of two estimators' values run by run (``NaN`` pairs dropped)."""
    x = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return PairedDifference(0, None, None, None, None)
    mean = float(np.mean(x))
    share = float(np.mean(x < 0))
    if len(x) < 3 or np.ptp(x) == 0.0:
        return PairedDifference(len(x), mean, None, None, share)
    ci = bootstrap(
        (x,),
        np.mean,
        confidence_level=CONFIDENCE,
        method="BCa",
        n_resamples=2000,
        rng=np.random.default_rng(seed),
    ).confidence_interval
    return PairedDifference(len(x), mean, float(ci.low), float(ci.high), share)


__all__ = [
    "CONSISTENT_SHARE",
    "AveragedChi2",
    "Band",
    "PairedDifference",
    "average_nees",
    "average_nis",
    "drift_band",
    "mean_band",
    "on_grid",
    "paired_difference",
    "time_grid",
]

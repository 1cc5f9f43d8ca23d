"""The drift table: how an estimator's error grows where it sees no landmark, and what each
return to mapped ground corrects.

From one estimator's update reports and its *online* trajectory (each pose as it was estimated
at its time, :attr:`~twinslam.compare.evaluation.EstimatorEvaluation.online`; a smoother's
revised trajectory would hide the drift it later corrected):

- **Landmark-free stretches**: the intervals between two updates that matched a landmark, or
  from the last such update to the end of the run, at least ``landmark_free_s`` long.  For
  each: the distance travelled along the ground truth, the growth of the position error (its
  value at the last pose before the next match minus its value at the pose of the match that
  opened the stretch), that growth per metre travelled, and the mean pose NEES (3 dof) of the
  poses inside it: the estimator's own account of the uncertainty it gains while it drifts.
- **Loop closures**: each time a landmark is matched again after at least ``resighting_gap_s``
  without a match of it (re-sightings in one update are one closure).  The correction is the
  position error at the last pose before that update minus the error at its pose: positive
  when the return to mapped ground brought the estimate closer to the truth.

Written here because evo's trajectory metrics (ATE, RPE) have no notion of the sightings that
split a run into these stretches.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twinslam.compare.metrics import TrajectoryErrors
from twinslam.frontend.types import Decision, UpdateReport

NS_PER_S = 1e9


@dataclass(frozen=True)
class Stretch:
    """A landmark-free stretch; times [s] from the start of the run."""

    start_s: float
    end_s: float
    distance_m: float
    growth_m: float
    nees_mean: float | None

    @property
    def growth_per_m(self) -> float | None:
        return self.growth_m / self.distance_m if self.distance_m > 0 else None


@dataclass(frozen=True)
class Closure:
    """A return to mapped ground: the landmarks re-seen and the position error either side."""

    time_s: float
    landmarks: tuple[int, ...]
    before_m: float
    after_m: float

    @property
    def correction_m(self) -> float:
        return self.before_m - self.after_m


@dataclass(frozen=True)
class DriftTable:
    """One estimator's stretches and closures, and their summary (``None``: none to summarise)."""

    stretches: tuple[Stretch, ...]
    closures: tuple[Closure, ...]

    def summary(self) -> dict[str, Any]:
        rates = [r for r in (s.growth_per_m for s in self.stretches) if r is not None]
        nees = [s.nees_mean for s in self.stretches if s.nees_mean is not None]
        weights = [s.end_s - s.start_s for s in self.stretches if s.nees_mean is not None]
        corrections = [c.correction_m for c in self.closures]
        return {
            "landmark_free_stretches": len(self.stretches),
            "landmark_free_m": float(sum(s.distance_m for s in self.stretches)),
            "growth_per_m_median": float(np.median(rates)) if rates else None,
            "growth_per_m_max": float(max(rates)) if rates else None,
            # time-weighted over the stretches' poses
            "nees_mean_landmark_free": (
                float(np.average(nees, weights=weights)) if nees and sum(weights) > 0 else None
            ),
            "loop_closures": len(self.closures),
            "correction_mean_m": float(np.mean(corrections)) if corrections else None,
            "correction_max_m": float(max(corrections)) if corrections else None,
        }

    def as_dict(self) -> dict[str, Any]:
        return {
            **self.summary(),
            "stretches": [
                {
                    "start_s": s.start_s,
                    "end_s": s.end_s,
                    "distance_m": s.distance_m,
                    "growth_m": s.growth_m,
                    "nees_mean": s.nees_mean,
                }
                for s in self.stretches
            ],
            "closures": [
                {
                    "time_s": c.time_s,
                    "landmarks": list(c.landmarks),
                    "before_m": c.before_m,
                    "after_m": c.after_m,
                }
                for c in self.closures
            ],
        }


def resightings(
    reports: Sequence[UpdateReport], start_ns: int, gap_s: float
) -> list[tuple[float, int]]:
    """``(time [s], landmark id)`` of each match of a landmark after ``gap_s`` without one."""
    last: dict[int, int] = {}
    out = []
    for report in reports:
        for o in report.outcomes:
            if o.landmark_id is None or o.decision is Decision.REJECTED:
                continue
            prev = last.get(o.landmark_id)
            if prev is not None and (report.stamp_ns - prev) / NS_PER_S >= gap_s:
                out.append(((report.stamp_ns - start_ns) / NS_PER_S, o.landmark_id))
            last[o.landmark_id] = report.stamp_ns
    return out


def first_sightings(reports: Sequence[UpdateReport], start_ns: int) -> list[tuple[float, int]]:
    """``(time [s], landmark id)`` of each landmark's creation (its first sighting)."""
    return [
        ((r.stamp_ns - start_ns) / NS_PER_S, int(o.landmark_id))
        for r in reports
        for o in r.outcomes
        if o.decision is Decision.NEW and o.landmark_id is not None
    ]


def _matched_times(reports: Sequence[UpdateReport], start_ns: int) -> list[float]:
    return [
        (r.stamp_ns - start_ns) / NS_PER_S
        for r in reports
        if any(o.decision is Decision.MATCHED for o in r.outcomes)
    ]


def drift_table(
    reports: Sequence[UpdateReport],
    online: TrajectoryErrors | None,
    start_ns: int,
    *,
    landmark_free_s: float,
    resighting_gap_s: float,
) -> DriftTable | None:
    """The drift table of one estimator (module docstring); ``None`` without ground truth or
    without any matched update (dead reckoning)."""
    matched = _matched_times(reports, start_ns)
    if online is None or len(online.stamps_s) < 2 or not matched:
        return None
    times = online.stamps_s - start_ns / NS_PER_S
    err = online.position_error_m
    end_of_run = float(times[-1])

    def at_or_after(t: float) -> int:
        return min(int(np.searchsorted(times, t - 1e-6, side="left")), len(times) - 1)

    def before(t: float) -> int:
        return max(int(np.searchsorted(times, t - 1e-6, side="left")) - 1, 0)

    stretches = []
    bounds = [*itertools.pairwise(matched), (matched[-1], end_of_run)]
    for a, b in bounds:
        if b - a < landmark_free_s:
            continue
        i = at_or_after(a)
        j = before(b) if b < end_of_run else len(times) - 1
        if j <= i:
            continue
        inside = online.nees[i + 1 : j + 1]
        inside = inside[np.isfinite(inside)]
        stretches.append(
            Stretch(
                start_s=a,
                end_s=b,
                distance_m=float(online.distance_m[j] - online.distance_m[i]),
                growth_m=float(err[j] - err[i]),
                nees_mean=float(np.mean(inside)) if len(inside) else None,
            )
        )

    grouped: dict[float, list[int]] = {}
    for t, landmark in resightings(reports, start_ns, resighting_gap_s):
        grouped.setdefault(t, []).append(landmark)
    closures = []
    for t, landmarks in grouped.items():
        i, j = before(t), at_or_after(t)
        if j <= i or math.isclose(times[j], times[i]):
            continue
        closures.append(Closure(t, tuple(landmarks), float(err[i]), float(err[j])))
    return DriftTable(tuple(stretches), tuple(closures))


__all__ = ["Closure", "DriftTable", "Stretch", "drift_table", "first_sightings", "resightings"]

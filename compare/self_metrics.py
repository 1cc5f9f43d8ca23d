"""Metrics that need no ground truth, and the warning that a map looks like clutter.

For every estimator that ran: the path length of its own trajectory [m]; its *correction per
metre*, the distance between its final position and dead reckoning's, divided by the path
length (what SLAM took out of the odometry's drift, where SLAM is right; ``None`` for dead
reckoning itself); landmarks per metre; the re-observation ratio (matched observations per
observation that created a landmark); the fraction of landmarks seen only once; the mean NIS
is in the estimator's own entry.

A map looks like clutter (spurious landmarks from returns that are not the landmarks the
detector is for: walls, furniture, people) when at least :data:`MIN_LANDMARKS` landmarks were
made and most of them were seen once (``seen_once > CLUTTER_SEEN_ONCE``) or fewer observations
re-observed a landmark than created one (re-observation ratio below
:data:`CLUTTER_REOBSERVATION`): a landmark map is useful only for landmarks seen again
(Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005, section 10.3.4, the landmark existence
counter).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from itertools import pairwise
from typing import Any

from twinslam.compare.evaluation import LABELS, Evaluation
from twinslam.frontend.types import Decision, TrajectoryPoint

MIN_LANDMARKS = 5
CLUTTER_SEEN_ONCE = 0.5
CLUTTER_REOBSERVATION = 1.0


def _path_length(points: Sequence[TrajectoryPoint]) -> float:
    return float(
        sum(math.hypot(b.pose.x - a.pose.x, b.pose.y - a.pose.y) for a, b in pairwise(points))
    )


def without_truth(evaluation: Evaluation) -> dict[str, dict[str, Any]]:
    """Per estimator: the metrics of the module docstring."""
    runs = evaluation.run.estimators
    odometry = runs.get("odometry")
    odo_final = (
        odometry.trajectory[-1].pose if odometry is not None and odometry.trajectory else None
    )
    out: dict[str, dict[str, Any]] = {}
    for name, er in runs.items():
        if not er.ok or not er.trajectory:
            continue
        length = _path_length(er.trajectory)
        sightings: Counter[int] = Counter()
        new = matched = 0
        for report in er.reports:
            for o in report.outcomes:
                if o.decision is Decision.NEW:
                    new += 1
                elif o.decision is Decision.MATCHED:
                    matched += 1
                else:
                    continue
                if o.landmark_id is not None:
                    sightings[o.landmark_id] += 1
        landmarks = len(er.final.landmark_ids) if er.final is not None else 0
        final = er.trajectory[-1].pose
        correction = (
            final.distance_to(odo_final) / length
            if odo_final is not None and name != "odometry" and length > 0
            else None
        )
        out[name] = {
            "path_length_m": length,
            "correction_per_m": correction,
            "landmarks_per_m": landmarks / length if length > 0 else None,
            "reobservation_ratio": matched / new if new else None,
            "seen_once_fraction": (
                sum(1 for n in sightings.values() if n == 1) / len(sightings) if sightings else None
            ),
            "landmarks": landmarks,
        }
    return out


def clutter_warnings(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """One line per estimator whose map looks like clutter (module docstring)."""
    lines: list[str] = []
    for name, m in metrics.items():
        if m["landmarks"] < MIN_LANDMARKS:
            continue
        once, ratio = m["seen_once_fraction"], m["reobservation_ratio"]
        if (once is not None and once > CLUTTER_SEEN_ONCE) or (
            ratio is not None and ratio < CLUTTER_REOBSERVATION
        ):
            per_m = m["landmarks_per_m"]
            lines.append(
                f"{LABELS.get(name, name)}: the landmarks look like clutter ({m['landmarks']} "
                f"landmarks, {per_m:.2f} per metre, {100 * (once or 0):.0f} % seen once, "
                f"{ratio if ratio is not None else 0:.2f} re-observations per new landmark); "
                "in a walled room use corner landmarks instead of cylinders"
            )
    return lines


__all__ = ["clutter_warnings", "without_truth"]

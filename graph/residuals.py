"""The graph's normalised residuals over a sliding window: the same consistency monitor as the
EKF's (:mod:`twinslam.frontend.consistency`), report only.

After each iSAM2 update, every range-bearing factor of a matched observation in it is evaluated
at the new estimate of its pose and landmark: the whitened error ``e = R^-1/2 (h(x) - z)``
(``BearingRangeFactor2D.whitenedError``) gives the normalised residual ``e^T e`` with 2 degrees
of freedom.  A residual at an estimate that used the factor is smaller than the innovation of
the same measurement (its expectation is 2 less the factor's leverage; Bar-Shalom, Li &
Kirubarajan, 2001, section 5.4), so a window above the band says more than one below it.  The
graph takes no action on it; the record and its episodes go to ``metrics.json``.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np

from twinslam.frontend.consistency import (
    ConsistencyConfig,
    ConsistencyMonitor,
    ConsistencyRecord,
)

__all__ = ["ResidualMonitor"]


class ResidualMonitor:
    """Whitened landmark-factor errors of each update into a :class:`ConsistencyMonitor`."""

    def __init__(self, config: ConsistencyConfig) -> None:
        self.enabled = config.enabled
        self._monitor = ConsistencyMonitor(config, "whitened_residual")

    def observe(
        self,
        isam: gtsam.ISAM2,
        stamp_ns: int,
        factors: Sequence[tuple[gtsam.BearingRangeFactor2D, int, int]],
    ) -> None:
        """``factors``: ``(factor, pose key, landmark key)`` of the update's matched
        observations, evaluated at ``isam``'s estimate after the update."""
        if not self.enabled or not factors:
            return
        poses: dict[int, gtsam.Pose2] = {}
        errors = []
        for factor, pose_key, landmark_key in factors:
            if pose_key not in poses:
                poses[pose_key] = isam.calculateEstimatePose2(pose_key)
            values = gtsam.Values()
            values.insert(pose_key, poses[pose_key])
            values.insert(landmark_key, np.asarray(isam.calculateEstimatePoint2(landmark_key)))
            e = np.asarray(factor.whitenedError(values), dtype=np.float64)
            errors.append((float(e @ e), 2))
        self._monitor.add(stamp_ns, errors)

    def record(self) -> ConsistencyRecord:
        return self._monitor.record()

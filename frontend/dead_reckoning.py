"""Dead reckoning as a back end: the baseline every SLAM back end must beat."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from twinslam.frontend.keyframes import compose_jacobians
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import (
    Association,
    Estimate,
    FloatArray,
    Observations,
    OdometryStep,
    TrajectoryPoint,
    UpdateReport,
)


class OdometryOnly:
    """Dead reckoning as a back end: ``x_k = x_{k-1} @ delta_k``, ``P_k = F P F^T + G Q G^T``
    (:func:`compose_jacobians`).  It maps nothing and ignores observations (its update reports
    no outcomes), so its errors are the drift the SLAM back ends must remove."""

    name = "odometry"

    def __init__(self, *, initial_pose: Pose2, initial_cov: FloatArray) -> None:
        self._pose = initial_pose
        self._cov = np.array(initial_cov, dtype=np.float64)
        self._stamp_ns: int | None = None
        self._odom_pose = Pose2.identity()
        self._history: list[TrajectoryPoint] = []

    def predict(self, step: OdometryStep) -> None:
        if self._stamp_ns is None:
            self._history.append(TrajectoryPoint(step.prev_stamp_ns, self._pose, self._cov.copy()))
        f, g = compose_jacobians(self._pose.theta, step.delta)
        self._cov = f @ self._cov @ f.T + g @ step.cov @ g.T
        self._pose = self._pose @ step.delta
        self._stamp_ns = step.stamp_ns
        self._odom_pose = step.odom_pose
        self._history.append(TrajectoryPoint(step.stamp_ns, self._pose, self._cov.copy()))

    def update(
        self, observations: Observations, associations: Sequence[Association] | None = None
    ) -> UpdateReport:
        return UpdateReport(observations.stamp_ns, ())

    def estimate(self) -> Estimate:
        return Estimate(
            stamp_ns=self._stamp_ns or 0,
            pose=self._pose,
            pose_cov=self._cov.copy(),
            landmark_ids=np.zeros(0, dtype=np.int64),
            landmarks=np.zeros((0, 2)),
            landmark_covs=np.zeros((0, 2, 2)),
            map_to_odom=self._pose @ self._odom_pose.inverse(),
        )

    def trajectory(self) -> list[TrajectoryPoint]:
        return list(self._history)

"""Keyframes: when the graph gets a new pose, and the odometry between two poses.

A new pose ``X(i)`` is made at every observation time, and by :meth:`KeyframePolicy.due` when
the path travelled or the angle turned since the last pose passes a threshold (so long blind
stretches still get poses, which keeps the linearisation of each odometry factor good).  The
odometry between two poses is the composition of the :class:`OdometryStep`\\ s the EKF also
receives, by the front end's one composer (:func:`~twinslam.frontend.keyframes.compose_steps`);
its covariance is turned into the tangent-space covariance a ``BetweenFactorPose2`` needs in one
place, :func:`~twinslam.graph.noise.increment_tangent_cov`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinslam.frontend.keyframes import compose_steps
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray, OdometryStep, seconds
from twinslam.graph.noise import adjoint, increment_tangent_cov


@dataclass(frozen=True, slots=True)
class PendingOdometry:
    """The odometry since the last keyframe.

    ``step`` is the composed :class:`OdometryStep` (``None`` before the first step);
    ``distance_m`` / ``angle_rad`` are the path length and the total absolute rotation of the
    steps; ``steps`` how many were composed.
    """

    step: OdometryStep | None = None
    distance_m: float = 0.0
    angle_rad: float = 0.0
    steps: int = 0

    def add(self, step: OdometryStep) -> PendingOdometry:
        """This increment followed by ``step`` (a new object; this one is unchanged)."""
        return PendingOdometry(
            step if self.step is None else compose_steps(self.step, step),
            self.distance_m + math.hypot(step.delta.x, step.delta.y),
            self.angle_rad + abs(step.delta.theta),
            self.steps + 1,
        )

    @property
    def empty(self) -> bool:
        return self.steps == 0

    @property
    def delta(self) -> Pose2:
        """``T_last_current``: the pose now in the frame of the last keyframe."""
        return Pose2.identity() if self.step is None else self.step.delta

    @property
    def duration_s(self) -> float:
        """The time span [s] of the composed steps (first start to last end)."""
        return 0.0 if self.step is None else seconds(self.step.stamp_ns - self.step.prev_stamp_ns)

    @property
    def cov(self) -> FloatArray:
        """Covariance of GTSAM's tangent error at the end of :attr:`delta` (what a
        ``BetweenFactorPose2`` needs)."""
        if self.step is None:
            return np.zeros((3, 3))
        return increment_tangent_cov(self.step.delta, self.step.cov)

    def carry(self, pose: Pose2, cov_tangent: FloatArray) -> tuple[Pose2, FloatArray]:
        """A keyframe's pose and tangent covariance carried through this odometry:
        ``(pose @ delta, Ad(delta^-1) cov Ad(delta^-1)^T + cov_delta)`` to first order
        (Barfoot, *State Estimation for Robotics*, 2017, section 7.3.3)."""
        if self.empty:
            return pose, cov_tangent
        ad = adjoint(self.delta.inverse())
        cov = ad @ cov_tangent @ ad.T + self.cov
        return pose @ self.delta, 0.5 * (cov + cov.T)


@dataclass(frozen=True, slots=True)
class KeyframePolicy:
    """A pose is due when ``distance_m`` travelled or ``angle_rad`` turned since the last one."""

    distance_m: float
    angle_rad: float

    def due(self, pending: PendingOdometry) -> bool:
        return pending.distance_m >= self.distance_m or pending.angle_rad >= self.angle_rad



"""Composing odometry steps: the one composer of :class:`OdometryStep`\\ s and the keyframer.

``compose_steps(a, b)`` is the step ``a`` then ``b`` with its covariance propagated to first order
(Thrun, Burgard & Fox, *Probabilistic Robotics*, section 5.4); :class:`Keyframer` hands the back
ends one composed step per keyframe (:class:`KeyframeConfig`).  Every part that composes odometry
(the runner's keyframes, the graph's between factors, dead reckoning) uses these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinslam.frontend.checks import require_positive
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray, OdometryStep, seconds


def compose_jacobians(theta_a: float, delta_b: Pose2) -> tuple[FloatArray, FloatArray]:
    """Jacobians of ``c = a @ b`` w.r.t. additive noise on ``a = [x, y, theta]`` and on
    ``b = [dx, dy, dtheta]`` (``b`` in the frame of ``a``):

    ``F = [[1, 0, -s bx - c by], [0, 1, c bx - s by], [0, 0, 1]]``,
    ``G = [[c, -s, 0], [s, c, 0], [0, 0, 1]]`` with ``c, s = cos, sin(theta_a)``
    (Thrun, Burgard & Fox, *Probabilistic Robotics*, section 5.4, in odometry-increment form).
    """
    c, s = math.cos(theta_a), math.sin(theta_a)
    bx, by = delta_b.x, delta_b.y
    f = np.array([[1.0, 0.0, -s * bx - c * by], [0.0, 1.0, c * bx - s * by], [0.0, 0.0, 1.0]])
    g = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return f, g


@dataclass(frozen=True, slots=True)
class KeyframeConfig:
    """When consecutive odometry steps are composed into one step for the back ends.

    A composed step ends at every observation and when any threshold is reached.  Composition is
    exact in the mean and first-order in the covariance, the same linearisation an EKF predict
    makes, so the filter is unchanged to first order while the graph gets fewer pose nodes.
    ``enabled = false`` hands every odometry step on as it is.
    """

    enabled: bool = False
    max_distance_m: float = 0.25
    max_rotation_rad: float = 0.25
    max_interval_s: float = 1.0

    def __post_init__(self) -> None:
        require_positive(
            "keyframes",
            max_distance_m=self.max_distance_m,
            max_rotation_rad=self.max_rotation_rad,
            max_interval_s=self.max_interval_s,
        )


def compose_steps(a: OdometryStep, b: OdometryStep) -> OdometryStep:
    """The step ``a`` then ``b``: ``delta = delta_a @ delta_b``,
    ``Sigma = F Sigma_a F^T + G Sigma_b G^T`` (:func:`compose_jacobians` at ``theta_a``).

    Written out in scalars (``F`` is the identity plus its heading column ``u``, ``G`` a
    rotation of the translation block): the keyframer composes every odometry sample (~67 Hz on
    MR.CLAM), where nine small numpy products cost more than the arithmetic.  A test pins it to
    the matrix form.
    """
    c, s = math.cos(a.delta.theta), math.sin(a.delta.theta)
    bx, by = b.delta.x, b.delta.y
    u0, u1 = -s * bx - c * by, c * bx - s * by
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a.cov.tolist()
    # F A F^T with F = I + u e_3^T (u = (u0, u1, 0))
    f00 = a00 + 2.0 * u0 * a02 + u0 * u0 * a22
    f01 = a01 + u0 * a12 + u1 * a02 + u0 * u1 * a22
    f11 = a11 + 2.0 * u1 * a12 + u1 * u1 * a22
    f02, f12 = a02 + u0 * a22, a12 + u1 * a22
    (b00, b01, b02), (_, b11, b12), (_, _, b22) = b.cov.tolist()
    # G B G^T with G = blkdiag(R(theta_a), 1)
    g00 = c * c * b00 - 2.0 * c * s * b01 + s * s * b11
    g01 = c * s * (b00 - b11) + (c * c - s * s) * b01
    g11 = s * s * b00 + 2.0 * c * s * b01 + c * c * b11
    g02, g12 = c * b02 - s * b12, s * b02 + c * b12
    cov = np.array(
        [
            [f00 + g00, f01 + g01, f02 + g02],
            [f01 + g01, f11 + g11, f12 + g12],
            [f02 + g02, f12 + g12, a22 + b22],
        ]
    )
    return OdometryStep(b.stamp_ns, a.prev_stamp_ns, a.delta @ b.delta, cov, b.odom_pose)


class Keyframer:
    """Accumulates odometry steps and hands out composed steps (:class:`KeyframeConfig`)."""

    def __init__(self, config: KeyframeConfig) -> None:
        self._config = config
        self._pending: OdometryStep | None = None
        self._distance_m = 0.0
        self._rotation_rad = 0.0

    def add(self, step: OdometryStep) -> OdometryStep | None:
        if not self._config.enabled:
            return step
        self._pending = step if self._pending is None else compose_steps(self._pending, step)
        self._distance_m += math.hypot(step.delta.x, step.delta.y)
        self._rotation_rad += abs(step.delta.theta)
        c = self._config
        span_s = seconds(self._pending.stamp_ns - self._pending.prev_stamp_ns)
        if (
            self._distance_m >= c.max_distance_m
            or self._rotation_rad >= c.max_rotation_rad
            or span_s >= c.max_interval_s
        ):
            return self.flush()
        return None

    def flush(self) -> OdometryStep | None:
        out, self._pending = self._pending, None
        self._distance_m = self._rotation_rad = 0.0
        return out

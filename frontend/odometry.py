"""Dead reckoning: wheel angles (or body velocities) -> odom poses and :class:`OdometryStep`s.

Each increment is integrated exactly on SE(2) (:func:`integrate_twist`, constant twist over the
interval) and carries the covariance of ``[dx, dy, dtheta]`` propagated to first order from the
one noise model (:class:`WheelNoise` or :class:`VelocityNoise`):  ``Sigma = J Sigma_u J^T`` with
``u`` the pair (forward distance ``s``, rotation ``a``) of the increment and
``dx = s sin(a)/a``, ``dy = s (1 - cos a)/a``, ``dtheta = a``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from twinslam.frontend.errors import InputError
from twinslam.frontend.noise import VelocityNoise, WheelNoise
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, integrate_twist
from twinslam.frontend.types import FloatArray, OdometryStep, VelocitySample, WheelSample, seconds

_SMALL = 1e-6


def _arc_coefficients(a: float) -> tuple[float, float, float, float]:
    """``f = sin a / a``, ``g = (1 - cos a) / a`` and their derivatives, series-safe at 0."""
    if abs(a) < _SMALL:
        return (1.0 - a * a / 6.0, a / 2.0 - a**3 / 24.0, -a / 3.0, 0.5 - a * a / 8.0)
    s, c = math.sin(a), math.cos(a)
    one_minus_cos = 2.0 * math.sin(0.5 * a) ** 2  # no cancellation for small a
    return (s / a, one_minus_cos / a, (a * c - s) / (a * a), (a * s - one_minus_cos) / (a * a))


def increment_jacobian(distance_m: float, rotation_rad: float) -> FloatArray:
    """3x2 Jacobian of ``[dx, dy, dtheta]`` with respect to ``(s, a)`` for an arc increment."""
    f, g, df, dg = _arc_coefficients(rotation_rad)
    s = distance_m
    return np.array([[f, s * df], [g, s * dg], [0.0, 1.0]])


def wheel_to_arc_jacobian(robot: RobotDescription) -> FloatArray:
    """2x2 Jacobian of ``(s, a)`` with respect to ``(dphi_left, dphi_right)``."""
    r, d = robot.wheel_radius_m, robot.track_width_m
    return np.array([[r / 2.0, r / 2.0], [-r / d, r / d]])


class WheelOdometry:
    """Turns a stream of cumulative encoder angles into odometry steps.

    The first sample only sets the reference angles; each later one yields an
    :class:`OdometryStep`.  ``initial_pose`` is ``T_odom_base`` at the first sample.
    """

    def __init__(
        self,
        robot: RobotDescription,
        noise: WheelNoise,
        initial_pose: Pose2 | None = None,
    ) -> None:
        self._drive = robot.drive()
        self._noise = noise
        self._arc_jac = wheel_to_arc_jacobian(robot)
        self._pose = initial_pose or Pose2.identity()
        self._last: WheelSample | None = None

    @property
    def pose(self) -> Pose2:
        """``T_odom_base`` after the last sample."""
        return self._pose

    def step(self, sample: WheelSample) -> OdometryStep | None:
        """Consume one encoder sample; ``None`` for the first one."""
        if not (math.isfinite(sample.left_rad) and math.isfinite(sample.right_rad)):
            raise InputError(
                f"wheel sample at stamp {sample.stamp_ns} ns has a non-finite angle "
                f"(left={sample.left_rad}, right={sample.right_rad})"
            )
        last, self._last = self._last, sample
        if last is None:
            return None
        if sample.stamp_ns < last.stamp_ns:
            raise InputError(
                f"wheel samples go back in time: {sample.stamp_ns} ns after {last.stamp_ns} ns"
            )
        dl = sample.left_rad - last.left_rad
        dr = sample.right_rad - last.right_rad
        twist = self._drive.twist_from_wheels(dl, dr)
        delta = integrate_twist(twist)
        j = increment_jacobian(twist.vx, twist.omega) @ self._arc_jac
        cov = j @ self._noise.increment_cov(dl, dr) @ j.T
        cov[1, 1] += self._noise.lateral_slip_std_m**2
        self._pose = self._pose @ delta
        return OdometryStep(sample.stamp_ns, last.stamp_ns, delta, cov, self._pose)


class VelocityOdometry:
    """Turns body-velocity samples into odometry steps: each ``(v, w)`` holds until the next.

    ``step`` integrates the previous velocity over the interval up to the new sample's stamp.
    An interval longer than ``max_gap_s`` still holds the last command (the robot keeps moving
    through logging gaps); its covariance grows with the interval as the model says.
    """

    def __init__(self, noise: VelocityNoise, initial_pose: Pose2 | None = None) -> None:
        self._noise = noise
        self._pose = initial_pose or Pose2.identity()
        self._last: VelocitySample | None = None

    @property
    def pose(self) -> Pose2:
        return self._pose

    def advance(self, stamp_ns: int) -> OdometryStep | None:
        """Integrate the current velocity up to ``stamp_ns`` without a new command.

        The arc ``(s, a) = (v dt, w dt)`` gives ``delta = (s f(a), s g(a), a)`` (the SE(2)
        exponential of :func:`integrate_twist`) and ``cov = J diag(dt^2 sigma_v^2,
        dt^2 sigma_w^2) J^T`` with ``J`` of :func:`increment_jacobian`, written out in scalars:
        this runs once per odometry sample (~67 Hz on MR.CLAM), where small-matrix numpy calls
        would cost more than the arithmetic.
        """
        last = self._last
        if last is None or stamp_ns <= last.stamp_ns:
            return None
        dt = seconds(stamp_ns - last.stamp_ns)
        v, w = last.v_m_s, last.w_rad_s
        s, a = v * dt, w * dt
        f, g, df, dg = _arc_coefficients(a)
        delta = Pose2(s * f, s * g, a)
        sigma_v, sigma_w = self._noise.sigmas(v, w)
        var_s, var_a = (dt * sigma_v) ** 2, (dt * sigma_w) ** 2
        j1, j2 = s * df, s * dg  # the rotation column of J; the distance column is (f, g, 0)
        lateral = (dt * self._noise.lateral_std_m_s) ** 2
        cov = np.array(
            [
                [var_s * f * f + var_a * j1 * j1, var_s * f * g + var_a * j1 * j2, var_a * j1],
                [
                    var_s * f * g + var_a * j1 * j2,
                    var_s * g * g + var_a * j2 * j2 + lateral,
                    var_a * j2,
                ],
                [var_a * j1, var_a * j2, var_a],
            ]
        )
        if last.cov_per_s is not None:
            cov = last.cov_per_s * dt
        self._pose = self._pose @ delta
        self._last = replace(last, stamp_ns=stamp_ns)
        return OdometryStep(stamp_ns, last.stamp_ns, delta, cov, self._pose)

    def step(self, sample: VelocitySample) -> OdometryStep | None:
        """Consume one velocity sample; returns the step that ends at its stamp, if any."""
        if not (math.isfinite(sample.v_m_s) and math.isfinite(sample.w_rad_s)):
            raise InputError(
                f"velocity sample at stamp {sample.stamp_ns} ns is not finite "
                f"(v={sample.v_m_s}, w={sample.w_rad_s})"
            )
        if self._last is not None and sample.stamp_ns < self._last.stamp_ns:
            raise InputError(
                f"velocity samples go back in time: {sample.stamp_ns} ns after "
                f"{self._last.stamp_ns} ns"
            )
        out = self.advance(sample.stamp_ns)
        self._last = sample
        return out

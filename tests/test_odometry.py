"""Odometry: exact integration and first-order covariance against Monte Carlo and finite
differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinslam.frontend.errors import InputError
from twinslam.frontend.noise import VelocityNoise, WheelNoise
from twinslam.frontend.odometry import (
    VelocityOdometry,
    WheelOdometry,
    increment_jacobian,
)
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, Twist2D, integrate_twist
from twinslam.frontend.types import VelocitySample, WheelSample

ROBOT = RobotDescription()


def _increment(s: float, a: float) -> np.ndarray:
    return integrate_twist(Twist2D(a, s, 0.0)).as_array()


@pytest.mark.parametrize(("s", "a"), [(0.3, 0.0), (0.3, 1e-8), (0.2, 0.7), (-0.1, -2.0), (0, 1)])
def test_increment_jacobian_matches_finite_differences(s: float, a: float) -> None:
    h = 1e-5
    numeric = np.column_stack(
        [
            (_increment(s + h, a) - _increment(s - h, a)) / (2 * h),
            (_increment(s, a + h) - _increment(s, a - h)) / (2 * h),
        ]
    )
    assert increment_jacobian(s, a) == pytest.approx(numeric, abs=1e-7)


def test_wheel_odometry_integrates_a_circle_exactly() -> None:
    odo = WheelOdometry(ROBOT, WheelNoise(), Pose2(1.0, 2.0, 0.5))
    assert odo.step(WheelSample(0, 0.0, 0.0)) is None
    drive = ROBOT.drive()
    # constant wheel rates: the path is a circle; integrating in 100 steps or 1 is the same
    left, right = 3.0, 5.0
    for k in range(1, 101):
        step = odo.step(WheelSample(k * 10_000_000, left * k / 100, right * k / 100))
        assert step is not None
    one_shot = drive.forward(Pose2(1.0, 2.0, 0.5), left, right)
    assert odo.pose.as_array() == pytest.approx(one_shot.as_array(), abs=1e-12)


def test_wheel_odometry_covariance_matches_monte_carlo() -> None:
    noise = WheelNoise(slip_fraction_std=0.05, increment_floor_rad=1e-3)
    dl, dr = 2.0, 3.5
    odo = WheelOdometry(ROBOT, noise)
    odo.step(WheelSample(0, 0.0, 0.0))
    step = odo.step(WheelSample(100_000_000, dl, dr))
    assert step is not None
    rng = np.random.default_rng(7)
    wheels = rng.multivariate_normal([dl, dr], noise.increment_cov(dl, dr), size=40_000)
    drive = ROBOT.drive()
    deltas = np.array([drive.forward(Pose2.identity(), a, b).as_array() for a, b in wheels])
    mc = np.cov(deltas.T)
    # first-order propagation is within Monte Carlo error for noise this small
    assert step.cov == pytest.approx(mc, rel=0.05, abs=1e-9)
    assert np.all(np.linalg.eigvalsh(step.cov) > 0)


def test_stationary_robot_keeps_a_positive_definite_covariance() -> None:
    odo = WheelOdometry(ROBOT, WheelNoise())
    odo.step(WheelSample(0, 1.0, 1.0))
    step = odo.step(WheelSample(1, 1.0, 1.0))
    assert step is not None
    assert np.linalg.eigvalsh(step.cov)[0] > 0


def test_wheel_odometry_rejects_bad_samples_without_changing_state() -> None:
    odo = WheelOdometry(ROBOT, WheelNoise())
    odo.step(WheelSample(100, 0.0, 0.0))
    with pytest.raises(InputError, match="non-finite"):
        odo.step(WheelSample(200, math.nan, 0.0))
    with pytest.raises(InputError, match="back in time"):
        odo.step(WheelSample(50, 0.1, 0.1))


def test_velocity_odometry_holds_the_last_command_through_gaps() -> None:
    odo = VelocityOdometry(VelocityNoise(), Pose2.identity())
    assert odo.step(VelocitySample(0, 0.2, 0.0)) is None
    step = odo.step(VelocitySample(1_400_000_000, 0.0, 0.0))  # a 1.4 s logging gap
    assert step is not None
    assert step.delta.x == pytest.approx(0.28)
    assert step.cov[0, 0] == pytest.approx((1.4 * (0.1 * 0.2 + 0.005)) ** 2)


def test_velocity_odometry_covariance_matches_monte_carlo() -> None:
    noise = VelocityNoise()
    v, w, dt = 0.3, 0.8, 0.5
    odo = VelocityOdometry(noise)
    odo.step(VelocitySample(0, v, w))
    step = odo.advance(500_000_000)
    assert step is not None
    rng = np.random.default_rng(3)
    vw = rng.multivariate_normal([v, w], noise.velocity_cov(v, w), size=40_000)
    deltas = np.array([_increment(a * dt, b * dt) for a, b in vw])
    deltas[:, 1] += rng.normal(0.0, dt * noise.lateral_std_m_s, len(deltas))  # sideways skid
    assert step.cov == pytest.approx(np.cov(deltas.T), rel=0.06, abs=1e-9)


@pytest.mark.parametrize(("v", "w", "dt"), [(0.2, 0.0, 0.015), (0.1, 0.8, 0.5), (0.0, -0.3, 1.4)])
def test_velocity_odometry_step_is_the_exponential_and_the_jacobian_sandwich(
    v: float, w: float, dt: float
) -> None:
    """The scalar write-out of a velocity step equals its matrix definition: ``delta`` is the
    SE(2) exponential of the arc and ``cov = J diag(dt^2 sigma^2) J^T + lateral`` with ``J``
    from :func:`increment_jacobian`."""
    noise = VelocityNoise(a1=0.1, a2=0.3, a3=1.9, a4=1.0, v_floor_m_s=0.05, lateral_std_m_s=0.02)
    odo = VelocityOdometry(noise, Pose2(1.0, 2.0, 0.5))
    odo.step(VelocitySample(0, v, w))
    step = odo.step(VelocitySample(int(dt * 1e9), 0.0, 0.0))
    assert step is not None
    s, a = v * dt, w * dt
    expected = integrate_twist(Twist2D(a, s, 0.0))
    np.testing.assert_allclose(step.delta.as_array(), expected.as_array(), atol=1e-15)
    j = increment_jacobian(s, a)
    cov = j @ (dt * dt * noise.velocity_cov(v, w)) @ j.T
    cov[1, 1] += (dt * noise.lateral_std_m_s) ** 2
    np.testing.assert_allclose(step.cov, cov, rtol=1e-13, atol=1e-18)
    assert odo.pose == Pose2(1.0, 2.0, 0.5) @ step.delta

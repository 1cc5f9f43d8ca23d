"""Differential-drive kinematics, encoders and TurtleBot3 motor conventions."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from twinslam.frontend.diffdrive import (
    TB3_MOTOR_CMD_MAX,
    DiffDrive,
    motor_command,
    motor_rate,
)
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, Twist2D

TB3 = DiffDrive()


def test_turtlebot3_burger_defaults() -> None:
    robot = RobotDescription()
    assert (robot.wheel_radius_m, robot.track_width_m, robot.ticks_per_rev) == (0.033, 0.16, 4096)
    assert robot.collision_radius_m == 0.11
    assert (robot.lidar_mount.x, robot.lidar_mount.y, robot.lidar_mount.theta) == (-0.032, 0, 0)


def test_forward_kinematics_reference_values() -> None:
    # Both wheels one full turn: straight 2 pi r.
    straight = TB3.twist_from_wheels(2 * math.pi, 2 * math.pi)
    expected = (0.0, 2 * math.pi * 0.033, 0.0)
    assert (straight.omega, straight.vx, straight.vy) == pytest.approx(expected)
    # Opposite turns: rotation in place by 2 r phi / D.
    spin = TB3.twist_from_wheels(-1.0, 1.0)
    assert (spin.omega, spin.vx) == pytest.approx((2 * 0.033 / 0.16, 0.0))
    # A quarter turn about the left wheel: right wheel travels pi D / 2.
    phi = (math.pi * 0.16 / 2) / 0.033
    end = TB3.forward(Pose2.identity(), 0.0, phi)
    assert (end.x, end.y, end.theta) == pytest.approx((0.08, 0.08, math.pi / 2))


def test_inverse_kinematics_reference_values() -> None:
    w = TB3.wheels_from_twist(Twist2D(1.0, 0.0))
    assert (w.left, w.right) == pytest.approx((-0.08 / 0.033, 0.08 / 0.033))
    w = TB3.wheels_from_twist(Twist2D(0.0, 0.22))
    assert (w.left, w.right) == pytest.approx((0.22 / 0.033, 0.22 / 0.033))


def test_sideways_twist_is_refused() -> None:
    with pytest.raises(InputError, match="sideways"):
        TB3.wheels_from_twist(Twist2D(0.0, 0.1, 0.05))


@given(st.floats(-3.0, 3.0), st.floats(-0.5, 0.5))
def test_inverse_then_forward_round_trip(omega: float, vx: float) -> None:
    wheels = TB3.wheels_from_twist(Twist2D(omega, vx))
    back = TB3.twist_from_wheels(wheels.left, wheels.right)
    assert (back.omega, back.vx, back.vy) == pytest.approx((omega, vx, 0.0), abs=1e-12)


@given(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0))
def test_forward_then_inverse_round_trip(left: float, right: float) -> None:
    wheels = TB3.wheels_from_twist(TB3.twist_from_wheels(left, right))
    assert (wheels.left, wheels.right) == pytest.approx((left, right), abs=1e-9)


def test_encoder_ticks() -> None:
    assert TB3.ticks_to_rad(4096) == pytest.approx(2 * math.pi)
    assert TB3.ticks_to_rad(-1024) == pytest.approx(-math.pi / 2)
    assert TB3.rad_to_ticks(math.pi) == 2048
    assert TB3.rad_to_ticks(-1e-9) == -1  # quantisation floors


@given(st.integers(-10**6, 10**6))
def test_ticks_round_trip(ticks: int) -> None:
    assert TB3.rad_to_ticks(TB3.ticks_to_rad(ticks) + 1e-9) == ticks


def test_motor_command_conventions() -> None:
    assert motor_command(0.024 * 10.9) == 10  # truncation toward zero
    assert motor_command(-0.024 * 10.9) == -10
    assert motor_command(100.0) == TB3_MOTOR_CMD_MAX  # saturation
    assert motor_command(-100.0) == -TB3_MOTOR_CMD_MAX
    assert motor_rate(265) == pytest.approx(6.36)
    assert motor_rate(1000) == pytest.approx(6.36)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"wheel_radius_m": -0.01}, "wheel_radius_m"),
        ({"track_width_m": 0.0}, "track_width_m"),
        ({"ticks_per_rev": 0}, "ticks_per_rev"),
    ],
)
def test_bad_geometry_names_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        DiffDrive(**kwargs)  # type: ignore[arg-type]

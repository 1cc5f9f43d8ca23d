"""Differential-drive kinematics and the TurtleBot3 motor conventions.

Model (Lynch & Park, *Modern Robotics*, section 13.3.2, planar diff drive with the body frame at
the axle centre, x forward): for wheel angle increments ``dphi_l``, ``dphi_r`` [rad] the body
increment is ``dtheta = r (dphi_r - dphi_l) / D`` and ``dx = r (dphi_r + dphi_l) / 2``,
``dy = 0`` (``r`` wheel radius, ``D`` track width).  The inverse maps a twist to wheel rates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from twinslam.frontend.checks import require_positive
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.se2 import Pose2, Twist2D, integrate_twist

#: TurtleBot3 Burger defaults (ROBOTIS e-Manual, "Specifications", and turtlebot3 burger.yaml).
TB3_WHEEL_RADIUS_M = 0.033
TB3_TRACK_WIDTH_M = 0.160
TB3_TICKS_PER_REV = 4096
TB3_COLLISION_RADIUS_M = 0.11
TB3_LIDAR_X_M = -0.032
#: Motor command unit: one unit of a Dynamixel velocity command is 0.024 rad/s (0.229 rpm).
TB3_MOTOR_CMD_RAD_S = 0.024
TB3_MOTOR_CMD_MAX = 265

#: A sideways twist component below this is treated as zero by the inverse kinematics [m/s].
_LATERAL_TOLERANCE = 1e-12


@dataclass(frozen=True, slots=True)
class WheelVelocities:
    """Wheel angular rates [rad/s] (or wheel angle increments [rad])."""

    left: float
    right: float


@dataclass(frozen=True, slots=True)
class DiffDrive:
    """Kinematics of a differential-drive base.

    ``wheel_radius_m`` and ``track_width_m`` (wheel separation) must be positive.
    """

    wheel_radius_m: float = TB3_WHEEL_RADIUS_M
    track_width_m: float = TB3_TRACK_WIDTH_M
    ticks_per_rev: int = TB3_TICKS_PER_REV

    def __post_init__(self) -> None:
        require_positive(
            "DiffDrive", wheel_radius_m=self.wheel_radius_m, track_width_m=self.track_width_m
        )
        if not (isinstance(self.ticks_per_rev, int) and self.ticks_per_rev > 0):
            raise ConfigError(
                f"DiffDrive.ticks_per_rev must be a positive integer, got {self.ticks_per_rev!r}"
            )

    # forward kinematics -------------------------------------------------------------------
    def twist_from_wheels(self, d_left_rad: float, d_right_rad: float) -> Twist2D:
        """Body twist (an increment if the inputs are increments) from wheel rotations."""
        r, d = self.wheel_radius_m, self.track_width_m
        return Twist2D(
            omega=r * (d_right_rad - d_left_rad) / d,
            vx=r * (d_right_rad + d_left_rad) / 2.0,
            vy=0.0,
        )

    def forward(self, pose: Pose2, d_left_rad: float, d_right_rad: float) -> Pose2:
        """The new pose after the wheels turn by the given increments (exact arc integration)."""
        return pose @ integrate_twist(self.twist_from_wheels(d_left_rad, d_right_rad))

    # inverse kinematics -------------------------------------------------------------------
    def wheels_from_twist(self, twist: Twist2D) -> WheelVelocities:
        """Wheel rates that realise ``twist``; a diff drive cannot move sideways."""
        if abs(twist.vy) > _LATERAL_TOLERANCE:
            raise InputError(
                f"a differential drive cannot follow a twist with a sideways component "
                f"(vy = {twist.vy} m/s); only vx and omega are achievable"
            )
        r, d = self.wheel_radius_m, self.track_width_m
        return WheelVelocities(
            left=(twist.vx - 0.5 * d * twist.omega) / r,
            right=(twist.vx + 0.5 * d * twist.omega) / r,
        )

    # encoders -----------------------------------------------------------------------------
    def ticks_to_rad(self, ticks: int | float) -> float:
        """Encoder ticks to wheel angle [rad]."""
        return 2.0 * math.pi * float(ticks) / self.ticks_per_rev

    def rad_to_ticks(self, angle_rad: float) -> int:
        """Wheel angle [rad] to the encoder count a quantising encoder reports (floor)."""
        return math.floor(angle_rad * self.ticks_per_rev / (2.0 * math.pi))


def motor_command(wheel_rate_rad_s: float) -> int:
    """TurtleBot3 motor command for a wheel rate: units of 0.024 rad/s, truncated toward zero,
    saturated at +/-265."""
    units = math.trunc(wheel_rate_rad_s / TB3_MOTOR_CMD_RAD_S)
    return max(-TB3_MOTOR_CMD_MAX, min(TB3_MOTOR_CMD_MAX, units))


def motor_rate(command: int) -> float:
    """Wheel rate [rad/s] that a TurtleBot3 motor command asks for."""
    clipped = max(-TB3_MOTOR_CMD_MAX, min(TB3_MOTOR_CMD_MAX, int(command)))
    return clipped * TB3_MOTOR_CMD_RAD_S

"""What drives the simulated robot: the command sources' parameters and the motors' limits.

:class:`CommandConfig` chooses the command source (a constant twist, a twist sequence, waypoints
or wall following) and holds the parameters of each; :class:`DriveConfig` is how wheel-rate
commands reach the motors.  The sources themselves are :mod:`twinslam.sim.commands` and
:mod:`twinslam.sim.wall_follower`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from twinslam.frontend.checks import require_finite, require_nonnegative, require_positive
from twinslam.frontend.diffdrive import TB3_MOTOR_CMD_MAX, TB3_MOTOR_CMD_RAD_S
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.types import FloatArray


@dataclass(frozen=True, slots=True)
class ConstantTwist:
    """Drive with one body twist for the whole run."""

    vx_m_s: float = 0.1
    omega_rad_s: float = 0.0

    def __post_init__(self) -> None:
        require_finite("", vx_m_s=self.vx_m_s, omega_rad_s=self.omega_rad_s)


@dataclass(frozen=True, slots=True)
class TwistSequence:
    """Hold twist ``i`` (``vx_m_s[i]``, ``omega_rad_s[i]``) for ``durations_s[i]`` seconds, in
    order; after the last one stop, or start over if ``repeat``."""

    durations_s: tuple[float, ...] = ()
    vx_m_s: tuple[float, ...] = ()
    omega_rad_s: tuple[float, ...] = ()
    repeat: bool = False

    def __post_init__(self) -> None:
        n = len(self.durations_s)
        if len(self.vx_m_s) != n or len(self.omega_rad_s) != n:
            raise ConfigError(
                f"durations_s, vx_m_s and omega_rad_s must have equal lengths, got "
                f"{n}, {len(self.vx_m_s)}, {len(self.omega_rad_s)}"
            )
        for i, d in enumerate(self.durations_s):
            duration: dict[str, Any] = {f"durations_s[{i}]": d}
            require_positive("", **duration)
        for name in ("vx_m_s", "omega_rad_s"):
            if not all(math.isfinite(v) for v in getattr(self, name)):
                raise ConfigError(f"{name} must be finite")


@dataclass(frozen=True, slots=True)
class WaypointFollower:
    """Visit the points ``(x_m[i], y_m[i])`` in order, ``laps`` times, then stop.

    Turn-then-go with pure pursuit (Coulter 1992): with ``e`` the bearing of the target in the
    body frame and ``d`` its distance, the robot turns in place (``v = 0``,
    ``omega = clip(turn_gain e)``) once ``|e| > turn_in_place_rad``, until ``|e| < align_rad``;
    otherwise it drives at ``v = speed_m_s`` on the arc through the target, curvature
    ``kappa = 2 sin(e) / d``, so ``omega = v kappa`` (clipped to ``max_omega_rad_s``).  A target
    closer than ``tolerance_m`` counts as reached.  Twists are diff-drive feasible by
    construction (``vy = 0``).
    """

    x_m: tuple[float, ...] = ()
    y_m: tuple[float, ...] = ()
    speed_m_s: float = 0.15
    max_omega_rad_s: float = 1.0
    turn_gain: float = 2.0
    turn_in_place_rad: float = 0.6
    align_rad: float = 0.03
    tolerance_m: float = 0.05
    laps: int = 1

    def __post_init__(self) -> None:
        if len(self.x_m) != len(self.y_m):
            raise ConfigError(f"y_m has {len(self.y_m)} entries but x_m has {len(self.x_m)}")
        if not all(math.isfinite(v) for v in (*self.x_m, *self.y_m)):
            raise ConfigError("waypoints must be finite")
        require_positive(
            "",
            speed_m_s=self.speed_m_s,
            max_omega_rad_s=self.max_omega_rad_s,
            turn_gain=self.turn_gain,
            turn_in_place_rad=self.turn_in_place_rad,
            align_rad=self.align_rad,
            tolerance_m=self.tolerance_m,
        )
        if self.laps < 1:
            raise ConfigError(f"laps must be >= 1, got {self.laps}")

    def points(self) -> FloatArray:
        return np.column_stack([np.array(self.x_m, dtype=np.float64),
                                np.array(self.y_m, dtype=np.float64)]).reshape(-1, 2)


@dataclass(frozen=True, slots=True)
class WallFollowing:
    """Follow the wall on the left and turn left at every opening wide enough
    (:class:`twinslam.sim.wall_follower.WallFollower`, the states of a corridor navigator).

    - ``speed_m_s`` going straight, ``slow_speed_m_s`` once anything ahead is nearer than
      ``slow_distance_m``; nearer than ``stop_distance_m`` the robot turns away in place.
    - ``wall_distance_m``: the distance kept from the left wall; ``distance_gain`` [rad/m]
      and ``heading_gain`` [1/s] steer towards it and parallel to the wall.
    - ``reorient_rad``: off parallel by more than this, the robot stops and turns in place
      until within ``align_rad``.
    - ``opening_range_m``: the left side is open where the beam square to the left reaches
      farther than this; an open stretch at least ``opening_min_width_m`` long is an opening to
      turn into (narrower gaps, such as doors, are passed); the robot then turns left by 90
      degrees in place at ``turn_omega_rad_s`` and drives on until the left wall is back.
    - ``laps``: the run stops after this many left turns divided by four (a rectangular
      loop), or at the scenario's end.
    """

    speed_m_s: float = 0.4
    slow_speed_m_s: float = 0.1
    slow_distance_m: float = 0.6
    stop_distance_m: float = 0.35
    wall_distance_m: float = 1.0
    distance_gain: float = 0.5
    heading_gain: float = 1.5
    reorient_rad: float = math.radians(15.0)
    align_rad: float = math.radians(2.0)
    max_omega_rad_s: float = 0.6
    turn_omega_rad_s: float = 0.5
    opening_range_m: float = 2.5
    opening_min_width_m: float = 1.0
    laps: int = 2

    def __post_init__(self) -> None:
        require_positive(
            "",
            speed_m_s=self.speed_m_s,
            slow_speed_m_s=self.slow_speed_m_s,
            slow_distance_m=self.slow_distance_m,
            stop_distance_m=self.stop_distance_m,
            wall_distance_m=self.wall_distance_m,
            reorient_rad=self.reorient_rad,
            align_rad=self.align_rad,
            max_omega_rad_s=self.max_omega_rad_s,
            turn_omega_rad_s=self.turn_omega_rad_s,
            opening_range_m=self.opening_range_m,
            opening_min_width_m=self.opening_min_width_m,
        )
        require_nonnegative("", distance_gain=self.distance_gain, heading_gain=self.heading_gain)
        if self.laps < 1:
            raise ConfigError(f"laps must be >= 1, got {self.laps}")


@dataclass(frozen=True, slots=True)
class CommandConfig:
    """Which command source drives the robot, and the parameters of each source."""

    source: Literal["constant", "sequence", "waypoints", "wall_following"] = "constant"
    constant: ConstantTwist = field(default_factory=ConstantTwist)
    sequence: TwistSequence = field(default_factory=TwistSequence)
    waypoints: WaypointFollower = field(default_factory=WaypointFollower)
    wall_following: WallFollowing = field(default_factory=WallFollowing)

    def __post_init__(self) -> None:
        if self.source == "sequence" and not self.sequence.durations_s:
            raise ConfigError("sequence: source 'sequence' needs at least one twist")
        if self.source == "waypoints" and not self.waypoints.x_m:
            raise ConfigError("waypoints: source 'waypoints' needs at least one waypoint")


@dataclass(frozen=True, slots=True)
class DriveConfig:
    """How wheel-rate commands reach the motors.

    ``max_wheel_rate_rad_s``: commands beyond it are scaled down, both wheels by one factor so
    the path's curvature is kept (TurtleBot3 Burger: 265 units of 0.024 rad/s = 6.36 rad/s).
    ``motor_commands``: pass each rate through the TurtleBot3 motor-command conventions
    (:func:`twinslam.frontend.diffdrive.motor_command`: 0.024 rad/s units, truncation toward
    zero, saturation at +/-265) as the real robot's ``turtle_control`` does.
    """

    max_wheel_rate_rad_s: float = TB3_MOTOR_CMD_MAX * TB3_MOTOR_CMD_RAD_S
    motor_commands: bool = False

    def __post_init__(self) -> None:
        require_positive("", max_wheel_rate_rad_s=self.max_wheel_rate_rad_s)

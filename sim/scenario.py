"""What a simulated run is made of: the world, the robot, its commands, sensors and noise.

Everything is a frozen dataclass with defaults in code.  A scenario file is ROS 2 parameter
YAML (one node, ``ros__parameters``) whose keys mirror these dataclasses, for example::

    twinslam_sim:
      ros__parameters:
        name: basic
        start: [-0.5, 0.7, 1.28]          # x [m], y [m], theta [rad] in the world (map) frame
        duration_s: 90.0
        world:
          arena: {x_length_m: 5.0, y_length_m: 5.0}
          cylinders: {x_m: [-0.5, 0.8, 0.4], y_m: [-0.7, -0.8, 0.8], radius_m: [0.038]}
        command:
          source: waypoints
          waypoints: {x_m: [...], y_m: [...]}
        noise: {slip: {slip_fraction_std: 0.03}}

ROS 2 parameters hold arrays of scalars, not lists of mappings, so cylinders, twist sequences
and waypoints are parallel arrays (as nusim's ``obstacles.x`` / ``obstacles.y``).  Every error
names the file and the field (:func:`twinslam.frontend.config.build`).

The world frame is the map frame of REP 105; the arena is the axis-aligned rectangle of inner
size ``x_length_m`` by ``y_length_m`` centred at ``(center_x_m, center_y_m)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from twinslam.frontend.checks import require_finite, require_nonnegative, require_positive
from twinslam.frontend.config import build, dump_parameters, load_parameters, to_dict
from twinslam.frontend.diffdrive import TB3_MOTOR_CMD_MAX, TB3_MOTOR_CMD_RAD_S
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.noise import RangeBearingNoise, WheelNoise
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray, IntArray
from twinslam.sim.events import EventsConfig

#: The node name written into scenario files (any single node name is accepted on reading).
NODE = "twinslam_sim"


def _positive(owner: str, **values: float) -> None:
    checked: dict[str, Any] = dict(values)
    require_positive(owner.rstrip("."), **checked)


def _nonnegative(owner: str, **values: float) -> None:
    checked: dict[str, Any] = dict(values)
    require_nonnegative(owner.rstrip("."), **checked)


# --------------------------------------------------------------------------------------------
# world
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Arena:
    """Rectangular walls: inner size ``x_length_m`` x ``y_length_m`` around the centre.

    The inner faces of the walls are what the lidar sees and the robot bumps into;
    ``wall_thickness_m`` only matters for drawing.
    """

    x_length_m: float = 5.0
    y_length_m: float = 5.0
    center_x_m: float = 0.0
    center_y_m: float = 0.0
    wall_thickness_m: float = 0.1

    def __post_init__(self) -> None:
        _positive("", x_length_m=self.x_length_m, y_length_m=self.y_length_m)
        _nonnegative("", wall_thickness_m=self.wall_thickness_m)
        require_finite("", center_x_m=self.center_x_m, center_y_m=self.center_y_m)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Inner faces ``(x_min, x_max, y_min, y_max)`` [m]."""
        hx, hy = 0.5 * self.x_length_m, 0.5 * self.y_length_m
        cx, cy = self.center_x_m, self.center_y_m
        return (cx - hx, cx + hx, cy - hy, cy + hy)

    def wall_segments(self) -> FloatArray:
        """The four inner wall faces as segments ``(4, 2, 2)``: ``[i] = [[x0, y0], [x1, y1]]``."""
        x0, x1, y0, y1 = self.bounds
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)


@dataclass(frozen=True, slots=True)
class Cylinders:
    """Cylindrical obstacles (the landmarks) as parallel arrays.

    ``ids`` default to ``0..n-1``; ``radius_m`` of length 1 applies to every cylinder.
    """

    x_m: tuple[float, ...] = ()
    y_m: tuple[float, ...] = ()
    radius_m: tuple[float, ...] = ()
    ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.x_m)
        if len(self.y_m) != n:
            raise ConfigError(f"y_m has {len(self.y_m)} entries but x_m has {n}")
        radii = self.radius_m
        if len(radii) == 1 and n != 1:
            radii = radii * n
            object.__setattr__(self, "radius_m", radii)
        if len(radii) != n:
            raise ConfigError(f"radius_m has {len(radii)} entries but x_m has {n} (give 1 or {n})")
        ids = self.ids or tuple(range(n))
        object.__setattr__(self, "ids", ids)
        if len(ids) != n:
            raise ConfigError(f"ids has {len(ids)} entries but x_m has {n}")
        if len(set(ids)) != n:
            raise ConfigError(f"ids must be unique, got {list(ids)}")
        for i, (x, y, r) in enumerate(zip(self.x_m, self.y_m, radii, strict=True)):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ConfigError(f"cylinder {i} (id {ids[i]}) has a non-finite centre")
            _positive("", **{f"radius_m[{i}]": r})
        if n > 1:
            centres, sizes = self.centers(), np.array(radii, dtype=np.float64)
            gap = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
            gap -= sizes[:, None] + sizes[None, :]
            gap[np.tril_indices(n)] = np.inf
            if np.any(gap < 0):
                i, j = (int(k) for k in np.unravel_index(int(np.argmin(gap)), gap.shape))
                raise ConfigError(
                    f"cylinder {j} (id {ids[j]}) at ({self.x_m[j]}, {self.y_m[j]}) overlaps "
                    f"cylinder {i} (id {ids[i]}) at ({self.x_m[i]}, {self.y_m[i]})"
                )

    def __len__(self) -> int:
        return len(self.x_m)

    def centers(self) -> FloatArray:
        """Centres ``(n, 2)`` [m] in the world frame."""
        return np.column_stack([np.array(self.x_m, dtype=np.float64),
                                np.array(self.y_m, dtype=np.float64)]).reshape(-1, 2)

    def radii(self) -> FloatArray:
        return np.array(self.radius_m, dtype=np.float64)

    def id_array(self) -> IntArray:
        return np.array(self.ids, dtype=np.int64)


@dataclass(frozen=True, slots=True)
class WallRings:
    """Walls as closed polygons ("rings"), vertices as parallel arrays: vertex ``i`` at
    ``(x_m[i], y_m[i])`` belongs to ring ``ring[i]``; a ring's vertices are consecutive and it
    closes from its last vertex back to its first.  Ring 0 is the outer boundary (free space
    inside it), every other ring a solid block (free space outside it), as the rooms and
    pillars of a building.  With rings given they, not the arena's rectangle, are the walls
    the lidar sees and the robot bumps into; the arena must then enclose them.
    """

    x_m: tuple[float, ...] = ()
    y_m: tuple[float, ...] = ()
    ring: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.x_m)
        if len(self.y_m) != n or len(self.ring) != n:
            raise ConfigError(
                f"x_m, y_m and ring must have equal lengths, got {n}, {len(self.y_m)}, "
                f"{len(self.ring)}"
            )
        if not all(math.isfinite(v) for v in (*self.x_m, *self.y_m)):
            raise ConfigError("x_m and y_m must be finite")
        steps = np.diff(np.array(self.ring, dtype=np.int64))
        if n and (self.ring[0] != 0 or not np.isin(steps, (0, 1)).all()):
            raise ConfigError("ring: vertices must be grouped by ring, numbered 0, 1, 2, ...")
        for r in sorted(set(self.ring)):
            if self.ring.count(r) < 3:
                raise ConfigError(f"ring {r} has {self.ring.count(r)} vertices (at least 3)")

    def __bool__(self) -> bool:
        return len(self.x_m) > 0

    def polygons(self) -> list[FloatArray]:
        """Each ring's ``(k, 2)`` vertices, ring 0 first."""
        xy = np.column_stack([np.array(self.x_m, dtype=np.float64),
                              np.array(self.y_m, dtype=np.float64)]).reshape(-1, 2)
        ring = np.array(self.ring, dtype=np.int64)
        return [xy[ring == r] for r in range(int(ring.max()) + 1)] if len(ring) else []

    def segments(self) -> FloatArray:
        """Every wall of every ring as ``(s, 2, 2)`` segments."""
        out = [np.stack([p, np.roll(p, -1, axis=0)], axis=1) for p in self.polygons()]
        return np.concatenate(out) if out else np.zeros((0, 2, 2))


@dataclass(frozen=True, slots=True)
class World:
    """The arena's walls (or, when given, the wall rings inside it) and the cylinders inside
    (all wholly inside the arena)."""

    arena: Arena = field(default_factory=Arena)
    cylinders: Cylinders = field(default_factory=Cylinders)
    walls: WallRings = field(default_factory=WallRings)

    def wall_segments(self) -> FloatArray:
        """The walls the lidar sees: the rings' where given, else the arena's four."""
        return self.walls.segments() if self.walls else self.arena.wall_segments()

    def __post_init__(self) -> None:
        x0, x1, y0, y1 = self.arena.bounds
        c = self.cylinders
        for i, (x, y, r) in enumerate(zip(c.x_m, c.y_m, c.radius_m, strict=True)):
            if not (x - r > x0 and x + r < x1 and y - r > y0 and y + r < y1):
                raise ConfigError(
                    f"cylinders: cylinder {i} (id {c.ids[i]}) at ({x}, {y}) with radius {r} m "
                    f"is not inside the arena x in [{x0}, {x1}], y in [{y0}, {y1}]"
                )


# --------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------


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
            _positive("", **{f"durations_s[{i}]": d})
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
        _positive(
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
        _positive(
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
        _nonnegative("", distance_gain=self.distance_gain, heading_gain=self.heading_gain)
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
        _positive("", max_wheel_rate_rad_s=self.max_wheel_rate_rad_s)


# --------------------------------------------------------------------------------------------
# sensors, noise, rates
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LidarConfig:
    """A planar scanning lidar in the ``base_scan`` frame (TurtleBot3 LDS-01 defaults).

    Beam ``i`` points at ``angle_min_rad + i angle_increment_rad``.  A reading outside
    ``[range_min_m, range_max_m]`` (or no hit) is a no-return: ``0.0`` for ``no_return: zero``
    (what the LDS-01 driver publishes) or, for ``no_return: inf``, ``+inf`` beyond range and
    ``-inf`` too close (REP 117).  Readings are rounded to ``range_resolution_m`` when
    :attr:`SimNoise.lidar_quantisation` is on.  With ``sweep_motion`` each beam is cast from
    the pose at its own time ``stamp + i / (rate_hz beams)`` within the sweep (the scan's stamp
    is the first beam's time, as in sensor_msgs/LaserScan); otherwise all beams are cast from
    the pose at the stamp.  The range noise is :attr:`SimNoise.lidar_range_std_m`.
    """

    enabled: bool = True
    beams: int = 360
    angle_min_rad: float = 0.0
    angle_increment_rad: float = math.radians(1.0)
    range_min_m: float = 0.12
    range_max_m: float = 3.5
    range_resolution_m: float = 0.001
    no_return: Literal["zero", "inf"] = "zero"
    sweep_motion: bool = False
    rate_hz: float = 5.0

    def __post_init__(self) -> None:
        if self.beams < 1:
            raise ConfigError(f"beams must be >= 1, got {self.beams}")
        _positive(
            "",
            angle_increment_rad=self.angle_increment_rad,
            range_max_m=self.range_max_m,
            range_resolution_m=self.range_resolution_m,
            rate_hz=self.rate_hz,
        )
        _nonnegative("", range_min_m=self.range_min_m)
        if not math.isfinite(self.angle_min_rad):
            raise ConfigError("angle_min_rad must be finite")
        if self.range_min_m >= self.range_max_m:
            raise ConfigError(
                f"range_min_m ({self.range_min_m}) must be below range_max_m ({self.range_max_m})"
            )

    @property
    def no_return_value(self) -> float:
        """The value of a beam without a return beyond range (``0.0`` or ``+inf``)."""
        return 0.0 if self.no_return == "zero" else math.inf

    @property
    def too_close_value(self) -> float:
        """The value of a return closer than ``range_min_m`` (``0.0`` or ``-inf``)."""
        return 0.0 if self.no_return == "zero" else -math.inf


@dataclass(frozen=True, slots=True)
class LandmarkSensorConfig:
    """A fake landmark sensor: range and bearing, in the base frame, of the centre of every
    cylinder within ``max_range_m`` of the base, with its true id.  With ``occlusion`` a
    cylinder hidden behind another one (the sight line to its centre crosses the other's
    disc before reaching its own) is not reported.  Noise: :attr:`SimNoise.landmark`."""

    enabled: bool = True
    max_range_m: float = 1.5
    rate_hz: float = 5.0
    occlusion: bool = True

    def __post_init__(self) -> None:
        _positive("", max_range_m=self.max_range_m, rate_hz=self.rate_hz)


@dataclass(frozen=True, slots=True)
class SimNoise:
    """Every random or quantisation effect of the simulator; :meth:`zero` turns all off.

    - ``wheel_rate_std_rad_s``: each encoder period every non-zero commanded wheel rate gets an
      added ``N(0, std^2)`` that holds over the period: real motion, seen by the encoders.
    - ``slip``: each encoder period each wheel's ground motion is ``dphi (1 + e)`` with
      ``e ~ N(0, slip.slip_fraction_std^2)`` while its encoder counts ``dphi`` — exactly the
      model :class:`twinslam.frontend.noise.WheelNoise` states, so the estimators can use this
      object as their odometry noise model.  (``increment_floor_rad`` is not simulated; it is
      the estimators' floor and covers encoder quantisation.)
    - ``encoder_quantisation``: encoders report whole ticks (``RobotDescription.ticks_per_rev``).
    - ``lidar_range_std_m``: Gaussian noise on every lidar range; ``lidar_quantisation``:
      readings rounded to ``LidarConfig.range_resolution_m``.
    - ``landmark``: noise of the fake landmark sensor (``None``: exact measurements).
    """

    wheel_rate_std_rad_s: float = 0.05
    slip: WheelNoise = field(default_factory=lambda: WheelNoise(slip_fraction_std=0.05))
    encoder_quantisation: bool = True
    lidar_range_std_m: float = 0.01
    lidar_quantisation: bool = True
    landmark: RangeBearingNoise | None = field(
        default_factory=lambda: RangeBearingNoise(range_std_m=0.01, bearing_std_rad=0.01)
    )

    def __post_init__(self) -> None:
        _nonnegative(
            "",
            wheel_rate_std_rad_s=self.wheel_rate_std_rad_s,
            lidar_range_std_m=self.lidar_range_std_m,
        )

    @staticmethod
    def zero() -> SimNoise:
        """No noise and no quantisation anywhere: encoders report the exact wheel angles."""
        return SimNoise(
            wheel_rate_std_rad_s=0.0,
            slip=WheelNoise(slip_fraction_std=0.0),
            encoder_quantisation=False,
            lidar_range_std_m=0.0,
            lidar_quantisation=False,
            landmark=None,
        )


@dataclass(frozen=True, slots=True)
class Rates:
    """Physics and encoder/truth rates [Hz]; each must divide ``physics_hz`` evenly.

    Wheel-rate commands are updated once per encoder period (the motor control loop) and held
    over it; physics (motion, slip, collisions) steps at ``physics_hz``.
    """

    physics_hz: float = 200.0
    encoder_hz: float = 50.0
    truth_hz: float = 50.0

    def __post_init__(self) -> None:
        _positive("", physics_hz=self.physics_hz, encoder_hz=self.encoder_hz,
                  truth_hz=self.truth_hz)

    @property
    def physics_step_ns(self) -> int:
        return round(1e9 / self.physics_hz)

    def steps_per(self, rate_hz: float, name: str) -> int:
        """Physics steps per period of ``rate_hz``; raises unless it is a whole number."""
        ratio = self.physics_hz / rate_hz
        steps = round(ratio)
        if steps < 1 or abs(ratio - steps) > 1e-9 * ratio:
            raise ConfigError(
                f"{name} = {rate_hz} Hz must divide rates.physics_hz = {self.physics_hz} Hz "
                f"into a whole number of physics steps"
            )
        return steps


# --------------------------------------------------------------------------------------------
# the scenario
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Scenario:
    """One simulated run's complete, effective configuration (``start`` is ``T_map_base`` at
    time 0; the run lasts ``duration_s``; ``events`` are its unmodelled events,
    :mod:`twinslam.sim.events`)."""

    name: str = "scenario"
    world: World = field(default_factory=World)
    start: Pose2 = field(default_factory=Pose2.identity)
    duration_s: float = 60.0
    command: CommandConfig = field(default_factory=CommandConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    landmark_sensor: LandmarkSensorConfig = field(default_factory=LandmarkSensorConfig)
    noise: SimNoise = field(default_factory=SimNoise)
    rates: Rates = field(default_factory=Rates)
    robot: RobotDescription = field(default_factory=RobotDescription)
    drive: DriveConfig = field(default_factory=DriveConfig)
    events: EventsConfig = field(default_factory=EventsConfig)

    def __post_init__(self) -> None:
        require_positive("", duration_s=self.duration_s)
        rates = self.rates
        rates.steps_per(rates.encoder_hz, "rates.encoder_hz")
        rates.steps_per(rates.truth_hz, "rates.truth_hz")
        rates.steps_per(self.lidar.rate_hz, "lidar.rate_hz")
        rates.steps_per(self.landmark_sensor.rate_hz, "landmark_sensor.rate_hz")
        x0, x1, y0, y1 = self.world.arena.bounds
        rad = self.robot.collision_radius_m
        s = self.start
        if not (x0 + rad <= s.x <= x1 - rad and y0 + rad <= s.y <= y1 - rad):
            raise ConfigError(
                f"start: the robot (radius {rad} m) at ({s.x}, {s.y}) is not inside the arena"
            )
        cyl = self.world.cylinders
        if len(cyl):
            gap = np.hypot(*(cyl.centers() - [s.x, s.y]).T) - cyl.radii() - rad
            if np.any(gap < 0):
                i = int(np.argmin(gap))
                raise ConfigError(
                    f"start: the robot at ({s.x}, {s.y}) overlaps cylinder id {cyl.ids[i]}"
                )
        if self.command.source == "waypoints":
            for i, (x, y) in enumerate(self.command.waypoints.points()):
                if not (x0 < x < x1 and y0 < y < y1):
                    raise ConfigError(
                        f"command.waypoints: waypoint {i} ({x}, {y}) is outside the arena"
                    )

    def with_noise(self, noise: SimNoise) -> Scenario:
        return replace(self, noise=noise)

    def with_duration(self, duration_s: float) -> Scenario:
        return replace(self, duration_s=duration_s)


def shipped_worlds() -> list[str]:
    """Names of the scenarios shipped with the package (``sim/worlds/*.yaml``)."""
    folder = resources.files("twinslam.sim").joinpath("worlds")
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _looks_like_path(name: str) -> bool:
    return name.endswith((".yaml", ".yml")) or "/" in name or "\\" in name


def scenario_from_parameters(params: dict[str, object], source: str) -> Scenario:
    """Build a :class:`Scenario` from a ROS 2 ``ros__parameters`` mapping; errors name
    ``source`` (a file name) and the field."""
    try:
        return build(Scenario, params)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def check_world(name_or_path: str) -> None:
    """Raise the ConfigError :func:`load_scenario` would for a world that does not exist (a
    name that is neither a shipped world nor a file, or a path that is not a file), without
    reading it."""
    if _looks_like_path(name_or_path):
        if not Path(name_or_path).is_file():
            raise ConfigError(f"world {name_or_path}: no such scenario file")
        return
    shipped = resources.files("twinslam.sim").joinpath("worlds", f"{name_or_path}.yaml")
    if not shipped.is_file() and not Path(name_or_path).is_file():
        raise ConfigError(
            f"unknown world '{name_or_path}' (shipped worlds: "
            f"{', '.join(shipped_worlds())}; or give the path of a .yaml scenario file)"
        )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (``"basic"``, ``"landmark_field"``) or a YAML file.

    A string ending in ``.yaml``/``.yml`` or holding a path separator is a path; any other
    string is a shipped world's name first and an existing file's name second.

    A missing ``name`` parameter defaults to the file's stem.  Any problem is one
    :class:`ConfigError` naming the file (or the unknown world) and the field.
    """
    if isinstance(name_or_path, Path) or _looks_like_path(str(name_or_path)):
        path = Path(name_or_path)
        params = load_parameters(path)
        params.setdefault("name", path.stem)
        return scenario_from_parameters(params, str(path))
    name = str(name_or_path)
    resource = resources.files("twinslam.sim").joinpath("worlds", f"{name}.yaml")
    if not resource.is_file():
        if Path(name).is_file():
            return load_scenario(Path(name))
        raise ConfigError(
            f"unknown world '{name}' (shipped worlds: {', '.join(shipped_worlds())}; "
            f"or give the path of a .yaml scenario file)"
        )
    with resources.as_file(resource) as path:
        params = load_parameters(path)
        params.setdefault("name", name)
        return scenario_from_parameters(params, f"world '{name}' ({path})")


def scenario_to_yaml(scenario: Scenario) -> str:
    """The scenario as ROS 2 parameter YAML that :func:`load_scenario` reads back unchanged."""
    return dump_parameters(NODE, to_dict(scenario))

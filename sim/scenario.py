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
size ``x_length_m`` by ``y_length_m`` centred at ``(center_x_m, center_y_m)``.  The world's
dataclasses are :mod:`twinslam.sim.world_config`, the commands' :mod:`twinslam.sim.command_config`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np

from twinslam.frontend.checks import require_nonnegative, require_positive
from twinslam.frontend.config import build, dump_parameters, load_parameters, to_dict
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.noise import RangeBearingNoise, WheelNoise
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2
from twinslam.sim.command_config import CommandConfig, DriveConfig
from twinslam.sim.events import EventsConfig
from twinslam.sim.world_config import World

#: The node name written into scenario files (any single node name is accepted on reading).
NODE = "twinslam_sim"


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
        require_positive(
            "",
            angle_increment_rad=self.angle_increment_rad,
            range_max_m=self.range_max_m,
            range_resolution_m=self.range_resolution_m,
            rate_hz=self.rate_hz,
        )
        require_nonnegative("", range_min_m=self.range_min_m)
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
        require_positive("", max_range_m=self.max_range_m, rate_hz=self.rate_hz)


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
        require_nonnegative(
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
        require_positive("", physics_hz=self.physics_hz, encoder_hz=self.encoder_hz,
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

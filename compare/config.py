"""The configuration of one ``twinslam run``: a tree of frozen dataclasses, defaults in code.

The tree nests every part's own configuration (:class:`DetectorConfig`, :class:`AssociationConfig`,
:class:`EkfConfig`, :class:`GraphConfig`, the simulator's :class:`SimNoise`, the noise models),
so that one YAML file in the ROS 2 parameter style (node ``twinslam``) holds everything a run
depends on, seed included::

    twinslam:
      ros__parameters:
        source: {world: landmark_field}
        sensor: lidar
        association: {policy: mahalanobis}
        seed: 3

:func:`load_config` reads such a file (missing fields keep their defaults, unknown or mistyped
ones are one :class:`ConfigError` naming the file and the field); :func:`config_to_yaml` writes
the effective configuration, which :func:`load_config` reads back to the same object, so that
``twinslam run --config OUT/config.yaml`` reproduces a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from twinslam.ekf.slam import EkfConfig
from twinslam.frontend.association import AssociationConfig
from twinslam.frontend.config import build, dump_parameters, load_parameters, to_dict
from twinslam.frontend.cylinders import DetectorConfig
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.keyframes import KeyframeConfig
from twinslam.frontend.lines import CompassConfig, LineConfig
from twinslam.frontend.noise import RangeBearingNoise, VelocityNoise, WheelNoise
from twinslam.graph.slam import GraphConfig
from twinslam.sim.scenario import SimNoise

NODE = "twinslam"

Sensor = Literal["fake", "lidar"]
BackendName = Literal["odometry", "ekf", "graph"]


@dataclass(frozen=True)
class SourceConfig:
    """Where the recording comes from: exactly one of ``world`` (a shipped world name or a
    scenario YAML path, simulated with the run's seed), ``bag`` (a ROS 2 or ROS 1 bag) or
    ``mrclam`` (an MR.CLAM dataset folder, with ``robot``).

    ``duration_s`` shortens a simulated run; ``scan_topic``, ``odom_topic`` and ``robot_yaml``
    (a TurtleBot3 ``diff_params.yaml``-style robot description) are options of the bag reader.
    """

    world: str | None = None
    duration_s: float | None = None
    bag: str | None = None
    scan_topic: str | None = None
    odom_topic: str | None = None
    robot_yaml: str | None = None
    mrclam: str | None = None
    robot: int | None = None

    def __post_init__(self) -> None:
        given = [k for k in ("world", "bag", "mrclam") if getattr(self, k) is not None]
        if len(given) != 1:
            which = ", ".join(given) if given else "none"
            raise ConfigError(f"source: give exactly one of world, bag, mrclam (got {which})")
        kind = given[0]
        if self.duration_s is not None:
            if kind != "world":
                raise ConfigError("source.duration_s applies to a simulated world only")
            if not (math.isfinite(self.duration_s) and self.duration_s > 0):
                raise ConfigError(f"source.duration_s must be positive, got {self.duration_s!r}")
        bag_only = [k for k in ("scan_topic", "odom_topic", "robot_yaml") if getattr(self, k)]
        if bag_only and kind != "bag":
            raise ConfigError(f"source.{bag_only[0]} applies to a bag source only")
        if kind == "mrclam":
            if self.robot is None:
                raise ConfigError("source.robot: an MR.CLAM source needs a robot number")
            if self.robot < 1:
                raise ConfigError(f"source.robot must be >= 1, got {self.robot}")
        elif self.robot is not None:
            raise ConfigError("source.robot applies to an MR.CLAM source only")

    @property
    def kind(self) -> str:
        return "world" if self.world is not None else "bag" if self.bag is not None else "mrclam"


@dataclass(frozen=True)
class NoiseConfig:
    """Overrides of the noise models.  ``sim`` replaces the simulator's noise (world sources);
    ``wheel``, ``velocity`` and ``landmark`` replace the models the estimators use (by default
    those the recording's metadata names, else the models' defaults)."""

    sim: SimNoise | None = None
    wheel: WheelNoise | None = None
    velocity: VelocityNoise | None = None
    landmark: RangeBearingNoise | None = None


@dataclass(frozen=True)
class MetricsConfig:
    """How the judge measures: ``alignment`` ("none", "se2", "se3"), the largest time
    difference [s] for associating an estimate to a ground-truth stamp, and the distance gate
    [m] of the landmark matching."""

    alignment: Literal["none", "se2", "se3"] = "none"
    max_time_diff_s: float = 0.01
    landmark_gate_m: float = 0.3

    def __post_init__(self) -> None:
        for name in ("max_time_diff_s", "landmark_gate_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"metrics.{name} must be positive, got {value!r}")


@dataclass(frozen=True)
class RunConfig:
    """Everything one run depends on (module docstring).

    ``backends`` run side by side on the same front-end output; ``batch`` adds the graph's
    batch solution at the end; ``shared_association`` hands the EKF's decisions to the graph;
    ``initial_std`` is the standard deviation ``(x [m], y [m], theta [rad])`` of the start pose
    prior; ``record_period_s`` how often each back end's full estimate is kept during the pass.
    ``compass`` (``None``: off) turns on the structural compass: wall segments extracted from
    every scan (``lines``) give each back end heading measurements (seed 002, section 5.2.2).
    """

    source: SourceConfig = field(default_factory=lambda: SourceConfig(world="landmark_field"))
    sensor: Sensor = "fake"
    association: AssociationConfig = field(default_factory=AssociationConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    ekf: EkfConfig = field(default_factory=EkfConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    backends: tuple[BackendName, ...] = ("odometry", "ekf", "graph")
    batch: bool = True
    seed: int = 0
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    keyframes: KeyframeConfig = field(default_factory=lambda: KeyframeConfig(enabled=False))
    shared_association: bool = False
    initial_std: tuple[float, float, float] = (1e-3, 1e-3, 1e-3)
    record_period_s: float = 1.0
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    compass: CompassConfig | None = None
    lines: LineConfig = field(default_factory=LineConfig)

    def __post_init__(self) -> None:
        policy = self.association.policy
        if policy == "known" and self.sensor == "lidar":
            raise ConfigError(
                "association 'known' needs landmark ids, which lidar cylinders do not carry: "
                "use sensor 'fake' or another association policy"
            )
        if self.sensor == "lidar" and self.source.kind == "mrclam":
            raise ConfigError("an MR.CLAM dataset has no lidar scans: use sensor 'fake'")
        if len(set(self.backends)) != len(self.backends):
            raise ConfigError(f"backends: listed twice in {list(self.backends)}")
        if self.shared_association and not {"ekf", "graph"} <= set(self.backends):
            raise ConfigError("shared_association needs both the 'ekf' and 'graph' back ends")
        if any(not (math.isfinite(s) and s > 0) for s in self.initial_std):
            raise ConfigError(f"initial_std must be three positive numbers, got {self.initial_std}")
        if not (math.isfinite(self.record_period_s) and self.record_period_s >= 0):
            raise ConfigError(f"record_period_s must be >= 0, got {self.record_period_s!r}")

    def with_overrides(self, **changes: Any) -> RunConfig:
        """A copy with top-level fields replaced (validated again)."""
        return replace(self, **changes)


def config_from_mapping(values: dict[str, Any], where: str = "") -> RunConfig:
    """Build a :class:`RunConfig` from a plain mapping; errors name ``where`` and the field."""
    try:
        return build(RunConfig, values)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}" if where else str(exc)) from exc


def load_config(path: Path | str) -> RunConfig:
    """A :class:`RunConfig` from a ROS 2 parameter YAML file (node ``twinslam``)."""
    return config_from_mapping(load_parameters(path, NODE), str(path))


def config_to_dict(config: RunConfig) -> dict[str, Any]:
    out: dict[str, Any] = to_dict(config)
    return out


def config_to_yaml(config: RunConfig) -> str:
    """The effective configuration as ROS 2 parameter YAML; :func:`load_config` inverts it."""
    return dump_parameters(NODE, config_to_dict(config))


def mrclam_backend_options() -> dict[str, Any]:
    """The :class:`RunConfig` fields chosen for MR.CLAM (node ``mrclam_backends`` of the shipped
    ``datasets/mrclam.yaml``): ``ekf``, ``graph`` and ``keyframes``, the same for every robot.
    ``twinslam run --mrclam`` and ``bench/mrclam_report.py`` both take them from here."""
    from importlib.resources import as_file, files

    with as_file(files("twinslam.compare") / "datasets" / "mrclam.yaml") as path:
        node = load_parameters(path, "mrclam_backends")
    return {
        "ekf": build(EkfConfig, node.get("ekf"), "mrclam_backends.ekf"),
        "graph": build(GraphConfig, node.get("graph"), "mrclam_backends.graph"),
        "keyframes": build(KeyframeConfig, node.get("keyframes"), "mrclam_backends.keyframes"),
    }

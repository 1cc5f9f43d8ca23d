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
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from twinslam.compare.sources import BAG_FLAG_FIELDS
from twinslam.ekf.slam import EkfConfig
from twinslam.frontend.association import AssociationConfig
from twinslam.frontend.at_rest import AtRestConfig
from twinslam.frontend.checks import require_nonnegative, require_positive
from twinslam.frontend.conditioning import ConditioningConfig
from twinslam.frontend.config import build, dump_parameters, load_parameters, merge, to_dict
from twinslam.frontend.corners import CornerConfig
from twinslam.frontend.cylinder_config import DetectorConfig
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.keyframes import KeyframeConfig
from twinslam.frontend.lines import CompassConfig, LineConfig
from twinslam.frontend.noise import RangeBearingNoise, VelocityNoise, WheelNoise
from twinslam.frontend.plausibility import PlausibilityLimits
from twinslam.frontend.scan_matching import ScanMatchConfig
from twinslam.graph.slam import GraphConfig
from twinslam.sim.scenario import SimNoise

NODE = "twinslam"

Sensor = Literal["fake", "lidar", "corners", "lidar+corners"]
BackendName = Literal["odometry", "ekf", "graph"]


#: the options of each source kind (the first is the one that selects it)
_OPTIONS: dict[str, tuple[str, ...]] = {
    "world": ("world",),
    "bag": ("bag", "scan_topic", "odom_topic", "robot_yaml", *BAG_FLAG_FIELDS),
    "mrclam": ("mrclam", "robot"),
}
_REQUIRED: dict[str, tuple[str, ...]] = {"mrclam": ("robot",)}
_NAMES = {"world": "simulated world", "bag": "bag", "mrclam": "MR.CLAM"}


@dataclass(frozen=True)
class SourceConfig:
    """Where the recording comes from: exactly one of ``world`` (a shipped world name or a
    scenario YAML path, simulated with the run's seed), ``bag`` (a ROS 2 or ROS 1 bag) or
    ``mrclam`` (an MR.CLAM dataset folder, with ``robot``).

    ``duration_s`` keeps the first seconds of any source (a simulated run is simulated that
    long; a bag or dataset is cut after reading); ``scan_topic``, ``odom_topic`` and ``robot_yaml``
    (a TurtleBot3 ``diff_params.yaml``-style robot description) are options of the bag reader,
    as are the other topics of a bag's roles (``joint_topic``, ``landmark_topic``,
    ``truth_topic`` with ``truth_frames`` ``[parent, child]`` for a TF topic, ``twist_topic``,
    ``wheel_topics`` ``[left, right]`` with ``wheel_units`` and ``wheel_signs``), the motion
    source (``motion``: auto, wheels, odom, twist, tf, scan), ``lidar_mount`` ``[x, y, yaw]``
    (instead of ``/tf_static``), ``allow_partial`` (a bag that holds fewer messages than its
    index says is read with a warning instead of refused) and ``allow_stationary`` (a robot
    that did not move, or a bag without motion, is accepted).  ``None`` keeps the reader's
    default (:class:`~twinslam.frontend.sources.bag_topics.BagOptions`).
    """

    world: str | None = None
    duration_s: float | None = None
    bag: str | None = None
    scan_topic: str | None = None
    odom_topic: str | None = None
    robot_yaml: str | None = None
    mrclam: str | None = None
    robot: int | None = None
    joint_topic: str | None = None
    landmark_topic: str | None = None
    truth_topic: str | None = None
    truth_frames: tuple[str, str] | None = None
    twist_topic: str | None = None
    wheel_topics: tuple[str, str] | None = None
    wheel_units: Literal["rad/s", "rev/s", "m/s"] | None = None
    wheel_signs: tuple[int, int] | None = None
    motion: Literal["auto", "wheels", "odom", "twist", "tf", "scan"] | None = None
    lidar_mount: tuple[float, float, float] | None = None
    allow_partial: bool | None = None
    allow_stationary: bool | None = None

    def __post_init__(self) -> None:
        given = [k for k, names in _OPTIONS.items() if getattr(self, names[0]) is not None]
        if len(given) != 1:
            which = ", ".join(given) if given else "none"
            raise ConfigError(f"source: give exactly one of world, bag, mrclam (got {which})")
        kind = given[0]
        foreign = [
            name
            for other, names in _OPTIONS.items()
            if other != kind
            for name in names
            if getattr(self, name) not in (None, "")
        ]
        if foreign:
            owner = next(k for k, names in _OPTIONS.items() if foreign[0] in names)
            raise ConfigError(f"source.{foreign[0]} applies to a {_NAMES[owner]} source only")
        missing = [name for name in _REQUIRED.get(kind, ()) if getattr(self, name) is None]
        if missing:
            raise ConfigError(f"source.{missing[0]}: a {_NAMES[kind]} source needs it")
        if self.duration_s is not None:
            require_positive("source", duration_s=self.duration_s)
        if self.world is not None:
            from twinslam.sim.scenario import check_world

            check_world(self.world)
        if self.robot is not None and self.robot < 1:
            raise ConfigError(f"source.robot must be >= 1, got {self.robot}")

    @property
    def kind(self) -> str:
        """Which source this is: ``world``, ``bag`` or ``mrclam``."""
        return next(k for k, names in _OPTIONS.items() if getattr(self, names[0]) is not None)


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
    difference [s] for associating an estimate to a ground-truth stamp, the distance gate [m]
    of the landmark matching, and the drift report's terms (:mod:`twinslam.compare.drift_table`,
    :mod:`twinslam.compare.drift_events`): a stretch without a matched landmark of at least
    ``landmark_free_s`` [s] is landmark-free, a landmark matched again after
    ``resighting_gap_s`` [s] without is re-seen (a loop closure), and an applied innovation
    beyond the squared Mahalanobis distance ``unexplained_d2`` is reported as unexplained
    (``P(chi2_2 > 25) = 3.7e-6``)."""

    alignment: Literal["none", "se2", "se3"] = "none"
    max_time_diff_s: float = 0.01
    landmark_gate_m: float = 0.3
    landmark_free_s: float = 5.0
    resighting_gap_s: float = 10.0
    unexplained_d2: float = 25.0

    def __post_init__(self) -> None:
        require_positive(
            "metrics",
            max_time_diff_s=self.max_time_diff_s,
            landmark_gate_m=self.landmark_gate_m,
            landmark_free_s=self.landmark_free_s,
            resighting_gap_s=self.resighting_gap_s,
            unexplained_d2=self.unexplained_d2,
        )


@dataclass(frozen=True)
class RunConfig:
    """Everything one run depends on (module docstring).

    ``backends`` run side by side on the same front-end output; ``batch`` adds the graph's
    batch solution at the end; ``shared_association`` hands the EKF's decisions to the graph;
    ``initial_std`` is the standard deviation ``(x [m], y [m], theta [rad])`` of the start pose
    prior; ``record_period_s`` how often each back end's full estimate is kept during the pass.
    ``compass`` (``None``: off) turns on the structural compass: wall segments extracted from
    every scan (``lines``) give each back end heading measurements in a Manhattan world
    (Coughlan & Yuille, ICCV 1999); ``sensor`` ``corners`` takes corners and door edges of the
    same walls as landmarks (``corners``), ``lidar+corners`` those and the cylinders;
    ``conditioning`` corrects a landmark sensor's range bias,
    windows its measurements and re-stamps late odometry (any source);
    ``scan_matching`` sets the scan-matching odometry of a bag read with ``source.motion: scan``
    (or with no better motion source); ``at_rest`` leaves out the sightings of a robot
    at rest that repeat the last used one (:mod:`~twinslam.frontend.at_rest`, off by
    default); ``max_rejected_updates`` is how many updates a back end
    may refuse (bad input it leaves unchanged) before it is dropped from the run; ``limits``
    are what a recording may hold to count as physically possible (speeds, streams' time
    ranges), checked before the run.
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
    corners: CornerConfig = field(default_factory=CornerConfig)
    conditioning: ConditioningConfig = field(default_factory=ConditioningConfig)
    max_rejected_updates: int = 10
    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)
    scan_matching: ScanMatchConfig = field(default_factory=ScanMatchConfig)
    at_rest: AtRestConfig = field(default_factory=AtRestConfig)

    def __post_init__(self) -> None:
        policy = self.association.policy
        if policy == "known" and self.sensor != "fake" and self.source.world is None:
            raise ConfigError(
                f"association 'known' needs landmark ids, which sensor {self.sensor!r} gives "
                "only in simulation (labelled from the ground truth): use sensor 'fake', a "
                "simulated world or another association policy"
            )
        if not self.backends:
            raise ConfigError("backends: name at least one of odometry, ekf, graph")
        if self.seed < 0:
            raise ConfigError(f"seed must be a whole number >= 0, got {self.seed}")
        if len(set(self.backends)) != len(self.backends):
            raise ConfigError(f"backends: listed twice in {list(self.backends)}")
        if self.shared_association and not {"ekf", "graph"} <= set(self.backends):
            raise ConfigError("shared_association needs both the 'ekf' and 'graph' back ends")
        x, y, theta = self.initial_std
        require_positive("initial_std", x=x, y=y, theta=theta)
        if theta > math.pi:
            raise ConfigError(
                f"initial_std: theta = {theta} rad is more than pi: a heading prior that wide "
                "is no Gaussian on the circle (use at most pi for an unknown heading)"
            )
        require_nonnegative("run", record_period_s=self.record_period_s)
        if self.sensor == "lidar" and self.noise.landmark is not None:
            raise ConfigError(
                "noise.landmark applies to a landmark sensor's ranges and bearings (sensor "
                "'fake', a dataset's sensor); with sensor 'lidar' each cylinder's covariance "
                "comes from its circle fit (detector options): remove noise.landmark"
            )
        if self.max_rejected_updates < 0:
            raise ConfigError(f"max_rejected_updates must be >= 0, got {self.max_rejected_updates}")

    def with_overrides(self, **changes: Any) -> RunConfig:
        """A copy with top-level fields replaced (validated again)."""
        return replace(self, **changes)


def config_from_mapping(values: Mapping[str, Any], where: str = "") -> RunConfig:
    """Build a :class:`RunConfig` from a plain mapping (a config file's ``ros__parameters``).

    The overlay the source recommends (:func:`twinslam.compare.sources.recommended`) lies
    beneath ``values``: what ``values`` gives wins, what it leaves out comes from the overlay,
    then from the defaults in code.  Errors name ``where`` and the field.
    """
    from twinslam.compare.sources import recommended

    try:
        given = values.get("source")
        source = build(SourceConfig, given, "source") if given else RunConfig().source
        return build(RunConfig, merge(recommended(source), values))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}" if where else str(exc)) from exc


def config_for(source: SourceConfig, **options: Any) -> RunConfig:
    """The configuration of a run on ``source``: defaults, the source's recommended overlay,
    then ``options`` (top-level fields, as mappings or objects)."""
    values = {"source": to_dict(source), **{k: to_dict(v) for k, v in options.items()}}
    return config_from_mapping(values)


def load_config(path: Path | str) -> RunConfig:
    """A :class:`RunConfig` from a ROS 2 parameter YAML file (node ``twinslam``)."""
    return config_from_mapping(load_parameters(path, NODE), str(path))


def config_to_dict(config: RunConfig) -> dict[str, Any]:
    out: dict[str, Any] = to_dict(config)
    return out


def config_to_yaml(config: RunConfig) -> str:
    """The effective configuration as ROS 2 parameter YAML; :func:`load_config` inverts it."""
    return dump_parameters(NODE, config_to_dict(config))

"""A ROS bag as a data source (the bag reader's adapter)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from twinslam.frontend.errors import SourceError
from twinslam.frontend.scan_matching import ScanMatchConfig
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.sources.rosbag import BagOptions, read_bag
from twinslam.frontend.types import LandmarkSample, Recording, ScanSample

#: Source fields passed to :class:`BagOptions` under the same name.
_SAME_NAME = (
    "scan_topic",
    "odom_topic",
    "joint_topic",
    "landmark_topic",
    "truth_topic",
    "truth_frames",
    "twist_topic",
    "wheel_topics",
    "wheel_units",
    "wheel_signs",
    "motion",
    "allow_partial",
    "allow_stationary",
)


@dataclass(frozen=True, slots=True)
class BagSource:
    """A ROS 2 (MCAP, sqlite3) or ROS 1 bag; ``given`` maps bag option names (those of
    :class:`BagOptions`) to the values a run gives; the others keep the reader's defaults."""

    path: str
    given: dict[str, Any] = field(default_factory=dict)
    robot_yaml: str | None = None
    lidar_mount: tuple[float, float, float] | None = None
    duration_s: float | None = None
    scan_matching: ScanMatchConfig = field(default_factory=ScanMatchConfig)
    sensor: str | None = None

    #: a robot's own building: the first wall seen sets the compass reference
    compass_reference_rad: ClassVar[float | None] = None

    @staticmethod
    def recommended(source: Any = None) -> dict[str, Any]:
        """The bag's sensor: ``lidar`` where it has scans and no landmark markers (the markers
        of a landmark sensor are the ``fake`` sensor's input), else the defaults."""
        if source is None or getattr(source, "bag", None) is None:
            return {}
        from twinslam.frontend.sources.bag_index import bag_roles

        roles = bag_roles(Path(source.bag), bag_source(source, ScanMatchConfig()).options())
        if "scan" in roles and "landmarks" not in roles:
            return {"sensor": "lidar"}
        return {}

    def options(self) -> BagOptions:
        given: dict[str, Any] = {k: v for k, v in self.given.items() if v is not None}
        if self.robot_yaml:
            given["robot_yaml"] = Path(self.robot_yaml)
        if self.lidar_mount is not None:
            given["lidar_mount"] = Pose2(*self.lidar_mount)
        return BagOptions(scan_matching=self.scan_matching, **given)

    def load(self) -> Recording:
        """The recording; refused when it has nothing for the run's sensor to observe (a run
        without observations would only be dead reckoning, reported as SLAM)."""
        recording = read_bag(self.path, self.options()).first(self.duration_s)
        scans = bool(recording.of_type(ScanSample))
        if self.sensor == "fake" and not recording.of_type(LandmarkSample):
            hint = "use --sensor lidar for its scans" if scans else "it has no scans either"
            raise SourceError(
                f"{self.path}: --sensor fake needs landmark observations "
                f"(visualization_msgs/MarkerArray, --landmark-topic) and the bag has none; {hint}"
            )
        if self.sensor == "lidar" and not scans:
            raise SourceError(
                f"{self.path}: --sensor lidar needs sensor_msgs/LaserScan messages and the bag "
                "has none (--scan-topic names the topic)"
            )
        return recording

    @property
    def run_name(self) -> str:
        return Path(self.path).stem

    @property
    def description(self) -> str:
        return f"bag {self.path}"


def bag_source(source: Any, scan_matching: ScanMatchConfig, sensor: str | None = None) -> BagSource:
    """The adapter of a source configuration (``source.bag`` set), for a run with ``sensor``."""
    given = {name: getattr(source, name) for name in _SAME_NAME}
    return BagSource(
        source.bag,
        given,
        source.robot_yaml,
        source.lidar_mount,
        source.duration_s,
        scan_matching,
        sensor,
    )

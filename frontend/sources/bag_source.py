"""A ROS bag as a data source (the bag reader's adapter)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from twinslam.frontend.sources.rosbag import BagOptions, read_bag
from twinslam.frontend.types import Recording


@dataclass(frozen=True, slots=True)
class BagSource:
    """A ROS 2 (MCAP, sqlite3) or ROS 1 bag; ``None`` topics keep the reader's defaults."""

    path: str
    scan_topic: str | None = None
    odom_topic: str | None = None
    robot_yaml: str | None = None
    duration_s: float | None = None

    #: a robot's own building: the first wall seen sets the compass reference
    compass_reference_rad: ClassVar[float | None] = None

    @staticmethod
    def recommended() -> dict[str, Any]:
        """No overlay: a bag of an unknown robot starts from the defaults."""
        return {}

    def options(self) -> BagOptions:
        given: dict[str, Any] = {}
        if self.scan_topic:
            given["scan_topic"] = self.scan_topic
        if self.odom_topic:
            given["odom_topic"] = self.odom_topic
        if self.robot_yaml:
            given["robot_yaml"] = Path(self.robot_yaml)
        return BagOptions(**given)

    def load(self) -> Recording:
        return read_bag(self.path, self.options()).first(self.duration_s)

    @property
    def run_name(self) -> str:
        return Path(self.path).stem

    @property
    def description(self) -> str:
        return f"bag {self.path}"

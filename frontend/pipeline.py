"""The shared front end: odometry and observations from a recording's samples.

:class:`FrontEnd` turns wheel (or velocity) samples into :class:`OdometryStep`\\ s and landmark
samples or lidar scans into :class:`Observations`, the same for every back end; with a line
extractor it also hands out the wall segments of each scan for the structural compass.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

from twinslam.frontend.at_rest import AtRestConfig, AtRestGate
from twinslam.frontend.corners import CornerDetector
from twinslam.frontend.errors import ConfigError, SourceError
from twinslam.frontend.lines import LineExtractor, LineSegment
from twinslam.frontend.measurements import observations_from_landmarks
from twinslam.frontend.noise import RangeBearingNoise, VelocityNoise, WheelNoise
from twinslam.frontend.odometry import VelocityOdometry, WheelOdometry
from twinslam.frontend.types import (
    LandmarkSample,
    Observations,
    OdometryStep,
    Recording,
    ScanSample,
    VelocitySample,
    WheelSample,
)

#: What a front end can take its landmark observations from: the fake landmark sensor (or a
#: dataset's own), lidar cylinders, lidar corners and door edges, or both of the last two.
SENSORS = ("fake", "lidar", "corners", "lidar+corners")


class Detector(Protocol):
    def detect(self, scan: ScanSample) -> Any: ...


def noise_from_metadata(
    metadata: Mapping[str, Any], key: str, cls: type[Any], override: Any
) -> Any:
    """``override`` if given, else the model the recording's metadata names under ``key``
    (what a simulator or a bag's sidecar knew), else the model's defaults."""
    if override is not None:
        return override
    values = metadata.get(key)
    if values is None:
        return cls()
    if isinstance(values, cls):
        return values
    try:
        return cls(**dict(values))
    except TypeError as exc:
        raise SourceError(f"recording metadata '{key}': {exc}") from exc


class FrontEnd:
    """The shared front end: odometry from wheels or velocities, observations from the fake
    landmark sensor, lidar cylinders, or lidar corners and door edges
    (:class:`~twinslam.frontend.corners.CornerDetector`).  Noise models come from the
    recording's metadata (what the simulator or dataset reader knew) unless overridden."""

    def __init__(
        self,
        recording: Recording,
        *,
        sensor: str,
        wheel_noise: WheelNoise | None = None,
        velocity_noise: VelocityNoise | None = None,
        landmark_noise: RangeBearingNoise | None = None,
        detector: Detector | None = None,
        lines: LineExtractor | None = None,
        corners: CornerDetector | None = None,
        at_rest: AtRestConfig | None = None,
    ) -> None:
        if sensor not in SENSORS:
            raise ConfigError(f"sensor: {sensor!r} is not one of {', '.join(map(repr, SENSORS))}")
        if sensor in ("lidar", "lidar+corners") and detector is None:
            raise ConfigError(f"sensor {sensor!r} needs a cylinder detector")
        if sensor in ("corners", "lidar+corners") and corners is None:
            raise ConfigError(f"sensor {sensor!r} needs a corner detector")
        md = recording.metadata
        self.sensor = sensor
        self.wheel_noise: WheelNoise = noise_from_metadata(
            md, "wheel_noise", WheelNoise, wheel_noise
        )
        self.velocity_noise: VelocityNoise = noise_from_metadata(
            md, "velocity_noise", VelocityNoise, velocity_noise
        )
        self.landmark_noise: RangeBearingNoise = noise_from_metadata(
            md, "landmark_noise", RangeBearingNoise, landmark_noise
        )
        self._wheels = WheelOdometry(recording.robot, self.wheel_noise)
        self._velocity = VelocityOdometry(self.velocity_noise)
        self._uses_velocity = False
        self._detector = detector
        self._lines = lines
        self._corners = corners
        #: the last scan's wall segments (the corners and the compass share one extraction)
        self._segments: tuple[ScanSample, tuple[LineSegment, ...]] | None = None
        #: repeated sightings of a robot at rest (off unless configured)
        self.at_rest = AtRestGate(at_rest or AtRestConfig())
        self._decided: tuple[LandmarkSample | ScanSample, bool] | None = None

    @property
    def has_compass(self) -> bool:
        return self._lines is not None

    def walls(self, sample: LandmarkSample | ScanSample) -> tuple[LineSegment, ...]:
        """Wall segments of a scan for the structural compass (none when it is off or the
        scan repeats the last used one, :mod:`~twinslam.frontend.at_rest`)."""
        if self._lines is None or not isinstance(sample, ScanSample) or not self._used(sample):
            return ()
        return self._segments_of(sample, self._lines)

    def _used(self, sample: LandmarkSample | ScanSample) -> bool:
        """The at-rest rule's one decision per sample (observations and walls share it)."""
        if self._decided is None or self._decided[0] is not sample:
            self._decided = (sample, self.at_rest.use())
        return self._decided[1]

    def _segments_of(self, scan: ScanSample, lines: LineExtractor) -> tuple[LineSegment, ...]:
        if self._segments is not None and self._segments[0] is scan:
            return self._segments[1]
        segments = lines.segments(scan)
        self._segments = (scan, segments)
        return segments

    def odometry(self, sample: WheelSample | VelocitySample) -> OdometryStep | None:
        if isinstance(sample, WheelSample):
            step = self._wheels.step(sample)
        else:
            self._uses_velocity = True
            step = self._velocity.step(sample)
        if step is not None:
            self.at_rest.moved(step.odom_pose)
        return step

    def advance(self, stamp_ns: int) -> OdometryStep | None:
        """Velocity odometry integrates the command in force up to an observation's stamp."""
        step = self._velocity.advance(stamp_ns) if self._uses_velocity else None
        if step is not None:
            self.at_rest.moved(step.odom_pose)
        return step

    def observations(self, sample: LandmarkSample | ScanSample) -> Observations | None:
        if self.sensor == "fake" and isinstance(sample, LandmarkSample):
            if not self._used(sample):
                return None
            return observations_from_landmarks(sample, self.landmark_noise)
        if self.sensor == "fake" or not isinstance(sample, ScanSample):
            return None
        if not self._used(sample):
            return None
        parts: list[Observations] = []
        if self._detector is not None and self.sensor in ("lidar", "lidar+corners"):
            parts.append(self._detector.detect(sample).observations)
        if self._corners is not None and self.sensor in ("corners", "lidar+corners"):
            shared = self._corners.config.segmenter == "split_merge" and (
                self._lines is None or self._lines.config == self._corners.lines
            )
            segments = (
                self._segments_of(sample, self._lines or self._corners.split_merge)
                if shared
                else None
            )
            parts.append(self._corners.detect(sample, segments).observations)
        return Observations.concatenate(sample.stamp_ns, parts) if parts else None

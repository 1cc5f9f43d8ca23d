"""Line segments, corner landmarks and the structural compass from a planar scan.

Seed ``002_efa43653726dbfd3.txt`` (sections 4 and 5.2.2) extracts wall lines with an iterative
Hough transform, refines them by least squares, finds corner landmarks where two segments' ends
meet, and uses the walls' normals as a *structural compass*: in a "Manhattan" building every wall
normal points along ``alpha_ref + k pi/2``, so a wall seen at normal angle ``phi`` in the body
frame implies the heading ``theta = alpha_ref + k pi/2 - phi`` for the ``k`` nearest to the
current estimate.

Here the segments come from split-and-merge over the scan's consecutive points (Nguyen et al.,
"A comparison of line extraction algorithms using 2D laser rangefinder for indoor mobile
robotics", IROS 2005, compare it favourably with Hough in speed and accuracy), each piece refined
by a total-least-squares fit with its first-order covariance (:mod:`twinslam.frontend.linefit`;
all of a scan's pieces are fitted at once).  This is hand-written: no library of the field
extracts lines from a scan.  Lines are in normal form ``x cos(phi) + y sin(phi) = rho`` in the
base frame, ``rho >= 0``, ``phi`` the direction from the robot to the line.  Where segments meet
is :mod:`twinslam.frontend.vertices`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinslam.frontend.checks import require_positive
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.linefit import LineSegment, fit_line, fit_lines
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.split_merge import split_and_merge
from twinslam.frontend.types import FloatArray, Observations, ScanSample
from twinslam.frontend.vertices import Wall, end_gaps, intersection, meeting_pairs, to_range_bearing

__all__ = [
    "CompassConfig",
    "HeadingObservation",
    "LineConfig",
    "LineExtractor",
    "LineFeatures",
    "LineSegment",
    "StructuralCompass",
    "fit_line",
]

#: A quarter turn [rad]: a wall's implied heading is known modulo this.
_HALF_PI = 0.5 * math.pi


@dataclass(frozen=True, slots=True)
class LineConfig:
    """Thresholds of the line extractor (TurtleBot3 LDS defaults; lengths in metres).

    - ``max_gap_m``: consecutive points farther apart than this start a new run.
    - ``split_distance_m``: split a run where a point lies farther than this from the chord.
    - ``min_points``, ``min_length_m``: smaller segments are dropped (cylinders of up to
      0.1 m radius give arcs shorter than the default 0.3 m, so they never become walls).
    - ``max_rms_m``: a segment whose fit residual RMS exceeds this is not a line.
    - ``corner_gap_m``: two segments whose nearest ends are within this distance meet at a
      corner; ``corner_min_angle_rad``: and cross at least this steeply.
    - ``range_std_m``: the scanner's range noise, the floor of the residual variance.
    """

    max_gap_m: float = 0.15
    split_distance_m: float = 0.05
    min_points: int = 12
    min_length_m: float = 0.3
    max_rms_m: float = 0.02
    corner_gap_m: float = 0.35
    corner_min_angle_rad: float = math.radians(60.0)
    range_std_m: float = 0.01

    def __post_init__(self) -> None:
        require_positive(
            "LineConfig",
            max_gap_m=self.max_gap_m,
            split_distance_m=self.split_distance_m,
            min_length_m=self.min_length_m,
            max_rms_m=self.max_rms_m,
            range_std_m=self.range_std_m,
        )
        if self.min_points < 3:
            raise ConfigError(f"LineConfig.min_points must be >= 3, got {self.min_points}")


@dataclass(frozen=True, slots=True)
class LineFeatures:
    """What one scan gives: wall segments and corner landmarks (as observations)."""

    segments: tuple[LineSegment, ...]
    corners: Observations


class LineExtractor:
    """Scan -> wall segments and corners in the base frame (split-and-merge, TLS refinement)."""

    def __init__(self, config: LineConfig, robot: RobotDescription) -> None:
        self.config = config
        self._mount: Pose2 = robot.lidar_mount
        self._beams: tuple[tuple[float, float, int], FloatArray, FloatArray] | None = None

    def extract(self, scan: ScanSample) -> LineFeatures:
        """The scan's wall segments and the corners where they meet."""
        segments = self.segments(scan)
        return LineFeatures(segments, self._corners(scan.stamp_ns, segments))

    def segments(self, scan: ScanSample) -> tuple[LineSegment, ...]:
        """The scan's wall segments (split-and-merge, total-least-squares refinement)."""
        cfg = self.config
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        if not (math.isfinite(scan.angle_min) and math.isfinite(scan.angle_increment)):
            raise InputError(f"scan at {scan.stamp_ns} ns: angle_min/angle_increment not finite")
        ux, uy = self._directions(scan)
        # a comparison with NaN is false; isfinite drops an infinity a bound lets through
        valid = (ranges >= max(scan.range_min, 1e-6)) & (ranges <= scan.range_max)
        idx = np.flatnonzero(valid & np.isfinite(ranges))
        r = ranges[idx]
        x, y, pieces = split_and_merge(
            r * ux[idx] + self._mount.x,
            r * uy[idx] + self._mount.y,
            max_gap_m=cfg.max_gap_m,
            split_distance_m=cfg.split_distance_m,
            max_rms_m=cfg.max_rms_m,
            min_points=cfg.min_points,
        )
        return tuple(fit_lines(x, y, pieces, cfg.range_std_m, min_length_m=cfg.min_length_m,
                               max_rms_m=cfg.max_rms_m))

    def _directions(self, scan: ScanSample) -> tuple[FloatArray, FloatArray]:
        """The unit vectors of the scan's beams in the base frame, kept for the next scan with
        the same beams."""
        key = (scan.angle_min, scan.angle_increment, len(scan.ranges))
        if self._beams is None or self._beams[0] != key:
            angles = scan.angles()
            u = self._mount.apply_vector(np.column_stack([np.cos(angles), np.sin(angles)]))
            self._beams = (key, u[:, 0].copy(), u[:, 1].copy())
        return self._beams[1], self._beams[2]

    def _corners(self, stamp_ns: int, segments: tuple[LineSegment, ...]) -> Observations:
        """Intersections of segment pairs whose ends meet at a steep enough angle
        (:func:`~twinslam.frontend.vertices.meeting_pairs`), as range-bearing observations."""
        cfg = self.config
        walls = [Wall.of(s) for s in segments]
        pairs = meeting_pairs(walls, end_gaps(walls), cfg.corner_gap_m, cfg.corner_min_angle_rad)
        rows = [to_range_bearing(*intersection(walls[i], walls[j])) for i, j in pairs]
        return Observations(
            stamp_ns,
            np.array([r for r, _, _ in rows], dtype=np.float64),
            np.array([b for _, b, _ in rows], dtype=np.float64),
            np.array([[[c[0], c[1]], [c[1], c[2]]] for _, _, c in rows],
                     dtype=np.float64).reshape(-1, 2, 2),
        )


@dataclass(frozen=True, slots=True)
class CompassConfig:
    """The structural compass: in a Manhattan world (walls parallel or perpendicular, Coughlan
    & Yuille, ICCV 1999) every wall's direction measures the robot's heading modulo 90 degrees.

    - ``reference_rad``: the map-frame angle of one wall normal.  ``None`` (the default) takes
      it from the first wall seen; give it where the map's wall directions are known, e.g.
      ``0`` for the simulator's axis-aligned arena.  A reference taken from one wall
      carries that wall's error (and the heading error of the moment) as a bias into every later
      compass update, which the update models as independent noise: on ``basic`` with the fake
      sensor it raised the EKF's mean position NEES from 1.2 (reference 0) to 3.6.
    - ``min_length_m``: only walls this long vote.
    - ``gate``: squared Mahalanobis gate of a heading innovation; the default is the 99.9 %
      chi-square bound for one degree of freedom.
    - ``bearing_std_floor_rad``: the smallest standard deviation a wall's heading is given.
    """

    reference_rad: float | None = None
    min_length_m: float = 0.8
    gate: float = 10.83
    bearing_std_floor_rad: float = 0.01


@dataclass(frozen=True, slots=True)
class HeadingObservation:
    """A measurement of the robot's map-frame heading implied by one wall."""

    stamp_ns: int
    heading_rad: float
    var: float
    mahalanobis_sq: float


class StructuralCompass:
    """Wall normals -> map-frame heading measurements in a Manhattan world."""

    def __init__(self, config: CompassConfig) -> None:
        self.config = config
        self._reference = config.reference_rad

    @property
    def reference_rad(self) -> float | None:
        return self._reference

    def headings(
        self, stamp_ns: int, segments: tuple[LineSegment, ...], heading: float, heading_var: float
    ) -> list[HeadingObservation]:
        """Heading measurements from the long walls of one scan, gated against the estimate
        ``heading`` with variance ``heading_var``.  The quadrant ``k`` is the one nearest to the
        estimate: ``theta_k = wrap(alpha_ref + k pi/2 - phi)``."""
        cfg = self.config
        walls = [s for s in segments if s.length_m >= cfg.min_length_m]
        if not walls:
            return []
        if self._reference is None:
            first = max(walls, key=lambda s: s.length_m)
            self._reference = wrap_angle(heading + first.phi_rad)
        out: list[HeadingObservation] = []
        for wall in walls:
            implied = wrap_angle(self._reference - wall.phi_rad)
            k = round(wrap_angle(heading - implied) / _HALF_PI)
            theta = wrap_angle(implied + k * _HALF_PI)
            var = max(wall.phi_var, cfg.bearing_std_floor_rad**2)
            d2 = wrap_angle(theta - heading) ** 2 / (heading_var + var)
            if d2 <= cfg.gate:
                out.append(HeadingObservation(stamp_ns, theta, var, d2))
        return out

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
from twinslam.frontend.linefit import LineSegment, fit_line, fit_lines, tls_rms
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import FloatArray, Observations, RobotDescription, ScanSample
from twinslam.frontend.vertices import Walls, intersections, meeting_pairs, to_range_bearing

__all__ = [
    "CompassConfig",
    "HeadingObservation",
    "LineConfig",
    "LineExtractor",
    "LineFeatures",
    "LineSegment",
    "StructuralCompass",
    "fit_line",
    "tls_rms",
]

#: A wall segment counts for the compass only when its normal is this well known [rad].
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


def _split(points: FloatArray, tolerance: float, out: list[tuple[int, int]], start: int) -> None:
    """Recursive split: cut a run at its point farthest from the chord (Douglas-Peucker)."""
    n = len(points)
    if n < 3:
        out.append((start, start + n))
        return
    chord = points[-1] - points[0]
    length = float(np.hypot(*chord))
    if length == 0.0:
        dist = np.hypot(*(points - points[0]).T)
    else:
        rel = points - points[0]
        dist = np.abs(chord[0] * rel[:, 1] - chord[1] * rel[:, 0]) / length
    k = int(np.argmax(dist))
    if dist[k] <= tolerance or k in (0, n - 1):
        out.append((start, start + n))
        return
    _split(points[: k + 1], tolerance, out, start)
    _split(points[k:], tolerance, out, start + k)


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
        cos, sin = self._directions(scan)
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(ranges) & (ranges >= max(scan.range_min, 1e-6))
            valid &= ranges <= scan.range_max
        idx = np.flatnonzero(valid)
        if len(idx) == 0:
            return ()
        r = ranges[idx]
        points = self._mount.apply(np.column_stack([r * cos[idx], r * sin[idx]]))
        run_points, runs = self._runs(points)
        pieces: list[list[tuple[int, int]]] = []
        for start, end, closed in runs:
            cuts: list[tuple[int, int]] = []
            _split(run_points[start:end], cfg.split_distance_m, cuts, start)
            merged = self._merge(run_points, [[cut] for cut in cuts])
            if closed and len(merged) > 1:  # a closed loop: its last piece may continue its first
                seam = self._merge(run_points, [merged[-1], merged[0]])
                if len(seam) == 1:
                    merged = [seam[0], *merged[1:-1]]
            pieces.extend(merged)
        # a piece counts the point two cut pieces share twice, as their union does
        sizes = np.array([sum(b - a for a, b in piece) for piece in pieces], dtype=np.int64)
        kept = [piece for piece, size in zip(pieces, sizes) if size >= cfg.min_points]
        if not kept:
            return ()
        index = np.concatenate([np.arange(a, b) for piece in kept for a, b in piece])
        fits = fit_lines(run_points, index, sizes[sizes >= cfg.min_points], cfg.range_std_m)
        good = (fits.length_m >= cfg.min_length_m) & (fits.rms_m <= cfg.max_rms_m)
        return tuple(fits.segment(int(i)) for i in np.flatnonzero(good))

    def _directions(self, scan: ScanSample) -> tuple[FloatArray, FloatArray]:
        """The cosines and sines of the scan's beam angles (kept while the beams stay)."""
        key = (scan.angle_min, scan.angle_increment, len(scan.ranges))
        if self._beams is None or self._beams[0] != key:
            angles = scan.angles()
            self._beams = (key, np.cos(angles), np.sin(angles))
        return self._beams[1], self._beams[2]

    def _runs(self, points: FloatArray) -> tuple[FloatArray, list[tuple[int, int, bool]]]:
        """Split consecutive points at gaps; the last run joins the first across the seam.

        Returns the points of the runs that can give a segment, one run after another, and
        each run's ``(start, end)`` in them with whether it closes on itself (a full loop
        without a gap).  A run of ``m`` points splits into pieces that together count at most
        ``2 m - 2`` points (neighbouring pieces share one), so a run with ``2 m - 2`` below
        ``min_points`` is left out."""
        cfg = self.config
        n = len(points)
        gaps = np.hypot(*np.diff(points, axis=0).T) > cfg.max_gap_m
        bounds = np.concatenate(([0], np.flatnonzero(gaps) + 1, [n]))
        spans = [[(int(a), int(b))] for a, b in zip(bounds[:-1], bounds[1:])]
        touching = bool(np.hypot(*(points[0] - points[-1])) <= cfg.max_gap_m)
        if len(spans) > 1 and touching:
            spans[0] = spans.pop() + spans[0]
        closed = touching and len(spans) == 1
        order: list[FloatArray] = []
        runs: list[tuple[int, int, bool]] = []
        start = 0
        for span in spans:
            size = sum(b - a for a, b in span)
            if 2 * size - 2 < cfg.min_points:
                continue
            order.extend(np.arange(a, b) for a, b in span)
            runs.append((start, start + size, closed))
            start += size
        if not runs:
            return np.zeros((0, 2)), []
        return points[np.concatenate(order)], runs

    def _merge(
        self, points: FloatArray, pieces: list[list[tuple[int, int]]]
    ) -> list[list[tuple[int, int]]]:
        """Join consecutive pieces (each a list of ``(start, end)`` spans of ``points``) that
        the split cut apart but that lie on one line: their union's total-least-squares fit
        stays within ``max_rms_m``."""
        merged: list[list[tuple[int, int]]] = []
        for piece in pieces:
            if merged:
                last = merged[-1]
                gap = float(np.hypot(*(points[piece[0][0]] - points[last[-1][1] - 1])))
                if gap <= self.config.max_gap_m:  # pieces of the split share an end
                    union = np.concatenate([points[a:b] for a, b in last + piece])
                    residual = tls_rms(union) if len(union) > 2 else 0.0
                    if residual <= self.config.max_rms_m:
                        merged[-1] = last + piece
                        continue
            merged.append(piece)
        return merged

    def _corners(self, stamp_ns: int, segments: tuple[LineSegment, ...]) -> Observations:
        """Intersections of segment pairs whose ends meet at a steep enough angle
        (:func:`~twinslam.frontend.vertices.meeting_pairs`), as range-bearing observations."""
        cfg = self.config
        walls = Walls.of(segments)
        i, j = meeting_pairs(walls, cfg.corner_gap_m, cfg.corner_min_angle_rad)
        p, cov_p = intersections(walls, i, j)
        r, bearing, cov = to_range_bearing(p, cov_p)
        return Observations(stamp_ns, r, bearing, cov)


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

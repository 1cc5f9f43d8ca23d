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
by a total-least-squares fit.  This is hand-written: no library of the field extracts lines from a
scan.  Lines are in normal form ``x cos(phi) + y sin(phi) = rho`` in the base frame, ``rho >= 0``,
``phi`` the direction from the robot to the line.

Variance of a total-least-squares line (Arras & Siegwart 1997, first order): with residual
variance ``s^2`` over ``n`` points spread ``S_tt = sum (t_i - t_mean)^2`` along the line,
``var(phi) = s^2 / S_tt`` and ``var(rho at the centroid) = s^2 / n``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinslam.frontend.checks import require_positive
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import FloatArray, Observations, RobotDescription, ScanSample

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
class LineSegment:
    """A fitted wall segment in the base frame.

    ``rho_m``/``phi_rad``: normal form; ``phi_var`` and ``rho_var``: their variances and
    ``rho_phi_cov`` their covariance; ``endpoints``: ``(2, 2)`` projections of the extreme
    points onto the line.
    """

    rho_m: float
    phi_rad: float
    rho_var: float
    phi_var: float
    endpoints: FloatArray
    n_points: int
    rms_m: float
    rho_phi_cov: float = 0.0

    def cov(self) -> FloatArray:
        """The 2x2 covariance of ``(rho, phi)``."""
        return np.array([[self.rho_var, self.rho_phi_cov], [self.rho_phi_cov, self.phi_var]])

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.endpoints[1] - self.endpoints[0]))


@dataclass(frozen=True, slots=True)
class LineFeatures:
    """What one scan gives: wall segments and corner landmarks (as observations)."""

    segments: tuple[LineSegment, ...]
    corners: Observations


def fit_line(points: FloatArray, range_std_m: float = 0.0) -> LineSegment:
    """Total-least-squares line through ``(n, 2)`` points (the eigenvector of the scatter)."""
    if len(points) < 2:
        raise InputError(f"fit_line needs at least 2 points, got {len(points)}")
    centroid = points.mean(axis=0)
    centred = points - centroid
    scatter = centred.T @ centred
    _, vecs = np.linalg.eigh(scatter)
    normal = vecs[:, 0]
    rho = float(normal @ centroid)
    if rho < 0:
        normal, rho = -normal, -rho
    direction = np.array([-normal[1], normal[0]])
    t = centred @ direction
    residuals = centred @ normal
    n = len(points)
    s2 = max(float(residuals @ residuals) / max(n - 2, 1), range_std_m**2)
    s_tt = float(t @ t)
    phi_var = s2 / s_tt if s_tt > 0 else math.inf
    # rho = n(phi) . centroid, so d rho = (t . centroid) d phi + n . d centroid: the foot
    # point's rho adds (t_c^2) var(phi) and covaries with phi by t_c var(phi)
    t_foot = float(centroid @ direction)
    rho_var = s2 / n + t_foot * t_foot * phi_var
    ends = centroid + np.outer([t.min(), t.max()], direction)
    return LineSegment(
        rho_m=rho,
        phi_rad=math.atan2(normal[1], normal[0]),
        rho_var=rho_var,
        phi_var=phi_var,
        endpoints=ends,
        n_points=n,
        rms_m=float(np.sqrt(residuals @ residuals / n)),
        rho_phi_cov=t_foot * phi_var if math.isfinite(phi_var) else 0.0,
    )


def tls_rms(points: FloatArray) -> float:
    """The residual RMS of the total-least-squares line through ``(n, 2)`` points, from the
    smaller eigenvalue of their 2x2 scatter in closed form (``rms = sqrt(lambda_min / n)``):
    :func:`fit_line`'s ``rms_m`` without the rest of the fit."""
    centred = points - points.mean(axis=0)
    sxx = float(centred[:, 0] @ centred[:, 0])
    syy = float(centred[:, 1] @ centred[:, 1])
    sxy = float(centred[:, 0] @ centred[:, 1])
    half_trace = 0.5 * (sxx + syy)
    lam = half_trace - math.sqrt(max(0.25 * (sxx - syy) ** 2 + sxy * sxy, 0.0))
    return math.sqrt(max(lam, 0.0) / len(points))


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

    def extract(self, scan: ScanSample) -> LineFeatures:
        """The scan's wall segments and the corners where they meet."""
        segments = self.segments(scan)
        return LineFeatures(segments, self._corners(scan.stamp_ns, list(segments)))

    def segments(self, scan: ScanSample) -> tuple[LineSegment, ...]:
        """The scan's wall segments (split-and-merge, total-least-squares refinement)."""
        cfg = self.config
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        if not (math.isfinite(scan.angle_min) and math.isfinite(scan.angle_increment)):
            raise InputError(f"scan at {scan.stamp_ns} ns: angle_min/angle_increment not finite")
        angles = scan.angles()
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(ranges) & (ranges >= max(scan.range_min, 1e-6))
            valid &= ranges <= scan.range_max
        idx = np.flatnonzero(valid)
        pts_scan = np.column_stack(
            [ranges[idx] * np.cos(angles[idx]), ranges[idx] * np.sin(angles[idx])]
        )
        points = self._mount.apply(pts_scan) if len(idx) else np.zeros((0, 2))
        pieces: list[FloatArray] = []
        for run, closed in self._runs(points):
            cuts: list[tuple[int, int]] = []
            _split(run, cfg.split_distance_m, cuts, 0)
            merged = self._merge([run[a:b] for a, b in cuts])
            if closed and len(merged) > 1:  # a closed loop: its last piece may continue its first
                seam = self._merge([merged[-1], merged[0]])
                if len(seam) == 1:
                    merged = [seam[0], *merged[1:-1]]
            pieces.extend(merged)
        segments = [
            seg
            for seg in (fit_line(p, cfg.range_std_m) for p in pieces if len(p) >= cfg.min_points)
            if seg.length_m >= cfg.min_length_m and seg.rms_m <= cfg.max_rms_m
        ]
        return tuple(segments)

    def _runs(self, points: FloatArray) -> list[tuple[FloatArray, bool]]:
        """Split consecutive points at gaps; the last run joins the first across the seam.
        Each run comes with whether it closes on itself (a full loop without a gap)."""
        if len(points) == 0:
            return []
        gaps = np.hypot(*np.diff(points, axis=0).T) > self.config.max_gap_m
        runs = np.split(points, np.flatnonzero(gaps) + 1)
        touching = bool(np.hypot(*(points[0] - points[-1])) <= self.config.max_gap_m)
        if len(runs) > 1 and touching:
            runs[0] = np.vstack([runs.pop(), runs[0]])
        closed = touching and len(runs) == 1
        return [(run, closed) for run in runs]

    def _merge(self, pieces: list[FloatArray]) -> list[FloatArray]:
        """Join consecutive pieces that the split cut apart but that lie on one line: their
        union's total-least-squares fit stays within ``split_distance_m``."""
        merged: list[FloatArray] = []
        for piece in pieces:
            if merged:
                union = np.vstack([merged[-1], piece])
                gap = float(np.hypot(*(piece[0] - merged[-1][-1])))  # pieces share an end
                residual = tls_rms(union) if len(union) > 2 else 0.0
                if gap <= self.config.max_gap_m and residual <= self.config.max_rms_m:
                    merged[-1] = union
                    continue
            merged.append(piece)
        return merged

    def _corners(self, stamp_ns: int, segments: list[LineSegment]) -> Observations:
        """Intersections of segment pairs whose ends meet at a steep enough angle
        (:func:`meeting`, :func:`intersection`), as range-bearing observations."""
        cfg = self.config
        ranges: list[float] = []
        bearings: list[float] = []
        covs: list[FloatArray] = []
        for i in range(len(segments)):
            for j in range(i + 1, len(segments)):
                a, b = segments[i], segments[j]
                if not meeting(a, b, cfg.corner_gap_m, cfg.corner_min_angle_rad):
                    continue
                p, cov_p = intersection(a, b)
                r, bearing, cov = to_range_bearing(p, cov_p)
                ranges.append(r)
                bearings.append(bearing)
                covs.append(cov)
        return Observations(
            stamp_ns,
            np.array(ranges),
            np.array(bearings),
            np.array(covs).reshape(-1, 2, 2),
        )


def meeting(a: LineSegment, b: LineSegment, gap_m: float, min_angle_rad: float) -> bool:
    """Whether two segments meet at a corner: their nearest ends within ``gap_m`` and their
    lines crossing at least ``min_angle_rad`` steeply."""
    crossing = abs(wrap_angle(a.phi_rad - b.phi_rad))
    crossing = min(crossing, math.pi - crossing)
    if crossing < min_angle_rad:
        return False
    gap = float(np.min(np.hypot(*(a.endpoints[:, None] - b.endpoints[None]).T)))
    return gap <= gap_m


def intersection(a: LineSegment, b: LineSegment) -> tuple[FloatArray, FloatArray]:
    """The point ``p`` on both lines and its 2x2 covariance.

    ``p`` solves ``N p = (rho_a, rho_b)`` with ``N``'s rows ``[cos phi, sin phi]``; by implicit
    differentiation ``dp / d(rho_a, phi_a, rho_b, phi_b) = N^-1 [[1, -t_a.p, 0, 0],
    [0, 0, 1, -t_b.p]]`` (``t`` the lines' directions), so ``cov p = J blockdiag(C_a, C_b) J^T``
    with each line's ``(rho, phi)`` covariance (Arras & Siegwart 1997, first order), the two
    lines independent."""
    n = np.array([[math.cos(a.phi_rad), math.sin(a.phi_rad)],
                  [math.cos(b.phi_rad), math.sin(b.phi_rad)]])
    n_inv = np.linalg.inv(n)
    p = n_inv @ np.array([a.rho_m, b.rho_m])
    t_a = np.array([-math.sin(a.phi_rad), math.cos(a.phi_rad)])
    t_b = np.array([-math.sin(b.phi_rad), math.cos(b.phi_rad)])
    d = np.array([[1.0, -(t_a @ p), 0.0, 0.0], [0.0, 0.0, 1.0, -(t_b @ p)]])
    jac = n_inv @ d
    c = np.zeros((4, 4))
    c[:2, :2], c[2:, 2:] = a.cov(), b.cov()
    cov_p = jac @ c @ jac.T
    return p, cov_p


def to_range_bearing(p: FloatArray, cov_p: FloatArray) -> tuple[float, float, FloatArray]:
    """A base-frame point with its covariance as ``(range, bearing)`` and their covariance,
    ``G cov G^T`` with ``G = d(r, b)/d(x, y)``."""
    r = float(np.hypot(p[0], p[1]))
    g = np.array([[p[0] / r, p[1] / r], [-p[1] / r**2, p[0] / r**2]])
    cov = g @ cov_p @ g.T
    return r, math.atan2(p[1], p[0]), 0.5 * (cov + cov.T)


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

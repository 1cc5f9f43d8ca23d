"""Corner and door-edge landmarks from a planar scan's wall segments.

The wall segments come from :class:`~twinslam.frontend.lines.LineExtractor` (split-and-merge
with total-least-squares refinement; Nguyen et al., "A comparison of line extraction algorithms
using 2D laser rangefinder for indoor mobile robotics", IROS 2005) or from the iterative Hough
transform of :mod:`twinslam.frontend.hough`.  Two kinds of point landmark are read off them:

- **Corner** (:attr:`LandmarkKind.CORNER`): two segments whose nearest ends meet within
  ``LineConfig.corner_gap_m`` and whose lines cross at least ``corner_min_angle_rad`` steeply,
  at a *concave* vertex (the robot sees the inner faces of both walls).  Its position is the
  intersection of the two fitted lines, its covariance propagated from both lines'
  (:func:`~twinslam.frontend.lines.intersection`).
- **Door edge** (:attr:`LandmarkKind.DOOR_EDGE`): a *convex* wall vertex, the end of a wall with
  free space beyond it: a door jamb, the mouth of an alcove, the outside of a corner.  Seen as
  one segment, a segment end is a door edge when the beams just beyond it pass the wall's line:
  with ``t*`` the range at which such a beam would meet the fitted line, its reading lies more
  than ``edge_min_depth_m`` behind the line (perpendicular to it), or it returns nothing
  although ``t*`` is well within the scanner's range.  A reading in front of the line is an
  occluder (no edge), one on it the same wall continuing past a gap; a door's side wall seen
  at a grazing angle lies just behind the line at first, hence several beams are looked at;
  beams on the line past a gap the segment did not bridge move its end on.  The wall's true
  end lies between the last hit and the
  point ``q`` where the next beam would have met the line: the landmark is placed half way,
  across the wall with the line's variance there, along the wall with the variance of a
  uniform spread over that interval (``|q - e|^2 / 12``) plus ``edge_along_std_m^2``.  Seen
  as two segments meeting at a convex vertex (both faces visible), it is their intersection,
  like a corner.  Which vertex is convex follows from the sides: at a concave vertex each
  segment lies on the robot's side of the other's line.

Features beyond ``max_range_m`` (their lines were fitted from sparse, noisy points) and, for a
scanner that does not see all round, within ``edge_margin_rad`` of the first or last beam (a
segment cut by the field of view ends there without a wall end) are dropped.  Observations are
``(range, bearing)`` in the base frame with the 2x2 covariance, kinds set
(:class:`~twinslam.frontend.types.Observations`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from twinslam.frontend.checks import require_choice, require_nonnegative, require_positive
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.hough import HoughConfig, HoughExtractor
from twinslam.frontend.lines import (
    LineConfig,
    LineExtractor,
    LineFeatures,
    LineSegment,
    intersection,
    meeting,
    to_range_bearing,
)
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import (
    FloatArray,
    LandmarkKind,
    Observations,
    RobotDescription,
    ScanSample,
)

Segmenter = Literal["split_merge", "hough"]


@dataclass(frozen=True, slots=True)
class CornerConfig:
    """Corner and door-edge detection (module docstring); lengths in metres.

    - ``segmenter``: ``split_merge`` (the line extractor of the structural compass) or
      ``hough`` (iterative Hough transform with least-squares refinement).
    - ``max_range_m``: features farther from the scanner are dropped.
    - ``edge_margin_rad``: for a scan narrower than a full turn, features within this angle of
      the first or last beam are dropped.
    - ``edge_beams``, ``edge_min_depth_m``: one of the first ``edge_beams`` beams beyond a
      segment end must pass the wall's line by ``edge_min_depth_m`` (perpendicular to it), or
      return nothing where the line is within the scanner's range by ``edge_range_margin_m``,
      for the end to be a door edge; a beam short of the line by as much is an occluder.
    - ``edge_along_std_m``: standard deviation added along the wall to a door edge placed at a
      segment end (the wall's end is rounded or chamfered on this scale).
    - ``door_edges``: detect door edges at all (off: corners only).
    - ``hough``: the iterative Hough transform's options (``segmenter: hough``).
    """

    segmenter: Segmenter = "split_merge"
    max_range_m: float = 4.5
    edge_margin_rad: float = math.radians(5.0)
    edge_beams: int = 3
    edge_min_depth_m: float = 0.05
    edge_range_margin_m: float = 0.3
    edge_along_std_m: float = 0.02
    door_edges: bool = True
    hough: HoughConfig = field(default_factory=HoughConfig)

    def __post_init__(self) -> None:
        require_choice("corners", "segmenter", self.segmenter, ("split_merge", "hough"))
        require_positive(
            "corners",
            max_range_m=self.max_range_m,
            edge_min_depth_m=self.edge_min_depth_m,
            edge_range_margin_m=self.edge_range_margin_m,
        )
        if self.edge_beams < 1:
            raise ConfigError(f"corners.edge_beams must be >= 1, got {self.edge_beams}")
        require_nonnegative(
            "corners", edge_margin_rad=self.edge_margin_rad, edge_along_std_m=self.edge_along_std_m
        )


@dataclass(frozen=True, slots=True)
class CornerFeatures:
    """What one scan gives: the wall segments and the corner / door-edge observations."""

    segments: tuple[LineSegment, ...]
    observations: Observations


class _Feature:
    __slots__ = ("cov", "kind", "point")

    def __init__(self, point: FloatArray, cov: FloatArray, kind: LandmarkKind) -> None:
        self.point, self.cov, self.kind = point, cov, kind


class CornerDetector:
    """Scan -> wall segments -> corner and door-edge observations (module docstring)."""

    def __init__(
        self, config: CornerConfig, lines: LineConfig, robot: RobotDescription
    ) -> None:
        self.config = config
        self.lines = lines
        self._mount: Pose2 = robot.lidar_mount
        self.split_merge = LineExtractor(lines, robot)
        self._hough: HoughExtractor | None = None
        if config.segmenter == "hough":
            self._hough = HoughExtractor(config.hough, lines, robot)

    def segments(self, scan: ScanSample) -> tuple[LineSegment, ...]:
        if self._hough is not None:
            return self._hough.segments(scan)
        return self.split_merge.segments(scan)

    def detect(self, scan: ScanSample, segments: tuple[LineSegment, ...] | None = None
               ) -> CornerFeatures:
        """The features of ``scan``; ``segments`` if already extracted from it."""
        segs = self.segments(scan) if segments is None else segments
        features = self._vertices(segs)
        if self.config.door_edges:
            features += self._edges(scan, segs)
        return CornerFeatures(segs, self._observations(scan, features))


    def features(self, scan: ScanSample, lines: LineFeatures) -> CornerFeatures:
        """The features from a line extraction already made of ``scan``."""
        return self.detect(scan, lines.segments)

    # ------------------------------------------------------------------------------------
    def _vertices(self, segs: tuple[LineSegment, ...]) -> list[_Feature]:
        """Intersections of meeting segment pairs, concave ones corners, convex ones edges."""
        out: list[_Feature] = []
        gap, angle = self.lines.corner_gap_m, self.lines.corner_min_angle_rad
        for i in range(len(segs)):
            for j in range(i + 1, len(segs)):
                a, b = segs[i], segs[j]
                if not meeting(a, b, gap, angle):
                    continue
                p, cov = intersection(a, b)
                kind = LandmarkKind.CORNER if _concave(a, b, p) else LandmarkKind.DOOR_EDGE
                out.append(_Feature(p, cov, kind))
        return out

    def _edges(self, scan: ScanSample, segs: tuple[LineSegment, ...]) -> list[_Feature]:
        """Segment ends with free space beyond (module docstring), not meeting another
        segment."""
        n = len(scan.ranges)
        if n < 2:
            return []
        full = abs(scan.angle_increment) * n >= 2.0 * math.pi - 1.5 * abs(scan.angle_increment)
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        base_to_scan = self._mount.inverse()
        ends = np.array([seg.endpoints for seg in segs]).reshape(-1, 2)
        owner = np.repeat(np.arange(len(segs)), 2)
        near = np.hypot(*(ends[:, None, :] - ends[None, :, :]).transpose(2, 0, 1))
        near = (near <= self.lines.corner_gap_m) & (owner[:, None] != owner[None, :])
        meets = near.any(axis=1)
        out: list[_Feature] = []
        for s_idx, seg in enumerate(segs):
            ends_scan = base_to_scan.apply(seg.endpoints)
            beams = np.round(
                (np.arctan2(ends_scan[:, 1], ends_scan[:, 0]) - scan.angle_min)
                / scan.angle_increment
            ).astype(np.int64)
            if full:
                beams %= n
            for e in (0, 1):
                end = seg.endpoints[e]
                if meets[2 * s_idx + e]:
                    continue
                step = _outward(int(beams[e]), int(beams[1 - e]), n, full)
                found = self._beyond(scan, ranges, seg, int(beams[e]), step, full)
                if found is None:
                    continue
                last, q = found
                out.append(self._edge_at(seg, end if last is None else last, q))
        return out

    def _beyond(
        self,
        scan: ScanSample,
        ranges: FloatArray,
        seg: LineSegment,
        beam: int,
        step: int,
        full: bool,
    ) -> tuple[FloatArray | None, FloatArray] | None:
        """Whether the beams past a segment's end beam pass the wall's line (module
        docstring): ``(last, q)``, the last of them still on the line (``None``: the segment's
        own end) and the point where the first one behind it meets the line; else ``None``."""
        cfg = self.config
        n = len(ranges)
        origin = np.array([self._mount.x, self._mount.y])
        normal = np.array([math.cos(seg.phi_rad), math.sin(seg.phi_rad)])
        last: FloatArray | None = None
        for k in range(1, cfg.edge_beams + 1):
            nxt = beam + k * step
            if full:
                nxt %= n
            elif not 0 <= nxt < n:
                return None  # the field of view cuts the segment here
            angle = scan.angle_min + nxt * scan.angle_increment + self._mount.theta
            direction = np.array([math.cos(angle), math.sin(angle)])
            along = float(direction @ normal)
            if along <= 1e-6:
                return None  # the beam runs away from the wall's line: no evidence
            t_star = (seg.rho_m - float(origin @ normal)) / along
            q = origin + t_star * direction
            reading = float(ranges[nxt])
            if math.isfinite(reading) and scan.range_min <= reading <= scan.range_max:
                depth = (reading - t_star) * along  # behind the line, perpendicular to it
                if depth < -cfg.edge_min_depth_m:
                    return None  # an occluder in front of the wall
                if depth > cfg.edge_min_depth_m:
                    return last, q
                last = q  # the same wall, past a gap the segment did not bridge
            elif t_star + cfg.edge_range_margin_m <= scan.range_max:
                return last, q  # no return where the wall would have been in reach
            else:
                return None  # the wall may go on beyond the scanner's reach
        return None

    def _edge_at(self, seg: LineSegment, end: FloatArray, q: FloatArray) -> _Feature:
        """The door edge between the last hit ``end`` and the next beam's point ``q``."""
        normal = np.array([math.cos(seg.phi_rad), math.sin(seg.phi_rad)])
        tangent = np.array([-normal[1], normal[0]])
        t_end, t_q = float(end @ tangent), float(q @ tangent)
        t_mid = 0.5 * (t_end + t_q)
        p = seg.rho_m * normal + t_mid * tangent
        # the line's offset at tangent position t is d rho - t d phi
        across = seg.rho_var - 2.0 * t_mid * seg.rho_phi_cov + t_mid * t_mid * seg.phi_var
        along = (t_q - t_end) ** 2 / 12.0 + self.config.edge_along_std_m**2
        cov = across * np.outer(normal, normal) + along * np.outer(tangent, tangent)
        return _Feature(p, cov, LandmarkKind.DOOR_EDGE)

    def _observations(self, scan: ScanSample, features: list[_Feature]) -> Observations:
        cfg = self.config
        n = len(scan.ranges)
        first = scan.angle_min
        last = scan.angle_min + (n - 1) * scan.angle_increment
        full = abs(scan.angle_increment) * n >= 2.0 * math.pi - 1.5 * abs(scan.angle_increment)
        base_to_scan = self._mount.inverse()
        ranges: list[float] = []
        bearings: list[float] = []
        covs: list[FloatArray] = []
        kinds: list[int] = []
        for f in features:
            in_scan = base_to_scan.apply(f.point)
            if float(np.hypot(*in_scan)) > cfg.max_range_m:
                continue
            if not full:
                b = math.atan2(float(in_scan[1]), float(in_scan[0]))
                lo, hi = min(first, last), max(first, last)
                if (wrap_angle(b - lo) < cfg.edge_margin_rad
                        or wrap_angle(hi - b) < cfg.edge_margin_rad):
                    continue
            r, bearing, cov = to_range_bearing(f.point, f.cov)
            if r <= 0.0 or not np.all(np.isfinite(cov)) or np.linalg.det(cov) <= 0.0:
                continue
            ranges.append(r)
            bearings.append(bearing)
            covs.append(cov)
            kinds.append(int(f.kind))
        return Observations(
            scan.stamp_ns,
            np.array(ranges, dtype=np.float64),
            np.array(bearings, dtype=np.float64),
            np.array(covs, dtype=np.float64).reshape(-1, 2, 2),
            kinds=np.array(kinds, dtype=np.int64),
        )


def _concave(a: LineSegment, b: LineSegment, p: FloatArray) -> bool:
    """At a concave vertex ``p`` each segment lies on the robot's side of the other's line:
    ``(far end - p) . n < 0`` with ``n`` the other line's normal, which points from the robot
    (the origin) towards its line."""
    def far(seg: LineSegment) -> FloatArray:
        d = np.hypot(*(seg.endpoints - p).T)
        out: FloatArray = seg.endpoints[int(np.argmax(d))]
        return out

    n_a = np.array([math.cos(a.phi_rad), math.sin(a.phi_rad)])
    n_b = np.array([math.cos(b.phi_rad), math.sin(b.phi_rad)])
    return bool((far(b) - p) @ n_a < 0.0 and (far(a) - p) @ n_b < 0.0)


def _outward(k_end: int, k_other: int, n: int, full: bool) -> int:
    """The beam step (+1 or -1) from a segment's end beam away from its other end."""
    d = k_other - k_end
    if full:
        d = (d + n // 2) % n - n // 2
    return -1 if d > 0 else 1

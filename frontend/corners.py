"""Corner and door-edge landmarks from a planar scan's wall segments.

The wall segments come from :class:`~twinslam.frontend.lines.LineExtractor` (split-and-merge
with total-least-squares refinement; Nguyen et al., "A comparison of line extraction algorithms
using 2D laser rangefinder for indoor mobile robotics", IROS 2005) or from the iterative Hough
transform of :mod:`twinslam.frontend.hough`.  Two kinds of point landmark are read off them:

- **Corner** (:attr:`LandmarkKind.CORNER`): two segments whose nearest ends meet within
  ``LineConfig.corner_gap_m`` and whose lines cross at least ``corner_min_angle_rad`` steeply,
  at a *concave* vertex (the robot sees the inner faces of both walls).  Its position is the
  intersection of the two fitted lines, its covariance propagated from both lines'
  (:func:`~twinslam.frontend.vertices.intersection`).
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
from twinslam.frontend.landmarks import LandmarkKind
from twinslam.frontend.lines import LineConfig, LineExtractor, LineFeatures, LineSegment
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import FloatArray, Observations, ScanSample
from twinslam.frontend.vertices import (
    Cov2,
    Point,
    Wall,
    concave,
    end_gaps,
    intersection,
    meeting_pairs,
    to_range_bearing,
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
    """A feature in the base frame: its point, covariance and :class:`LandmarkKind`."""

    __slots__ = ("cov", "kind", "point")

    def __init__(self, point: Point, cov: Cov2, kind: LandmarkKind) -> None:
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
        walls = [Wall.of(s) for s in segs]
        gaps = end_gaps(walls)
        features = self._vertices(walls, gaps)
        if self.config.door_edges:
            features += self._edges(scan, walls, gaps)
        return CornerFeatures(segs, self._observations(scan, features))

    def features(self, scan: ScanSample, lines: LineFeatures) -> CornerFeatures:
        """The features from a line extraction already made of ``scan``."""
        return self.detect(scan, lines.segments)

    # ------------------------------------------------------------------------------------
    def _vertices(self, walls: list[Wall], gaps: list[list[float]]) -> list[_Feature]:
        """Intersections of meeting segment pairs, concave ones corners, convex ones edges."""
        out: list[_Feature] = []
        lc = self.lines
        for i, j in meeting_pairs(walls, gaps, lc.corner_gap_m, lc.corner_min_angle_rad):
            p, cov = intersection(walls[i], walls[j])
            kind = LandmarkKind.CORNER if concave(walls[i], walls[j], p) else (
                LandmarkKind.DOOR_EDGE)
            out.append(_Feature(p, cov, kind))
        return out

    def _edges(
        self, scan: ScanSample, walls: list[Wall], gaps: list[list[float]]
    ) -> list[_Feature]:
        """Segment ends with free space beyond (module docstring), not meeting another
        segment."""
        n = len(scan.ranges)
        if n < 2 or scan.angle_increment == 0.0:
            return []  # no beams beyond an end to look at
        full = abs(scan.angle_increment) * n >= 2.0 * math.pi - 1.5 * abs(scan.angle_increment)
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        out: list[_Feature] = []
        for s_idx, wall in enumerate(walls):
            beams = [self._beam_of(end, scan, n, full) for end in wall.ends]
            for e in (0, 1):
                row = gaps[2 * s_idx + e]
                others = row[: 2 * s_idx] + row[2 * s_idx + 2:]
                if others and min(others) <= self.lines.corner_gap_m:
                    continue  # the end meets another segment
                step = _outward(beams[e], beams[1 - e], n, full)
                found = self._beyond(scan, ranges, wall, beams[e], step, full)
                if found is not None:
                    last, q = found
                    out.append(self._edge_at(wall, wall.ends[e] if last is None else last, q))
        return out

    def _beam_of(self, p: Point, scan: ScanSample, n: int, full: bool) -> int:
        """The index of the beam towards the base-frame point ``p``."""
        m = self._mount
        dx, dy = p[0] - m.x, p[1] - m.y
        c, s = math.cos(m.theta), math.sin(m.theta)
        bearing = math.atan2(-s * dx + c * dy, c * dx + s * dy)
        beam = round((bearing - scan.angle_min) / scan.angle_increment)
        return beam % n if full else beam

    def _beyond(
        self,
        scan: ScanSample,
        ranges: FloatArray,
        wall: Wall,
        beam: int,
        step: int,
        full: bool,
    ) -> tuple[Point | None, Point] | None:
        """Whether the beams past a segment's end beam pass the wall's line (module
        docstring): ``(last, q)``, the last of them still on the line (``None``: the segment's
        own end) and the point where the first one behind it meets the line; else ``None``."""
        cfg = self.config
        n = len(ranges)
        ox, oy = self._mount.x, self._mount.y
        offset = wall.rho - (ox * wall.nx + oy * wall.ny)
        last: Point | None = None
        for k in range(1, cfg.edge_beams + 1):
            nxt = beam + k * step
            if full:
                nxt %= n
            elif not 0 <= nxt < n:
                return None  # the field of view cuts the segment here
            angle = scan.angle_min + nxt * scan.angle_increment + self._mount.theta
            ux, uy = math.cos(angle), math.sin(angle)
            along = ux * wall.nx + uy * wall.ny
            if along <= 1e-6:
                return None  # the beam runs away from the wall's line: no evidence
            t_star = offset / along
            q = (ox + t_star * ux, oy + t_star * uy)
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

    def _edge_at(self, wall: Wall, end: Point, q: Point) -> _Feature:
        """The door edge between the last hit ``end`` and the next beam's point ``q``."""
        nx, ny = wall.nx, wall.ny
        tx, ty = -ny, nx
        t_end, t_q = end[0] * tx + end[1] * ty, q[0] * tx + q[1] * ty
        t_mid = 0.5 * (t_end + t_q)
        var_rho, cov_rp, var_phi = wall.cov
        # the line's offset at tangent position t is d rho - t d phi
        across = var_rho - 2.0 * t_mid * cov_rp + t_mid * t_mid * var_phi
        along = (t_q - t_end) ** 2 / 12.0 + self.config.edge_along_std_m**2
        point = (wall.rho * nx + t_mid * tx, wall.rho * ny + t_mid * ty)
        cov = (across * nx * nx + along * tx * tx, across * nx * ny + along * tx * ty,
               across * ny * ny + along * ty * ty)
        return _Feature(point, cov, LandmarkKind.DOOR_EDGE)

    def _observations(self, scan: ScanSample, features: list[_Feature]) -> Observations:
        cfg = self.config
        n = len(scan.ranges)
        first = scan.angle_min
        last = scan.angle_min + (n - 1) * scan.angle_increment
        lo, hi = min(first, last), max(first, last)
        full = abs(scan.angle_increment) * n >= 2.0 * math.pi - 1.5 * abs(scan.angle_increment)
        m = self._mount
        c, s = math.cos(m.theta), math.sin(m.theta)
        rows: list[tuple[float, float, float, float, float, float]] = []
        kinds: list[int] = []
        for f in features:
            dx, dy = f.point[0] - m.x, f.point[1] - m.y
            sx, sy = c * dx + s * dy, -s * dx + c * dy  # in the scanner's frame
            if math.hypot(sx, sy) > cfg.max_range_m:
                continue
            if not full:
                b = math.atan2(sy, sx)
                if (wrap_angle(b - lo) < cfg.edge_margin_rad
                        or wrap_angle(hi - b) < cfg.edge_margin_rad):
                    continue
            if math.hypot(*f.point) <= 0.0:
                continue
            r, bearing, (c_rr, c_rb, c_bb) = to_range_bearing(f.point, f.cov)
            if not (math.isfinite(c_rr) and math.isfinite(c_rb) and math.isfinite(c_bb)
                    and c_rr * c_bb - c_rb * c_rb > 0.0):
                continue
            rows.append((r, bearing, c_rr, c_rb, c_rb, c_bb))
            kinds.append(int(f.kind))
        table = np.array(rows, dtype=np.float64).reshape(-1, 6)
        return Observations(
            scan.stamp_ns,
            table[:, 0].copy(),
            table[:, 1].copy(),
            table[:, 2:].reshape(-1, 2, 2),
            kinds=np.array(kinds, dtype=np.int64),
        )


def _outward(k_end: int, k_other: int, n: int, full: bool) -> int:
    """The beam step (+1 or -1) from a segment's end beam away from its other end."""
    d = k_other - k_end
    if full:
        d = (d + n // 2) % n - n // 2
    return -1 if d > 0 else 1

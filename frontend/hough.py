"""Wall segments by an iterative Hough transform with least-squares refinement.

The Hough transform (Duda & Hart, "Use of the Hough transformation to detect lines and curves
in pictures", CACM 15(1), 1972) lets every scan point vote for the lines
``rho = x cos(theta) + y sin(theta)`` through it, ``theta`` in ``[0, pi)`` at
``theta_step_rad``, ``rho`` binned at ``rho_step_m``; the most voted cell is the best supported
line.  Done iteratively, the points within ``inlier_distance_m`` of that line are taken out and
the transform repeated on the rest, until the best cell has fewer than ``LineConfig.min_points``
votes or ``max_lines`` lines were taken: a strong wall no longer drowns a weaker one.  Each
line's points are cut into runs where consecutive points (in scan order) are farther apart than
``LineConfig.max_gap_m``; a run with at least ``min_points`` points, ``min_length_m`` long, is
refined by the total-least-squares fit of :func:`~twinslam.frontend.linefit.fit_lines` (with its
first-order variances) and kept when its residual RMS is within ``max_rms_m``.

The alternative to split-and-merge (:class:`~twinslam.frontend.lines.LineExtractor`) that
Nguyen et al. (IROS 2005) compare it with; ``bench/bench_corners.py`` compares the two on the
same scans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from twinslam.frontend.checks import require_positive
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.linefit import LineSegment, fit_lines
from twinslam.frontend.lines import LineConfig
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray, ScanSample


@dataclass(frozen=True, slots=True)
class HoughConfig:
    """Resolution and stopping rule of the iterative Hough transform (module docstring)."""

    theta_step_rad: float = math.radians(1.0)
    rho_step_m: float = 0.02
    inlier_distance_m: float = 0.05
    max_range_m: float = 8.0
    max_lines: int = 12

    def __post_init__(self) -> None:
        require_positive(
            "hough",
            theta_step_rad=self.theta_step_rad,
            rho_step_m=self.rho_step_m,
            inlier_distance_m=self.inlier_distance_m,
            max_range_m=self.max_range_m,
        )
        if self.max_lines < 1:
            raise ConfigError(f"hough.max_lines must be >= 1, got {self.max_lines}")


class HoughExtractor:
    """Scan -> wall segments in the base frame by the iterative Hough transform."""

    def __init__(self, config: HoughConfig, lines: LineConfig, robot: RobotDescription) -> None:
        self.config = config
        self.lines = lines
        self._mount: Pose2 = robot.lidar_mount
        self._theta = np.arange(0.0, math.pi, config.theta_step_rad)
        self._cos, self._sin = np.cos(self._theta), np.sin(self._theta)
        self._n_rho = 2 * math.ceil(config.max_range_m / config.rho_step_m) + 1
        self._offsets = self._n_rho * np.arange(len(self._theta))

    def segments(self, scan: ScanSample) -> tuple[LineSegment, ...]:
        cfg, lc = self.config, self.lines
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        angles = scan.angles()
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(ranges) & (ranges >= max(scan.range_min, 1e-6))
            valid &= (ranges <= scan.range_max) & (ranges <= cfg.max_range_m)
        idx = np.flatnonzero(valid)
        if len(idx) < lc.min_points:
            return ()
        local = np.column_stack([ranges[idx] * np.cos(angles[idx]),
                                 ranges[idx] * np.sin(angles[idx])])
        points = self._mount.apply(local)
        # every point's vote in every theta column, once: a line's inliers then take theirs
        # back, which leaves the votes of the points that are left
        rho = points[:, 0:1] * self._cos[None, :] + points[:, 1:2] * self._sin[None, :]
        half = self._n_rho // 2
        bins = np.clip(np.round(rho / cfg.rho_step_m).astype(np.int64) + half,
                       0, self._n_rho - 1)
        flat = bins + self._offsets[None, :]
        cells = self._n_rho * len(self._theta)
        votes = np.bincount(flat.ravel(), minlength=cells)
        left = np.ones(len(points), dtype=bool)
        remaining = len(points)
        runs: list[FloatArray] = []
        for _ in range(cfg.max_lines):
            if remaining < lc.min_points:
                break
            best = int(votes.argmax())
            if votes[best] < lc.min_points:
                break
            t, r = divmod(best, self._n_rho)
            line_rho = (r - half) * cfg.rho_step_m
            dist = np.abs(points[:, 0] * self._cos[t] + points[:, 1] * self._sin[t] - line_rho)
            inliers = np.flatnonzero(left & (dist <= cfg.inlier_distance_m))
            left[inliers] = False
            remaining -= len(inliers)
            votes -= np.bincount(flat[inliers].ravel(), minlength=cells)
            runs.extend(self._runs(points[inliers]))
        x = np.concatenate([run[:, 0] for run in runs]) if runs else np.zeros(0)
        y = np.concatenate([run[:, 1] for run in runs]) if runs else np.zeros(0)
        ends = np.cumsum([0, *(len(run) for run in runs)]).tolist()
        pieces = [[(a, b)] for a, b in pairwise(ends)]
        return tuple(fit_lines(x, y, pieces, lc.range_std_m, min_length_m=lc.min_length_m,
                               max_rms_m=lc.max_rms_m))

    def _runs(self, pts: FloatArray) -> list[FloatArray]:
        """The runs of one Hough line's points (in scan order) with at least ``min_points``:
        each is refined by least squares."""
        lc = self.lines
        if len(pts) < lc.min_points:
            return []
        gaps = np.hypot(*np.diff(pts, axis=0).T) > lc.max_gap_m
        return [run for run in np.split(pts, np.flatnonzero(gaps) + 1)
                if len(run) >= lc.min_points]

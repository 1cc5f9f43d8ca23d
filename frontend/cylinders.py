"""Lidar cylinder detector: one planar scan in, range-bearing cylinder observations out.

Pipeline (every step vectorised over the beams and over the clusters of one scan):

1. **Points.**  Beam ``i`` at angle ``a_i = angle_min + i * angle_increment`` with range ``r_i``
   becomes ``p_i = r_i (cos a_i, sin a_i)`` in the ``base_scan`` frame.  NaN, +/-inf, 0 and
   out-of-limits returns are dropped and counted (:class:`DroppedCounts`).
2. **Clusters.**  Consecutive valid points belong to one cluster while the Euclidean gap between
   neighbours is at most :attr:`DetectorConfig.cluster_gap_m` and at most
   :attr:`DetectorConfig.max_missing_beams` beams between them gave no valid return.  When the
   scan covers the full circle the last and first points are neighbours too, so a cylinder on
   the 0-degree beam is one cluster (the point sequence is rotated to start at a cluster
   boundary).  Clusters of fewer than :attr:`DetectorConfig.min_points` points are dropped, and
   so are clusters whose end-to-end chord is wider than a cylinder can be (``2 R_max`` plus
   noise slack).
3. **Inscribed-angle test** (Xavier, Pacheco, Castro, Ruano & Nunes, "Fast line, arc/circle and
   leg detection from laser scan data in a Player driver", ICRA 2005, section III-C): each
   interior point ``P`` of an arc sees the chord between the cluster's end points ``A``, ``B``
   under the same inscribed angle ``angle(A P B)``, between 90 degrees (half the circle
   visible) and 180 degrees (a flat arc) for a cylinder seen from outside.  A cluster passes when
   the mean angle lies in ``[inscribed_angle_min_rad, inscribed_angle_max_rad]`` and their
   standard deviation is at most ``inscribed_angle_std_max_rad``: a straight wall gives ~180
   degrees, a corner a wide spread.  The angle at ``P`` moves by about ``sigma / |PA|`` under
   range noise ``sigma``, so the test is applied only to clusters whose chord is at least
   ``inscribed_min_chord_m``, and points nearer an end than ``inscribed_end_fraction`` of the
   chord are left out of its statistics (Xavier et al. worked with millimetre noise; at 1 cm and
   a 5 cm chord the angles of a true cylinder range over 75-175 degrees, measured).
4. **Circle fit**: the "hyperaccurate" algebraic fit of Al-Sharadqah & Chernov, "Error analysis for
   circle fitting algorithms", Electronic Journal of Statistics 3 (2009) 886-911, section 7, solved
   by SVD as the authors recommend (:mod:`twinslam.frontend.circle_fit`).  The centre reported is
   then that of the geometric least-squares circle of a fixed radius (:func:`refine_fixed_radius`):
   either the landmarks' known radius, or (default) the radius from the angle the cluster subtends,
   ``R = D sin(W / 2)`` (:attr:`DetectorConfig.radius_from_beam_width`).  With 1 cm range noise on
   4-10 cm cylinders the free three-parameter fit leaves centre errors of several centimetres along
   the line of sight; the beam span pins the radius to a few millimetres, because the edge beams
   graze the cylinder.  Each residual is taken less its second-order mean ``var(e_t) / (2 R)``
   (noisy points look outside the circle; :func:`second_order_offsets`).  At the fewest beams
   the detector accepts (``min_points``) the span is censored: a cylinder that subtends fewer
   beams is detected only in the frames whose beams happen to give it the minimum, so its width
   radius is too large in every one of them, an error successive sightings share.  There
   (:attr:`DetectorConfig.radius_prior_fit`) centre and radius are fitted together to the
   points, the width radius as their prior (:func:`refine_with_radius_prior`): the depth at
   which the edge beams hit the cylinder refines the radius.
5. **Filters**: radius within ``[min_radius_m, max_radius_m]`` (and the free fit's radius
   consistent with it where the free fit is informative), RMS geometric residual
   of the final circle at most ``max_fit_rmse_m``, and the arc convex towards the sensor (the
   centre farther from the sensor than the mean point range: the inside of an arena corner can
   fit a small circle but is seen from the wrong side), and no nearer return on the beam just
   beyond either end (a partial arc, half hidden behind something, would give a biased
   centre).  With a known radius the cluster's bearing span must also match the cylinder's.
6. **Output** in the robot base frame: ``c_base = T_base_scan c`` with ``T_base_scan =
   robot.lidar_mount``, as range-bearing ``(|c_base|, atan2)`` with covariance
   ``G Sigma_c G^T`` (``G`` the Jacobian of range-bearing w.r.t. the centre).  ``Sigma_c`` is
   the first-order covariance of the fixed-radius fit under the beam noise model
   (:func:`center_covariances`), plus, for the width radius, ``var(R) s s^T`` along the line of
   sight ``s`` (``var(R) = (D cos(W/2) / 2)^2 inc^2 / 6``: the span is the subtended angle to
   within a beam), plus ``center_std_floor_m^2 I``; for a prior fit the centre block of the
   inverse of its Gauss-Newton information, plus the floor.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

from twinslam.frontend.checks import require_nonnegative
from twinslam.frontend.circle_fit import (
    center_covariances,
    empty_float,
    fit_circles,
    normal_variances,
    offsets_of,
    refine_fixed_radius,
    refine_with_radius_prior,
    sums,
    tangential_variances,
)
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.se2 import wrap_angles
from twinslam.frontend.types import FloatArray, IntArray, Observations, RobotDescription, ScanSample

log = logging.getLogger(__name__)

#: A scan covers the full circle when ``n |angle_increment|`` is within this fraction of one
#: increment of ``2 pi`` (then the last beam neighbours the first).
_FULL_CIRCLE_SLACK = 0.5
#: Gauss-Newton steps when the radius follows the centre distance (width radius).
_WIDTH_ITERATIONS = 8


@dataclass(frozen=True, slots=True)
class DetectorConfig:
    """Thresholds of the cylinder detector; defaults suit a TurtleBot3 Burger's LDS-01 lidar
    (360 beams of 1 degree, 0.12-3.5 m, about 1 cm range noise) among cylinders of 3-25 cm
    radius.

    - ``min_range_m`` / ``max_range_m``: returns outside ``[max(min_range_m, scan.range_min),
      min(max_range_m, scan.range_max)]`` are dropped (LDS-01 specification: 0.12-3.5 m).
    - ``cluster_gap_m``: largest Euclidean distance between consecutive points of one cluster.
      At 3 m the 1-degree beams are 5.2 cm apart on a surface facing the sensor and about twice
      that at a cylinder's grazing edge; 0.15 m keeps a cylinder's points together (0.1 m split
      0.1 % of the simulated cylinders) while a depth step of more than 0.15 m to what lies
      behind separates them.  A cylinder closer than that to a wall merges with it and is lost.
    - ``max_missing_beams``: a cluster bridges at most this many consecutive beams without a
      valid return (a dropout on a dark or shiny surface); a longer run ends it.
    - ``min_points``: fewest points of a cluster that may become a cylinder; 4 leaves one degree
      of freedom over the three circle parameters.
    - ``chord_slack_m``: a cluster's end-to-end distance may exceed the largest diameter
      (``2 known_radius_m``, else ``2 max_radius_m``) by this much (noise on the two ends).
    - ``inscribed_angle_min_rad`` / ``inscribed_angle_max_rad``: accepted mean inscribed angle
      (Xavier et al.: 90-135 degrees); 80-140 degrees here, widened further by the noise slack
      below.  A straight wall gives 180 degrees.
    - ``inscribed_angle_std_max_rad``: largest spread of the inscribed angles beyond what
      range noise explains (Xavier et al.: 8.6 degrees at millimetre noise; 15 degrees here).
    - ``inscribed_noise_sigmas``: the mean bounds are widened, and the spread bound grows, by
      this many standard deviations of the angle noise that ``range_std_m`` causes at each
      point (``range_std * sqrt(1/|PA|^2 + 1/|PB|^2)``): on a 4-beam cluster 2.5 m away that is
      15 degrees, on a 20-beam cluster at 0.5 m 2 degrees.
    - ``inscribed_min_chord_m``: clusters with a shorter chord skip the inscribed-angle test.
    - ``inscribed_end_fraction``: interior points within this fraction of the chord from either
      end are left out of the inscribed-angle statistics.
    - ``min_radius_m`` / ``max_radius_m``: accepted radius (of the radius used, and of the free
      Hyper fit where that is informative: see ``free_radius_min_points``).
    - ``free_radius_min_points``: the free fit's radius is checked (bounds and agreement) only on
      clusters of at least this many points and a chord of ``inscribed_min_chord_m``; on fewer
      points at 1 cm noise it is noise (4 points of a 9 cm cylinder at 2.5 m: anything from a
      line to 3 cm).
    - ``radius_agreement``: there, the free radius may differ from the radius used by at most
      this fraction of it (rejects pieces of larger curves).
    - ``known_radius_m``: radius of the landmarks when they are all alike (nusim's 38 mm
      obstacles, for example): the centre then comes from the fixed-radius fit and the
      cluster's bearing span must match ``2 asin(R / D)``.  ``None`` (default): unknown or
      mixed sizes.
    - ``radius_from_beam_width``: with ``known_radius_m`` unset, take the radius from the
      angle the cluster subtends, ``R = D sin(W / 2)`` with ``W`` the bearing span of its beams
      plus one increment and ``D`` the centre distance, alternating with the fixed-radius
      centre fit (default).  The edge beams of a cylinder graze it, so ``W`` is known to about
      one beam whatever the range noise, while the curvature of 4-10 points with 1 cm noise
      barely constrains ``R``: on the simulated ``landmark_field`` this halves the centre error
      of the free Hyper fit (``False``: centre and radius of the Hyper fit).
    - ``max_fit_rmse_m``: largest RMS distance of the points from the final circle (three
      times the lidar's range noise).
    - ``min_visible_fraction`` / ``max_extra_beams`` (with ``known_radius_m``): the cluster's
      bearing span must be at least this fraction of ``2 asin(R / D)`` less one beam, and at
      most that plus this many beam increments (a piece of wall can span more).
    - ``occlusion_margin_m``: a cluster whose neighbouring beam (just beyond either end)
      returns from something at least this much nearer is occluded: a partial arc, dropped.
    - ``range_std_m``: standard deviation of one beam's range [m] (LDS-01: 1 cm) and
      ``beam_angle_std_rad``: of its direction, the inputs of the centre covariance model.
    - ``center_std_floor_m``: isotropic standard deviation added to every centre [m] for what
      the first-order point-noise model leaves out (its nonlinearity on clusters of 4-6 points,
      a landmark not perfectly round).
    - ``radius_prior_fit``: with the width radius, fit centre and radius of the clusters of
      ``min_points`` beams together to the points, the width radius as a prior (step 4 of the
      module docstring): their range errors are then less shared by successive sightings, which
      a consistency study needs, while on few, noisy points the centre itself can be worse.
      ``False`` (default): the width radius alone, as on every other cluster.
    """

    min_range_m: float = 0.12
    max_range_m: float = 3.5
    cluster_gap_m: float = 0.15
    max_missing_beams: int = 1
    min_points: int = 4
    chord_slack_m: float = 0.04
    inscribed_angle_min_rad: float = math.radians(80.0)
    inscribed_angle_max_rad: float = math.radians(140.0)
    inscribed_angle_std_max_rad: float = math.radians(15.0)
    inscribed_noise_sigmas: float = 2.0
    inscribed_min_chord_m: float = 0.1
    inscribed_end_fraction: float = 0.2
    min_radius_m: float = 0.03
    max_radius_m: float = 0.25
    free_radius_min_points: int = 8
    radius_agreement: float = 1.0
    known_radius_m: float | None = None
    radius_from_beam_width: bool = True
    max_fit_rmse_m: float = 0.03
    min_visible_fraction: float = 0.6
    max_extra_beams: float = 1.5
    occlusion_margin_m: float = 0.05
    range_std_m: float = 0.01
    beam_angle_std_rad: float = 0.001
    center_std_floor_m: float = 0.003
    radius_prior_fit: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if (value is None and f.name == "known_radius_m") or f.name in (
                "radius_from_beam_width",
                "radius_prior_fit",
            ):
                continue
            require_nonnegative("DetectorConfig", **{f.name: value})
        if not isinstance(self.max_missing_beams, int):
            raise ConfigError("DetectorConfig.max_missing_beams must be an integer")
        if not isinstance(self.min_points, int) or self.min_points < 3:
            raise ConfigError(
                f"DetectorConfig.min_points must be an integer >= 3 (a circle has three "
                f"parameters), got {self.min_points!r}"
            )
        pairs = (
            ("min_range_m", "max_range_m"),
            ("inscribed_angle_min_rad", "inscribed_angle_max_rad"),
            ("min_radius_m", "max_radius_m"),
        )
        for lo, hi in pairs:
            if getattr(self, lo) >= getattr(self, hi):
                raise ConfigError(f"DetectorConfig.{lo} must be below DetectorConfig.{hi}")
        for name in ("cluster_gap_m", "range_std_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"DetectorConfig.{name} must be positive")
        if self.known_radius_m is not None and self.known_radius_m <= 0:
            raise ConfigError("DetectorConfig.known_radius_m must be positive (or None)")
        if self.inscribed_end_fraction >= 0.5:
            raise ConfigError("DetectorConfig.inscribed_end_fraction must be below 0.5")
        if self.inscribed_angle_max_rad > math.pi:
            raise ConfigError("DetectorConfig.inscribed_angle_max_rad must be at most pi")

    @property
    def max_chord_m(self) -> float:
        """Widest cluster (end to end) that may be a cylinder [m]."""
        r = self.known_radius_m if self.known_radius_m is not None else self.max_radius_m
        return 2.0 * r + self.chord_slack_m


@dataclass(frozen=True, slots=True)
class DroppedCounts:
    """What one scan lost, and why.

    Beams: ``nan``, ``inf`` (either sign), ``zero`` (no return) and ``out_of_limits`` (outside
    the range limits, negative ranges included).  Clusters, by the first test each failed:
    ``too_few_points``, ``too_wide`` (chord beyond a diameter), ``inscribed_angle``,
    ``degenerate_fit`` (collinear points: no finite circle), ``radius``, ``fit_rmse``,
    ``concave`` (seen from inside the circle), ``angular_width`` (the cluster's bearing span
    disagrees with the fitted cylinder's: a partial arc, occluded or flat, or a wall piece).
    """

    nan: int = 0
    inf: int = 0
    zero: int = 0
    out_of_limits: int = 0
    too_few_points: int = 0
    too_wide: int = 0
    inscribed_angle: int = 0
    degenerate_fit: int = 0
    radius: int = 0
    fit_rmse: int = 0
    concave: int = 0
    angular_width: int = 0
    partial_arc: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}

    @property
    def beams(self) -> int:
        """Beams dropped before clustering."""
        return self.nan + self.inf + self.zero + self.out_of_limits

    @property
    def clusters(self) -> int:
        """Clusters that did not become detections."""
        return sum(
            v for k, v in self.as_dict().items() if k not in ("nan", "inf", "zero", "out_of_limits")
        )


@dataclass(frozen=True, slots=True)
class Detections:
    """The cylinders found in one scan.

    - ``observations``: range-bearing of the centres in the robot **base** frame, with the
      ``(range, bearing)`` covariance of :func:`center_covariances` and ``radius_m`` set.
    - ``centers_base``: ``(k, 2)`` centres [m] in the base frame.
    - ``radii_m``: ``(k,)`` radii (the free fit's, or ``known_radius_m``);
      ``fit_rmse_m``: ``(k,)`` RMS point-to-circle distance of the final circle.
    - ``beam_counts``: ``(k,)`` points in each cylinder's cluster.
    - ``dropped``: beams and clusters discarded, by reason.
    """

    observations: Observations
    centers_base: FloatArray
    radii_m: FloatArray
    fit_rmse_m: FloatArray
    beam_counts: IntArray
    dropped: DroppedCounts = field(default_factory=DroppedCounts)

    def __len__(self) -> int:
        return len(self.radii_m)


class CylinderDetector:
    """Scan -> cylinder detections in the base frame (see the module docstring for the model).

    ``detect`` is a pure function of the scan: the detector keeps no state between scans.
    """

    def __init__(
        self, config: DetectorConfig | None = None, robot: RobotDescription | None = None
    ) -> None:
        self.config = config if config is not None else DetectorConfig()
        self.robot = robot if robot is not None else RobotDescription()
        self._mount = self.robot.lidar_mount

    # ----------------------------------------------------------------------------------------
    @staticmethod
    def _check(scan: ScanSample) -> FloatArray:
        """The ranges as a 1-D float array, or an InputError naming the bad field."""
        where = f"scan at {scan.stamp_ns} ns"
        for name in ("angle_min", "angle_increment", "range_min", "range_max"):
            value = getattr(scan, name)
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.floating, np.integer)
            ):
                raise InputError(f"{where}: {name} must be a number, got {value!r}")
            if not math.isfinite(float(value)):
                raise InputError(f"{where}: {name} is not finite ({value!r})")
        if scan.range_min < 0 or scan.range_max <= scan.range_min:
            raise InputError(
                f"{where}: range limits must satisfy 0 <= range_min < range_max, got "
                f"range_min={scan.range_min!r}, range_max={scan.range_max!r}"
            )
        try:
            ranges = np.asarray(scan.ranges, dtype=np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"{where}: ranges are not numbers") from exc
        if ranges.ndim != 1:
            raise InputError(f"{where}: ranges must be one-dimensional, got shape {ranges.shape}")
        n = len(ranges)
        inc = abs(float(scan.angle_increment))
        if n > 1:
            if inc == 0:
                raise InputError(f"{where}: angle_increment is 0 with {n} beams")
            if (n - 1) * inc > 2.0 * math.pi * (1.0 + 1e-9):
                raise InputError(
                    f"{where}: {n} ranges at angle_increment {scan.angle_increment!r} rad span "
                    f"{(n - 1) * inc:.6g} rad, more than a full turn: the ranges do not match "
                    f"the angles"
                )
        return ranges

    def _empty(self, stamp_ns: int, counts: dict[str, int]) -> Detections:
        obs = Observations(
            stamp_ns, empty_float(), empty_float(), empty_float(2, 2), None, empty_float()
        )
        return Detections(
            obs,
            empty_float(2),
            empty_float(),
            empty_float(),
            np.zeros(0, dtype=np.int64),
            DroppedCounts(**counts),
        )

    def _prior_fit(
        self,
        pts: FloatArray,
        sizes: IntArray,
        dirs: FloatArray,
        ranges_m: FloatArray,
        centers: FloatArray,
        radii: FloatArray,
        sin_half: FloatArray,
        radius_var: FloatArray,
        tangential_var: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Centre and radius fitted together, the width radius as their prior
        (:func:`refine_with_radius_prior`), the points weighted by the beam noise model."""
        cfg = self.config
        owner = np.repeat(np.arange(len(sizes)), sizes)
        diff = pts - centers[owner]
        normals = diff / np.maximum(np.hypot(diff[:, 0], diff[:, 1]), 1e-12)[:, None]
        point_var = normal_variances(
            normals,
            dirs,
            ranges_m,
            range_std_m=cfg.range_std_m,
            beam_angle_std_rad=cfg.beam_angle_std_rad,
        )
        return refine_with_radius_prior(
            pts,
            sizes,
            centers,
            radii,
            point_var,
            sin_half,
            radius_var,
            tangential_var=tangential_var,
        )

    def _tangential(
        self,
        pts: FloatArray,
        sizes: IntArray,
        dirs: FloatArray,
        ranges_m: FloatArray,
        centers: FloatArray,
    ) -> FloatArray:
        """Each point's noise variance across the normal of the circle about ``centers``
        (:func:`tangential_variances`), for the second-order correction of the fits."""
        owner = np.repeat(np.arange(len(sizes)), sizes)
        diff = pts - centers[owner]
        normals = diff / np.maximum(np.hypot(diff[:, 0], diff[:, 1]), 1e-12)[:, None]
        return tangential_variances(
            normals,
            dirs,
            ranges_m,
            range_std_m=self.config.range_std_m,
            beam_angle_std_rad=self.config.beam_angle_std_rad,
        )

    # ----------------------------------------------------------------------------------------
    def detect(self, scan: ScanSample) -> Detections:
        """The cylinders in ``scan``.

        Any mix of NaN, inf, 0 and out-of-range returns gives detections (possibly none) with
        the drops counted; non-finite scan metadata or ranges that cannot belong to the angles
        raise :class:`InputError`.
        """
        cfg = self.config
        ranges = self._check(scan)
        n = len(ranges)
        nan = np.isnan(ranges)
        inf = np.isinf(ranges)
        zero = ranges == 0.0
        lo = max(cfg.min_range_m, float(scan.range_min))
        hi = min(cfg.max_range_m, float(scan.range_max))
        finite = ~(nan | inf | zero)
        in_limits = (
            finite & (np.where(finite, ranges, lo) >= lo) & (np.where(finite, ranges, hi) <= hi)
        )
        counts = {
            "nan": int(nan.sum()),
            "inf": int(inf.sum()),
            "zero": int(zero.sum()),
            "out_of_limits": int(finite.sum() - in_limits.sum()),
        }
        idx = np.flatnonzero(in_limits)
        m = len(idx)
        if m < cfg.min_points:
            counts["too_few_points"] = 1 if m > 0 else 0
            return self._empty(scan.stamp_ns, counts)

        inc = float(scan.angle_increment)
        angles = float(scan.angle_min) + inc * idx.astype(np.float64)
        r = ranges[idx]
        beam = idx
        dirs = np.column_stack([np.cos(angles), np.sin(angles)])
        pts = dirs * r[:, None]

        # --- clusters, with the wrap-around of a full-circle scan ----------------------------
        full_circle = n * abs(inc) >= 2.0 * math.pi - _FULL_CIRCLE_SLACK * abs(inc)
        nxt = np.roll(pts, -1, axis=0)
        beam_step = (np.roll(idx, -1) - idx) % n  # beams from each point to the next
        breaks = (np.hypot(nxt[:, 0] - pts[:, 0], nxt[:, 1] - pts[:, 1]) > cfg.cluster_gap_m) | (
            beam_step > 1 + cfg.max_missing_beams
        )
        if not full_circle:
            breaks[-1] = True  # no neighbour after the last beam
        if breaks.any() and not breaks[-1]:
            # the last cluster continues into the first: start the sequence at a boundary
            order = np.roll(np.arange(m), -(int(np.argmax(breaks)) + 1))
            pts, dirs, r, angles = pts[order], dirs[order], r[order], angles[order]
            beam = beam[order]
            breaks = breaks[order]
        if not breaks.any():
            breaks[-1] = True  # one closed ring of points: a single cluster
        ends = np.flatnonzero(breaks) + 1
        sizes = ends - np.concatenate(([0], ends[:-1]))

        def keep(mask: NDArray[np.bool_]) -> None:
            nonlocal pts, dirs, r, angles, beam, sizes
            per_point = np.repeat(mask, sizes)
            pts, dirs, r, angles = pts[per_point], dirs[per_point], r[per_point], angles[per_point]
            beam = beam[per_point]
            sizes = sizes[mask]

        big = sizes >= cfg.min_points
        counts["too_few_points"] = int((~big).sum())
        keep(big)
        if len(sizes) == 0:
            return self._empty(scan.stamp_ns, counts)
        offsets = offsets_of(sizes)
        first, last = pts[offsets], pts[offsets + sizes - 1]
        chord = np.hypot(last[:, 0] - first[:, 0], last[:, 1] - first[:, 1])
        narrow = chord <= cfg.max_chord_m
        counts["too_wide"] = int((~narrow).sum())
        keep(narrow)
        chord = chord[narrow]
        k_count = len(sizes)
        if k_count == 0:
            return self._empty(scan.stamp_ns, counts)

        # --- inscribed-angle test (Xavier et al. 2005) ---------------------------------------
        offsets = offsets_of(sizes)
        owner = np.repeat(np.arange(k_count), sizes)
        to_a = pts[offsets][owner] - pts
        to_b = pts[offsets + sizes - 1][owner] - pts
        cross = np.abs(to_a[:, 0] * to_b[:, 1] - to_a[:, 1] * to_b[:, 0])
        angle = np.arctan2(cross, np.sum(to_a * to_b, axis=1))
        near = (cfg.inscribed_end_fraction * chord)[owner]
        interior = (np.hypot(to_a[:, 0], to_a[:, 1]) > near) & (
            np.hypot(to_b[:, 0], to_b[:, 1]) > near
        )
        weight = interior.astype(np.float64)
        n_int = sums(weight, offsets)
        safe_n = np.maximum(n_int, 1.0)
        mean = sums(weight * angle, offsets) / safe_n
        spread = np.sqrt(sums(weight * (angle - mean[owner]) ** 2, offsets) / safe_n)
        # what range noise alone spreads the angles by: d(angle) ~ sigma (1/|PA| + 1/|PB|)
        inv_a = 1.0 / np.maximum(np.hypot(to_a[:, 0], to_a[:, 1]), 1e-9)
        inv_b = 1.0 / np.maximum(np.hypot(to_b[:, 0], to_b[:, 1]), 1e-9)
        noise_var = sums(weight * (inv_a**2 + inv_b**2), offsets) / safe_n * cfg.range_std_m**2
        # (the end points' noise is common to every angle of a cluster: no 1/n for the mean)
        slack = cfg.inscribed_noise_sigmas * np.sqrt(noise_var)
        allowed = np.sqrt(
            cfg.inscribed_angle_std_max_rad**2 + cfg.inscribed_noise_sigmas**2 * noise_var
        )
        arc_like = (
            (n_int > 0)
            & (mean >= cfg.inscribed_angle_min_rad - slack)
            & (mean <= cfg.inscribed_angle_max_rad + slack)
            & (spread <= allowed)
        )
        ok_angle = arc_like | (chord < cfg.inscribed_min_chord_m)
        counts["inscribed_angle"] = int((~ok_angle).sum())
        keep(ok_angle)
        k_count = len(sizes)
        if k_count == 0:
            return self._empty(scan.stamp_ns, counts)

        # --- circle fits and the geometric filters -------------------------------------------
        offsets = offsets_of(sizes)
        owner = np.repeat(np.arange(k_count), sizes)
        last_of = offsets + sizes - 1
        fixed = cfg.known_radius_m is not None or cfg.radius_from_beam_width
        # the free fit's radius is only informative on long chords of many points (see
        # free_radius_min_points); with a fixed or width radius only those clusters need it
        long_chord = (chord[ok_angle] >= cfg.inscribed_min_chord_m) & (
            sizes >= cfg.free_radius_min_points
        )
        fit_these = long_chord if fixed else np.ones(k_count, dtype=bool)
        free_c = np.zeros((k_count, 2))
        free_r = np.full(k_count, np.nan)
        if fit_these.any():
            fits = fit_circles(pts[np.repeat(fit_these, sizes)], sizes[fit_these])
            free_c[fit_these], free_r[fit_these] = fits.centers, fits.radii
        finite_fit = np.isfinite(free_r)
        free_r = np.where(finite_fit, free_r, 0.0)
        seen = np.abs(wrap_angles(angles[last_of] - angles[offsets])) + abs(inc)
        radius_var = np.zeros(k_count)
        joint_cov: FloatArray | None = None  # (centre, radius) covariance of the prior fit
        if fixed:
            mean_pt = sums(pts, offsets) / sizes[:, None]
            norm = np.maximum(np.hypot(mean_pt[:, 0], mean_pt[:, 1]), 1e-12)
            half = np.minimum(0.5 * seen, 0.5 * math.pi)
            if cfg.known_radius_m is not None:
                radii = np.full(k_count, cfg.known_radius_m)
                start = mean_pt * ((norm + radii) / norm)[:, None]
                tvar = self._tangential(pts, sizes, dirs, r, start)
                centers, radii = refine_fixed_radius(pts, sizes, radii, start, tangential_var=tvar)
            else:
                # D = r_front + R and R = D sin(W / 2): the first guess of the radius
                guess = norm * np.sin(half) / np.maximum(1.0 - np.sin(half), 1e-3)
                start = mean_pt * ((norm + guess) / norm)[:, None]
                tvar = self._tangential(pts, sizes, dirs, r, start)
                centers, radii = refine_fixed_radius(
                    pts,
                    sizes,
                    guess,
                    start,
                    half_angle_rad=half,
                    tangential_var=tvar,
                    iterations=_WIDTH_ITERATIONS,
                )
            if cfg.known_radius_m is None:
                # the bearing span is the subtended angle to within about one beam: W ~ n inc
                # with an error of variance inc^2 / 6, and dR = (D / 2) cos(W / 2) dW
                dist_c = np.hypot(centers[:, 0], centers[:, 1])
                radius_var = (0.5 * dist_c * np.cos(half)) ** 2 * inc**2 / 6.0
                # at the fewest beams the detector accepts, the span is censored: a cylinder
                # that subtends fewer beams is detected only when the beams fall so that it
                # gives the minimum, so its span is too wide in every frame it is seen; there
                # the width is only a prior and the points' depth profile refines the radius
                censored = sizes <= cfg.min_points
                if cfg.radius_prior_fit and censored.any():
                    on = np.repeat(censored, sizes)
                    c_new, r_new, cov_new = self._prior_fit(
                        pts[on],
                        sizes[censored],
                        dirs[on],
                        r[on],
                        centers[censored],
                        radii[censored],
                        np.sin(half[censored]),
                        radius_var[censored],
                        tvar[on],
                    )
                    centers[censored], radii[censored] = c_new, r_new
                    joint_cov = np.full((k_count, 3, 3), np.nan)
                    joint_cov[censored] = cov_new
            # the free radius is only informative on long chords (see inscribed_min_chord_m)
            ok_shape = ~long_chord | (
                finite_fit & (free_r >= cfg.min_radius_m) & (free_r <= cfg.max_radius_m)
            )
            # where the free radius is informative it must agree with the one used: a piece of
            # a larger curve (a partial arc without an occluder) subtends less than its radius
            agrees = ~long_chord | (np.abs(free_r - radii) <= cfg.radius_agreement * radii)
        else:
            centers = np.where(finite_fit[:, None], free_c, 0.0)
            radii = free_r
            ok_shape = finite_fit
            agrees = np.ones(k_count, dtype=bool)
        ok_radius = ok_shape & (radii >= cfg.min_radius_m) & (radii <= cfg.max_radius_m)
        diff = pts - centers[owner]
        resid = np.hypot(diff[:, 0], diff[:, 1]) - radii[owner]
        rmse = np.sqrt(sums(resid * resid, offsets) / sizes)
        center_range = np.hypot(centers[:, 0], centers[:, 1])
        mean_range = sums(r, offsets) / sizes
        ok_rmse = rmse <= cfg.max_fit_rmse_m
        ok_convex = (center_range > mean_range) & (center_range > radii)
        # a partial arc: the beam next to either end returns from something nearer (occluder)
        occluded = np.zeros(k_count, dtype=bool)
        for end, step in ((offsets, -1), (last_of, 1)):
            nb = beam[end] + step
            if full_circle:
                nb = nb % n
            inside = (nb >= 0) & (nb < n)
            nb_safe = np.where(inside, nb, 0)
            occluded |= (
                inside
                & in_limits[nb_safe]
                & (
                    np.where(in_limits[nb_safe], ranges[nb_safe], 0.0)
                    < r[end] - cfg.occlusion_margin_m
                )
            )
        ok_width = agrees
        if cfg.known_radius_m is not None:
            # a whole cylinder at distance D subtends 2 asin(R / D); the beams that hit it span
            # less than that plus one beam (a piece of wall can span more)
            expected = 2.0 * np.arcsin(np.clip(radii / np.maximum(center_range, 1e-12), 0, 1))
            ok_width &= (seen >= cfg.min_visible_fraction * expected - abs(inc)) & (
                seen <= expected + cfg.max_extra_beams * abs(inc)
            )
        counts["degenerate_fit"] = int((~ok_shape & ~finite_fit).sum())
        counts["radius"] = int((~ok_radius).sum()) - counts["degenerate_fit"]
        counts["fit_rmse"] = int((ok_radius & ~ok_rmse).sum())
        counts["concave"] = int((ok_radius & ok_rmse & ~ok_convex).sum())
        counts["angular_width"] = int((ok_radius & ok_rmse & ok_convex & ~ok_width).sum())
        accepted = ok_radius & ok_rmse & ok_convex & ok_width
        counts["partial_arc"] = int((accepted & occluded).sum())
        accepted &= ~occluded
        if not accepted.any():
            return self._empty(scan.stamp_ns, counts)
        sel = np.flatnonzero(accepted)
        keep(accepted)
        centers, radii, rmse, radius_var = centers[sel], radii[sel], rmse[sel], radius_var[sel]

        # --- covariance, and into the base frame ---------------------------------------------
        covs = center_covariances(
            pts,
            sizes,
            centers,
            radii,
            dirs,
            r,
            range_std_m=cfg.range_std_m,
            beam_angle_std_rad=cfg.beam_angle_std_rad,
            fixed_radius=fixed,
        ) + cfg.center_std_floor_m**2 * np.eye(2)
        # an error dR of the width radius moves the centre by dR along the line of sight
        sight = centers / np.maximum(np.hypot(centers[:, 0], centers[:, 1]), 1e-12)[:, None]
        covs = covs + radius_var[:, None, None] * sight[:, :, None] * sight[:, None, :]
        if joint_cov is not None:
            joint = joint_cov[sel]
            fitted = np.isfinite(joint[:, 0, 0])
            covs[fitted] = joint[fitted, :2, :2] + cfg.center_std_floor_m**2 * np.eye(2)
        rot = self._mount.rotation()
        centers_base = self._mount.apply(centers)
        covs_base = rot @ covs @ rot.T
        cx, cy = centers_base[:, 0], centers_base[:, 1]
        rng = np.hypot(cx, cy)
        jac = np.zeros((len(sel), 2, 2))
        jac[:, 0, 0] = cx / rng
        jac[:, 0, 1] = cy / rng
        jac[:, 1, 0] = -cy / rng**2
        jac[:, 1, 1] = cx / rng**2
        cov_rb = jac @ covs_base @ np.swapaxes(jac, 1, 2)
        cov_rb = 0.5 * (cov_rb + np.swapaxes(cov_rb, 1, 2))
        obs = Observations(scan.stamp_ns, rng, np.arctan2(cy, cx), cov_rb, None, radii.copy())
        return Detections(
            obs, centers_base, radii.copy(), rmse, sizes.astype(np.int64), DroppedCounts(**counts)
        )

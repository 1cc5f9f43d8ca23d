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

Steps 1-3 are :mod:`twinslam.frontend.scan_clusters`, step 4 :mod:`twinslam.frontend.cylinder_fits`
(on the fits of :mod:`twinslam.frontend.circle_fit`) and the thresholds
:class:`~twinslam.frontend.cylinder_config.DetectorConfig`; :class:`CylinderDetector` runs them,
filters the circles (step 5) and turns them into observations (step 6).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields

import numpy as np

from twinslam.frontend.circle_fit import center_covariances, empty_float, offsets_of, sums
from twinslam.frontend.cylinder_config import DetectorConfig
from twinslam.frontend.cylinder_fits import fit_clusters, fixed_radius
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.scan_clusters import (
    check_scan,
    cluster_points,
    inscribed_arcs,
    is_full_circle,
    valid_beams,
)
from twinslam.frontend.types import FloatArray, IntArray, Observations, ScanSample

log = logging.getLogger(__name__)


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

    def detect(self, scan: ScanSample) -> Detections:
        """The cylinders in ``scan``.

        Any mix of NaN, inf, 0 and out-of-range returns gives detections (possibly none) with
        the drops counted; non-finite scan metadata or ranges that cannot belong to the angles
        raise :class:`InputError`.
        """
        cfg = self.config
        ranges = check_scan(scan)
        n = len(ranges)
        in_limits, counts = valid_beams(scan, ranges, cfg)
        m = int(np.count_nonzero(in_limits))
        if m < cfg.min_points:
            counts["too_few_points"] = 1 if m > 0 else 0
            return _empty(scan.stamp_ns, counts)

        # --- clusters, with the wrap-around of a full-circle scan ----------------------------
        inc = float(scan.angle_increment)
        clusters = cluster_points(scan, ranges, in_limits, cfg)
        big = clusters.sizes >= cfg.min_points
        counts["too_few_points"] = int((~big).sum())
        clusters = clusters.select(big)
        if len(clusters) == 0:
            return _empty(scan.stamp_ns, counts)
        chord = clusters.chords()
        narrow = chord <= cfg.max_chord_m
        counts["too_wide"] = int((~narrow).sum())
        clusters = clusters.select(narrow)
        chord = chord[narrow]
        if len(clusters) == 0:
            return _empty(scan.stamp_ns, counts)

        # --- inscribed-angle test (Xavier et al. 2005) ---------------------------------------
        ok_angle = inscribed_arcs(clusters, chord, cfg)
        counts["inscribed_angle"] = int((~ok_angle).sum())
        clusters = clusters.select(ok_angle)
        k_count = len(clusters)
        if k_count == 0:
            return _empty(scan.stamp_ns, counts)

        # --- circle fits and the geometric filters -------------------------------------------
        fit = fit_clusters(clusters, chord[ok_angle], inc, cfg)
        pts, sizes, r, beam = clusters.points, clusters.sizes, clusters.ranges_m, clusters.beams
        centers, radii, seen = fit.centers, fit.radii, fit.seen_rad
        offsets = offsets_of(sizes)
        owner = clusters.owner
        last_of = offsets + sizes - 1
        ok_shape = fit.ok_shape
        ok_radius = ok_shape & (radii >= cfg.min_radius_m) & (radii <= cfg.max_radius_m)
        diff = pts - centers[owner]
        resid = np.hypot(diff[:, 0], diff[:, 1]) - radii[owner]
        rmse = np.sqrt(sums(resid * resid, offsets) / sizes)
        center_range = np.hypot(centers[:, 0], centers[:, 1])
        mean_range = sums(r, offsets) / sizes
        ok_rmse = rmse <= cfg.max_fit_rmse_m
        ok_convex = (center_range > mean_range) & (center_range > radii)
        # a partial arc: the beam next to either end returns from something nearer (occluder)
        full_circle = is_full_circle(n, inc)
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
        ok_width = fit.agrees
        if cfg.known_radius_m is not None:
            # a whole cylinder at distance D subtends 2 asin(R / D); the beams that hit it span
            # less than that plus one beam (a piece of wall can span more)
            expected = 2.0 * np.arcsin(np.clip(radii / np.maximum(center_range, 1e-12), 0, 1))
            ok_width &= (seen >= cfg.min_visible_fraction * expected - abs(inc)) & (
                seen <= expected + cfg.max_extra_beams * abs(inc)
            )
        counts["degenerate_fit"] = int((~ok_shape & ~fit.finite_fit).sum())
        counts["radius"] = int((~ok_radius).sum()) - counts["degenerate_fit"]
        counts["fit_rmse"] = int((ok_radius & ~ok_rmse).sum())
        counts["concave"] = int((ok_radius & ok_rmse & ~ok_convex).sum())
        counts["angular_width"] = int((ok_radius & ok_rmse & ok_convex & ~ok_width).sum())
        accepted = ok_radius & ok_rmse & ok_convex & ok_width
        counts["partial_arc"] = int((accepted & occluded).sum())
        accepted &= ~occluded
        if not accepted.any():
            return _empty(scan.stamp_ns, counts)
        sel = np.flatnonzero(accepted)
        clusters = clusters.select(accepted)
        centers, radii, rmse = centers[sel], radii[sel], rmse[sel]
        radius_var = fit.radius_var[sel]

        # --- covariance, and into the base frame ---------------------------------------------
        covs = center_covariances(
            clusters.points,
            clusters.sizes,
            centers,
            radii,
            clusters.dirs,
            clusters.ranges_m,
            range_std_m=cfg.range_std_m,
            beam_angle_std_rad=cfg.beam_angle_std_rad,
            fixed_radius=fixed_radius(cfg),
        ) + cfg.center_std_floor_m**2 * np.eye(2)
        # an error dR of the width radius moves the centre by dR along the line of sight
        sight = centers / np.maximum(np.hypot(centers[:, 0], centers[:, 1]), 1e-12)[:, None]
        covs = covs + radius_var[:, None, None] * sight[:, :, None] * sight[:, None, :]
        if fit.joint_cov is not None:
            joint = fit.joint_cov[sel]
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
            obs,
            centers_base,
            radii.copy(),
            rmse,
            clusters.sizes.astype(np.int64),
            DroppedCounts(**counts),
        )


def _empty(stamp_ns: int, counts: dict[str, int]) -> Detections:
    """No detections, and what was dropped."""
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

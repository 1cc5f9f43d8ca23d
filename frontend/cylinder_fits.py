"""The circle of each cluster under the cylinder detector's radius model (step 4 of
:mod:`twinslam.frontend.cylinders`, whose docstring states the model).

The radius is the landmarks' known one (``known_radius_m``), the one the cluster's bearing span
gives, ``R = D sin(W / 2)`` (``radius_from_beam_width``, alternating with the fixed-radius
centre fit), or the free "hyperaccurate" fit's (Al-Sharadqah & Chernov 2009); at the fewest
beams the width radius can be a prior of a joint fit of centre and radius
(``radius_prior_fit``).  The fitting primitives are :mod:`twinslam.frontend.circle_fit`'s; this
module chooses among them and returns, besides the circles, what the detector's filters need
(the free fit's radius checks and each cluster's bearing span).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twinslam.frontend.circle_fit import (
    fit_circles,
    normal_variances,
    refine_fixed_radius,
    refine_with_radius_prior,
    sums,
    tangential_variances,
)
from twinslam.frontend.cylinder_config import DetectorConfig
from twinslam.frontend.scan_clusters import Clusters
from twinslam.frontend.se2 import wrap_angles
from twinslam.frontend.types import FloatArray, IntArray

#: Gauss-Newton steps when the radius follows the centre distance (width radius).
_WIDTH_ITERATIONS = 8


@dataclass(frozen=True, slots=True)
class ClusterCircles:
    """One circle per cluster, in the ``base_scan`` frame.

    - ``centers (K, 2)`` [m] and ``radii (K,)`` [m];
    - ``radius_var (K,)``: the variance of the width radius [m^2] (0 for a known or free one);
    - ``joint_cov``: ``(K, 3, 3)`` (centre, radius) covariance of the prior fit, NaN where a
      cluster had none; ``None`` when no cluster had a prior fit;
    - ``seen_rad (K,)``: the bearing span of the cluster's beams plus one increment;
    - ``finite_fit``: the free fit (where made) gave a finite circle; ``ok_shape``: the free
      radius is within bounds where it is informative; ``agrees``: it agrees with the radius
      used there.
    """

    centers: FloatArray
    radii: FloatArray
    radius_var: FloatArray
    joint_cov: FloatArray | None
    seen_rad: FloatArray
    finite_fit: NDArray[np.bool_]
    ok_shape: NDArray[np.bool_]
    agrees: NDArray[np.bool_]


def fixed_radius(config: DetectorConfig) -> bool:
    """Whether the centre comes from a fit of a given radius (known or width) rather than the
    free fit."""
    return config.known_radius_m is not None or config.radius_from_beam_width


def fit_clusters(
    clusters: Clusters, chord_m: FloatArray, angle_increment: float, config: DetectorConfig
) -> ClusterCircles:
    """The circle of every cluster under the configured radius model (see the module
    docstring); ``chord_m`` is each cluster's end-to-end distance."""
    cfg = config
    pts, sizes, dirs = clusters.points, clusters.sizes, clusters.dirs
    r, angles = clusters.ranges_m, clusters.angles_rad
    inc = angle_increment
    k_count = len(sizes)
    offsets = clusters.offsets
    last_of = offsets + sizes - 1
    fixed = fixed_radius(cfg)
    # the free fit's radius is only informative on long chords of many points (see
    # free_radius_min_points); with a fixed or width radius only those clusters need it
    long_chord = (chord_m >= cfg.inscribed_min_chord_m) & (sizes >= cfg.free_radius_min_points)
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
            tvar = _tangential(cfg, pts, sizes, dirs, r, start)
            centers, radii = refine_fixed_radius(pts, sizes, radii, start, tangential_var=tvar)
        else:
            # D = r_front + R and R = D sin(W / 2): the first guess of the radius
            guess = norm * np.sin(half) / np.maximum(1.0 - np.sin(half), 1e-3)
            start = mean_pt * ((norm + guess) / norm)[:, None]
            tvar = _tangential(cfg, pts, sizes, dirs, r, start)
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
                c_new, r_new, cov_new = _prior_fit(
                    cfg,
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
    return ClusterCircles(centers, radii, radius_var, joint_cov, seen, finite_fit, ok_shape, agrees)


def _normals(pts: FloatArray, sizes: IntArray, centers: FloatArray) -> FloatArray:
    """Each point's unit normal of the circle about its cluster's centre."""
    owner = np.repeat(np.arange(len(sizes)), sizes)
    diff = pts - centers[owner]
    out: FloatArray = diff / np.maximum(np.hypot(diff[:, 0], diff[:, 1]), 1e-12)[:, None]
    return out


def _prior_fit(
    cfg: DetectorConfig,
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
    point_var = normal_variances(
        _normals(pts, sizes, centers),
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
    cfg: DetectorConfig,
    pts: FloatArray,
    sizes: IntArray,
    dirs: FloatArray,
    ranges_m: FloatArray,
    centers: FloatArray,
) -> FloatArray:
    """Each point's noise variance across the normal of the circle about ``centers``
    (:func:`tangential_variances`), for the second-order correction of the fits."""
    return tangential_variances(
        _normals(pts, sizes, centers),
        dirs,
        ranges_m,
        range_std_m=cfg.range_std_m,
        beam_angle_std_rad=cfg.beam_angle_std_rad,
    )

"""Second-order bias of the circle fits and the fit with a radius prior (frontend/circle_fit.py):
seeded Monte Carlo checks against the stated expansions, exact recovery on exact points."""

from __future__ import annotations

import math

import numpy as np

from twinslam.frontend.circle_fit import (
    normal_variances,
    refine_fixed_radius,
    refine_with_radius_prior,
    second_order_offsets,
    tangential_variances,
)
from twinslam.frontend.types import FloatArray, IntArray

INC = math.radians(1.0)


def arcs(
    rng: np.random.Generator, count: int, *, radius: float, dist: float, sigma: float
) -> tuple[FloatArray, IntArray, FloatArray, FloatArray]:
    """``count`` clusters of one-degree beams from the origin that hit the circle of ``radius``
    about ``(dist, 0)`` (each with a random beam phase), ranges with ``N(0, sigma^2)`` noise:
    points, sizes, beam directions, ranges."""
    half = math.asin(radius / dist)
    pts, dirs, ranges, sizes = [], [], [], []
    for _ in range(count):
        a = np.arange(-half + rng.uniform(0.0, INC), half, INC)
        b = np.column_stack([np.cos(a), np.sin(a)])
        along = b[:, 0] * dist
        t = along - np.sqrt(np.maximum(radius**2 - (dist**2 - along**2), 0.0))
        t = t + sigma * rng.standard_normal(len(t))
        pts.append(b * t[:, None])
        dirs.append(b)
        ranges.append(t)
        sizes.append(len(a))
    return (
        np.concatenate(pts),
        np.array(sizes, dtype=np.int64),
        np.concatenate(dirs),
        np.concatenate(ranges),
    )


def normals_about(points: FloatArray, sizes: IntArray, centers: FloatArray) -> FloatArray:
    owner = np.repeat(np.arange(len(sizes)), sizes)
    diff = points - centers[owner]
    out: FloatArray = diff / np.hypot(diff[:, 0], diff[:, 1])[:, None]
    return out


def test_second_order_offset_is_the_mean_residual_of_noisy_points() -> None:
    rng = np.random.default_rng(3)
    radius, n = 0.05, 200_000
    phi = rng.uniform(-1.0, 1.0, n)  # points on the arc facing the origin-side sensor
    normal = np.column_stack([-np.cos(phi), np.sin(phi)])
    beam = np.tile([1.0, 0.0], (n, 1))
    sigma = 0.01
    p = normal * radius + sigma * rng.standard_normal(n)[:, None] * beam
    residual = np.hypot(p[:, 0], p[:, 1]) - radius
    tv = tangential_variances(normal, beam, np.ones(n), range_std_m=sigma, beam_angle_std_rad=0.0)
    expected = second_order_offsets(tv, np.full(n, radius))
    # the mean residual over the points equals the mean offset to within its Monte Carlo error
    # (the next term of the expansion is of order sigma^4 / R^3, 2 % of the offset here)
    se = float(np.std(residual) / math.sqrt(n))
    assert abs(float(np.mean(residual) - np.mean(expected))) < 3.0 * se + 0.03 * float(
        np.mean(expected)
    )
    assert float(np.mean(expected)) > 5.0 * se  # and the offset itself is well resolved


def test_corrected_fixed_radius_fit_is_less_biased_towards_the_sensor() -> None:
    rng = np.random.default_rng(11)
    radius, dist, count = 0.05, 1.0, 3000
    pts, sizes, dirs, ranges = arcs(rng, count, radius=radius, dist=dist, sigma=0.01)
    start = np.tile([dist, 0.0], (count, 1))
    tv = tangential_variances(
        normals_about(pts, sizes, start), dirs, ranges, range_std_m=0.01, beam_angle_std_rad=0.0
    )
    plain, _ = refine_fixed_radius(pts, sizes, radius, start)
    fixed, _ = refine_fixed_radius(pts, sizes, radius, start, tangential_var=tv)
    bias_plain = float(np.mean(plain[:, 0] - dist))
    bias_fixed = float(np.mean(fixed[:, 0] - dist))
    paired_se = float(np.std(fixed[:, 0] - plain[:, 0]) / math.sqrt(count))
    assert bias_plain < 0.0  # noisy points look outside the circle: the centre comes closer
    assert bias_fixed - bias_plain > 5.0 * paired_se  # the correction moves it back out
    assert abs(bias_fixed) < abs(bias_plain)


def test_prior_fit_recovers_an_exact_circle() -> None:
    rng = np.random.default_rng(5)
    radius, dist, count = 0.08, 2.0, 50
    pts, sizes, dirs, ranges = arcs(rng, count, radius=radius, dist=dist, sigma=0.0)
    centre = np.tile([dist, 0.0], (count, 1))
    sin_half = np.full(count, radius / dist)
    start = centre + np.array([0.01, -0.004])
    var = normal_variances(
        normals_about(pts, sizes, centre), dirs, ranges, range_std_m=0.01, beam_angle_std_rad=1e-3
    )
    got, r, cov = refine_with_radius_prior(
        pts, sizes, start, np.full(count, 0.9 * radius), var, sin_half, np.full(count, 1e-4)
    )
    np.testing.assert_allclose(got, centre, atol=1e-9)
    np.testing.assert_allclose(r, radius, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_prior_fit_covariance_matches_its_scatter() -> None:
    rng = np.random.default_rng(8)
    radius, dist, count, sigma = 0.06, 1.0, 3000, 0.005
    pts, sizes, dirs, ranges = arcs(rng, count, radius=radius, dist=dist, sigma=sigma)
    centre = np.tile([dist, 0.0], (count, 1))
    var = normal_variances(
        normals_about(pts, sizes, centre), dirs, ranges, range_std_m=sigma, beam_angle_std_rad=1e-3
    )
    prior_sd = 0.004
    prior = radius + prior_sd * rng.standard_normal(count)  # a radius prior with its own error
    sin_half = prior / dist
    got, r, cov = refine_with_radius_prior(
        pts, sizes, centre, prior, var, sin_half, np.full(count, prior_sd**2)
    )
    err = np.column_stack([got - centre, r - radius])
    nees = np.einsum("ki,kij,kj->k", err, np.linalg.inv(cov), err)
    # mean NEES of 3-dof errors: 3 for a calibrated covariance (seeded, within 10 %; the beam
    # direction term is a floor the synthetic points do not have, so it errs low)
    assert 2.7 < float(np.mean(nees)) < 3.3

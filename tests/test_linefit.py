"""The batch line fit, split-and-merge's pieces and the vertex geometry against independent
computations: an eigen-decomposition of the scatter, the split without its short-run skip, and
finite differences of the intersection and of range and bearing."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from twinslam.frontend.linefit import LineSegment, fit_line, fit_lines
from twinslam.frontend.split_merge import split_and_merge
from twinslam.frontend.vertices import Wall, intersection, to_range_bearing


def _noisy_line(rng: np.random.Generator, n: int) -> np.ndarray:
    phi, rho = rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 4.0)
    normal = np.array([math.cos(phi), math.sin(phi)])
    t = np.sort(rng.uniform(-2.0, 2.0, n))
    noisy: np.ndarray = (
        rho * normal + np.outer(t, [-normal[1], normal[0]]) + rng.normal(0, 0.01, (n, 2))
    )
    return noisy


def _reference(points: np.ndarray, range_std_m: float) -> tuple[float, ...]:
    """The textbook fit: the scatter's eigenvector, the residuals and spread along the line."""
    centroid = points.mean(axis=0)
    centred = points - centroid
    _, vecs = np.linalg.eigh(centred.T @ centred)
    normal = vecs[:, 0]
    if normal @ centroid < 0:
        normal = -normal
    direction = np.array([-normal[1], normal[0]])
    res, t = centred @ normal, centred @ direction
    n = len(points)
    s2 = max(float(res @ res) / (n - 2), range_std_m**2)
    phi_var = s2 / float(t @ t)
    t_c = float(centroid @ direction)
    return (float(normal @ centroid), math.atan2(normal[1], normal[0]),
            s2 / n + t_c**2 * phi_var, phi_var, t_c * phi_var, math.sqrt(res @ res / n))


def _numbers(seg: LineSegment) -> tuple[float, ...]:
    return (seg.rho_m, seg.phi_rad, seg.rho_var, seg.phi_var, seg.rho_phi_cov, seg.rms_m)


def test_batch_fit_equals_the_eigen_decomposition_of_each_piece() -> None:
    rng = np.random.default_rng(4)
    lines = [_noisy_line(rng, n) for n in (12, 40, 25, 90)]
    pts = np.vstack(lines)
    x, y = pts[:, 0], pts[:, 1]
    ends = np.cumsum([0, *map(len, lines)])
    # the last piece in two spans that share a point: that point counts twice
    mid = int(ends[3] + 45)
    pieces = [[(int(a), int(b))] for a, b in pairwise(ends[:4])]
    pieces.append([(int(ends[3]), mid + 1), (mid, int(ends[4]))])
    fits = fit_lines(x, y, pieces, 0.005)
    assert len(fits) == 4
    for fit, piece in zip(fits, pieces, strict=True):
        piece_pts = np.vstack([pts[a:b] for a, b in piece])
        assert fit.n_points == len(piece_pts)
        assert _numbers(fit) == pytest.approx(_reference(piece_pts, 0.005), rel=1e-10,
                                               abs=1e-15)
    assert _numbers(fit_line(lines[1], 0.005)) == pytest.approx(_numbers(fits[1]), rel=1e-12)


def test_batch_fit_leaves_out_short_and_rough_lines() -> None:
    rng = np.random.default_rng(5)
    good, rough = _noisy_line(rng, 30), _noisy_line(rng, 30) + rng.normal(0, 0.1, (30, 2))
    short = np.column_stack([np.linspace(0.0, 0.1, 30), np.ones(30)])
    pts = np.vstack([good, rough, short])
    pieces = [[(0, 30)], [(30, 60)], [(60, 90)]]
    kept = fit_lines(pts[:, 0], pts[:, 1], pieces, min_length_m=0.3, max_rms_m=0.02)
    assert [s.n_points for s in kept] == [30]
    assert _numbers(kept[0]) == pytest.approx(_reference(good, 0.0), rel=1e-10, abs=1e-15)


@pytest.mark.parametrize("seed", range(6))
def test_skipping_short_runs_never_loses_a_piece(seed: int) -> None:
    """Runs too short for ``min_points`` are not split at all: the pieces are those of the
    full split and merge, filtered by size."""
    rng = np.random.default_rng(seed)
    # walls, a cylinder's arc and isolated clutter, in scan order round the origin
    angles = np.radians(np.arange(360.0))
    c, s = np.abs(np.cos(angles)), np.abs(np.sin(angles))
    ranges = np.minimum(2.0 / np.maximum(c, 1e-12), 1.5 / np.maximum(s, 1e-12))
    clutter = rng.random(360) < 0.15
    ranges = np.where(clutter, rng.uniform(0.3, 6.0, 360), ranges) + rng.normal(0, 0.01, 360)
    x, y = ranges * np.cos(angles), ranges * np.sin(angles)
    options = {"max_gap_m": 0.15, "split_distance_m": 0.05, "max_rms_m": 0.02}
    _, _, pieces = split_and_merge(x, y, min_points=12, **options)
    _, _, every = split_and_merge(x, y, min_points=3, **options)
    assert pieces
    assert len(every) > len(pieces)
    assert pieces == [p for p in every if sum(b - a for a, b in p) >= 12]


def _wall(rho: float, phi: float, cov: tuple[float, float, float]) -> Wall:
    return Wall(rho, phi, math.cos(phi), math.sin(phi), cov, ((0.0, 0.0), (0.0, 0.0)))


def test_intersection_covariance_is_its_jacobian_times_the_lines() -> None:
    a_line, b_line = (2.0, 0.3), (1.5, 0.3 + 1.4)
    cov_a, cov_b = (4e-4, -3e-5, 2e-5), (1e-4, 2e-5, 6e-5)

    def point(v: np.ndarray) -> np.ndarray:
        p, _ = intersection(_wall(v[0], v[1], cov_a), _wall(v[2], v[3], cov_b))
        return np.array(p)

    v0 = np.array([*a_line, *b_line])
    h = 1e-6
    jac = np.column_stack([(point(v0 + h * e) - point(v0 - h * e)) / (2 * h)
                           for e in np.eye(4)])
    c = np.zeros((4, 4))
    c[:2, :2] = [[cov_a[0], cov_a[1]], [cov_a[1], cov_a[2]]]
    c[2:, 2:] = [[cov_b[0], cov_b[1]], [cov_b[1], cov_b[2]]]
    expected = jac @ c @ jac.T
    p, cov = intersection(_wall(*a_line, cov_a), _wall(*b_line, cov_b))
    n = np.array([[math.cos(a_line[1]), math.sin(a_line[1])],
                  [math.cos(b_line[1]), math.sin(b_line[1])]])
    assert np.array(p) == pytest.approx(np.linalg.solve(n, [a_line[0], b_line[0]]), abs=1e-12)
    assert np.array([cov[0], cov[1], cov[2]]) == pytest.approx(
        [expected[0, 0], expected[0, 1], expected[1, 1]], rel=1e-6)


def test_range_bearing_covariance_is_its_jacobian_times_the_points() -> None:
    p, c = (1.2, -0.7), (3e-4, 1e-4, 2e-4)
    h = 1e-7

    def rb(q: np.ndarray) -> np.ndarray:
        return np.array([math.hypot(*q), math.atan2(q[1], q[0])])

    g = np.column_stack([(rb(np.array(p) + h * e) - rb(np.array(p) - h * e)) / (2 * h)
                         for e in np.eye(2)])
    expected = g @ np.array([[c[0], c[1]], [c[1], c[2]]]) @ g.T
    r, bearing, cov = to_range_bearing(p, c)
    assert (r, bearing) == pytest.approx(tuple(rb(np.array(p))), abs=1e-15)
    assert np.array(cov) == pytest.approx(
        [expected[0, 0], expected[0, 1], expected[1, 1]], rel=1e-6)

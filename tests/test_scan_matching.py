"""Scan-matching odometry: a known motion recovered, its covariance, and the failures it must
not hide (a corridor's unconstrained axis, too few points)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinslam.frontend.scan_matching import (
    Reference,
    ScanMatchConfig,
    ScanOdometry,
    register,
)
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import ScanSample

BEAMS = 360


def _scan(
    pose: Pose2, walls: list[tuple[np.ndarray, np.ndarray]], noise: float, seed: int
) -> ScanSample:
    """A 360-beam scan from ``pose`` of line segments ``(a, b)``, ranges with ``noise`` [m]."""
    rng = np.random.default_rng(seed)
    angles = np.arange(BEAMS) * 2 * math.pi / BEAMS
    ranges = np.zeros(BEAMS)
    origin = np.array([pose.x, pose.y])
    for i, a in enumerate(angles):
        d = np.array([math.cos(pose.theta + a), math.sin(pose.theta + a)])
        best = np.inf
        for p, q in walls:
            e = q - p
            m = np.array([[d[0], -e[0]], [d[1], -e[1]]])
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            t, u = np.linalg.solve(m, p - origin)
            if t > 0 and 0 <= u <= 1:
                best = min(best, t)
        ranges[i] = best + noise * rng.standard_normal() if best < 10 else 0.0
    return ScanSample(0, 0.0, 2 * math.pi / BEAMS, 0.1, 10.0, ranges)


def _room() -> list[tuple[np.ndarray, np.ndarray]]:
    c = [np.array(p, dtype=float) for p in ((-2, -1.5), (3, -1.5), (3, 2), (-2, 2))]
    box = [(c[i], c[(i + 1) % 4]) for i in range(4)]
    return [*box, (np.array([0.5, 0.5]), np.array([1.2, 0.9]))]


def test_a_known_motion_is_recovered_with_a_covariance_that_covers_it() -> None:
    truth = Pose2(0.12, -0.05, 0.08)
    first = _scan(Pose2.identity(), _room(), 0.01, 0)
    second = _scan(truth, _room(), 0.01, 1)
    odometry = ScanOdometry(ScanMatchConfig())
    assert odometry.step(first) is None
    out = odometry.step(second)
    assert out is not None
    increment, cov, ok = out
    assert ok
    err = np.array([increment.x - truth.x, increment.y - truth.y, increment.theta - truth.theta])
    assert np.abs(err[:2]).max() < 0.01
    assert abs(err[2]) < math.radians(0.5)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    assert float(err @ np.linalg.solve(cov, err)) < 16.27  # chi-square 3 dof, 99.9 %


def test_a_corridor_is_degenerate_and_reported_not_a_silent_jump() -> None:
    walls = [
        (np.array([-50.0, -1.0]), np.array([50.0, -1.0])),
        (np.array([-50.0, 1.0]), np.array([50.0, 1.0])),
    ]
    config = ScanMatchConfig()
    points_a = _scan(Pose2.identity(), walls, 0.005, 0)
    ref = Reference.of(_points(points_a), config)
    match = register(
        _points(_scan(Pose2(0.2, 0.0, 0.0), walls, 0.005, 1)), ref, Pose2.identity(), config
    )
    assert not match.ok
    assert match.reason == "degenerate geometry"
    assert match.cov[0, 0] == pytest.approx(config.failed_std[0] ** 2)
    odometry = ScanOdometry(config)
    odometry.step(points_a)
    out = odometry.step(_scan(Pose2(0.2, 0.0, 0.0), walls, 0.005, 1))
    assert out is not None
    assert out[2] is False
    assert odometry.failures == {"degenerate geometry": 1}


def test_too_few_points_fail() -> None:
    config = ScanMatchConfig()
    few = np.array([[1.0, 0.0], [1.0, 0.1], [1.0, 0.2]])
    ref = Reference.of(np.array([[1.0, y] for y in np.linspace(-1, 1, 100)]), config)
    assert register(few, ref, Pose2.identity(), config).reason == "too few points"


def _points(scan: ScanSample) -> np.ndarray:
    from twinslam.frontend.scan_matching import scan_points

    return scan_points(scan)

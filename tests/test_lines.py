"""Line segments, corners and the structural compass on scans of a rectangular room."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twinslam.frontend.lines import (
    CompassConfig,
    LineConfig,
    LineExtractor,
    StructuralCompass,
    fit_line,
)
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import ScanSample

ROBOT = RobotDescription()
HALF = 1.5  # a 3 m x 3 m room centred on the origin
CORNERS = np.array([[-HALF, -HALF], [HALF, -HALF], [HALF, HALF], [-HALF, HALF]])


def room_scan(pose: Pose2, *, noise_m: float = 0.0, seed: int = 0,
              cylinder: tuple[float, float, float] | None = None) -> ScanSample:
    """A 360-beam scan of the room from the lidar of a robot at ``pose`` (exact ray casting)."""
    lidar = pose @ ROBOT.lidar_mount
    angles = np.radians(np.arange(360.0))
    dirs = np.column_stack([np.cos(angles + lidar.theta), np.sin(angles + lidar.theta)])
    o = lidar.translation
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dirs[:, 0] > 0, (HALF - o[0]) / dirs[:, 0], (-HALF - o[0]) / dirs[:, 0])
        ty = np.where(dirs[:, 1] > 0, (HALF - o[1]) / dirs[:, 1], (-HALF - o[1]) / dirs[:, 1])
    ranges = np.minimum(tx, ty)
    if cylinder is not None:
        cx, cy, r = cylinder
        rel = np.array([cx, cy]) - o
        b = dirs @ rel
        disc = b * b - (rel @ rel - r * r)
        t = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
        ranges = np.minimum(ranges, np.where(t > 0, t, np.inf))
    ranges = ranges + np.random.default_rng(seed).normal(0, noise_m, 360)
    return ScanSample(0, 0.0, math.radians(1.0), 0.12, 3.5, ranges)


def test_fit_line_recovers_an_exact_line() -> None:
    t = np.linspace(-1, 2, 25)
    phi, rho = 0.7, 1.3
    normal = np.array([math.cos(phi), math.sin(phi)])
    pts = rho * normal + np.outer(t, [-normal[1], normal[0]])
    seg = fit_line(pts)
    assert (seg.rho_m, seg.phi_rad, seg.rms_m) == pytest.approx((rho, phi, 0.0), abs=1e-12)
    assert seg.length_m == pytest.approx(3.0)


def test_room_walls_are_found_in_the_base_frame() -> None:
    pose = Pose2(0.2, -0.3, 0.4)
    features = LineExtractor(LineConfig(), ROBOT).extract(room_scan(pose, noise_m=0.01))
    assert len(features.segments) == 4
    # each wall x = +-HALF, y = +-HALF seen from the base: rho = distance, phi = normal angle
    truth = []
    for normal_map, offset in (((1, 0), HALF), ((-1, 0), HALF), ((0, 1), HALF), ((0, -1), HALF)):
        n = np.array(normal_map, dtype=float)
        rho = offset - n @ pose.translation
        truth.append((rho, wrap_angle(math.atan2(n[1], n[0]) - pose.theta)))
    for seg in features.segments:
        errors = [abs(seg.rho_m - r) + abs(wrap_angle(seg.phi_rad - p)) for r, p in truth]
        assert min(errors) < 0.02
        assert math.sqrt(seg.phi_var) < 0.01


def test_corners_are_landmarks_at_the_room_corners() -> None:
    pose = Pose2(0.1, 0.2, -0.3)
    features = LineExtractor(LineConfig(), ROBOT).extract(room_scan(pose, noise_m=0.005))
    corners_map = pose.apply(features.corners.points())
    assert len(corners_map) >= 2
    for c in corners_map:
        assert np.min(np.hypot(*(CORNERS - c).T)) < 0.03
    assert np.all(np.linalg.eigvalsh(features.corners.cov) > 0)


def test_a_cylinder_is_not_a_wall() -> None:
    scan = room_scan(Pose2(0, 0, 0), cylinder=(0.8, 0.0, 0.1))
    features = LineExtractor(LineConfig(), ROBOT).extract(scan)
    # the cylinder's shadow cuts the wall behind it in two; every segment is still a wall
    assert len(features.segments) == 5
    for seg in features.segments:
        assert seg.rho_m == pytest.approx(HALF, abs=0.02)  # robot at the centre


@pytest.mark.parametrize("true_heading", [0.0, 0.3, -1.2, 2.9])
def test_compass_recovers_the_heading(true_heading: float) -> None:
    pose = Pose2(-0.2, 0.1, true_heading)
    features = LineExtractor(LineConfig(), ROBOT).extract(room_scan(pose, noise_m=0.01, seed=2))
    compass = StructuralCompass(CompassConfig(reference_rad=0.0))
    estimate = wrap_angle(true_heading + 0.05)  # a drifted estimate, same quadrant
    headings = compass.headings(0, features.segments, estimate, 0.05**2)
    assert len(headings) >= 2
    for h in headings:
        assert abs(wrap_angle(h.heading_rad - true_heading)) < 0.01


def test_compass_takes_its_reference_from_the_first_wall() -> None:
    pose = Pose2(0.0, 0.0, 0.25)
    features = LineExtractor(LineConfig(), ROBOT).extract(room_scan(pose))
    compass = StructuralCompass(CompassConfig(reference_rad=None))
    headings = compass.headings(0, features.segments, 0.25, 1e-4)
    assert compass.reference_rad is not None
    # the reference is a wall normal of the map: a multiple of pi/2 here
    assert abs(wrap_angle(4 * compass.reference_rad)) < 1e-3
    assert all(abs(wrap_angle(h.heading_rad - 0.25)) < 1e-3 for h in headings)


def test_compass_gate_rejects_a_heading_far_from_the_estimate() -> None:
    pose = Pose2(0.0, 0.0, 0.0)
    features = LineExtractor(LineConfig(), ROBOT).extract(room_scan(pose))
    compass = StructuralCompass(CompassConfig(reference_rad=0.0))
    assert compass.headings(0, features.segments, 0.3, 0.01**2) == []


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(0.0)),
        min_size=0,
        max_size=400,
    )
)
def test_garbage_scans_never_raise(ranges: list[float]) -> None:
    scan = ScanSample(0, 0.0, math.radians(1.0), 0.12, 3.5, np.array(ranges, dtype=float))
    features = LineExtractor(LineConfig(), ROBOT).extract(scan)
    assert all(seg.n_points >= LineConfig().min_points for seg in features.segments)

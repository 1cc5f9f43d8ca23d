"""Cylinder detector: circle fit, clustering with wrap-around, rejection tests, bad scans,
covariance calibration, and a simulated landmark_field run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares
from scipy.stats import chi2

from twinslam.frontend.circle_fit import fit_circles, refine_fixed_radius
from twinslam.frontend.cylinder_config import DetectorConfig
from twinslam.frontend.cylinders import CylinderDetector, Detections
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import FloatArray, ScanSample

BEAMS = 360
INC = math.radians(1.0)
R_TB3 = 0.038
NO_MOUNT = RobotDescription(lidar_mount=Pose2(0.0, 0.0, 0.0))


# --------------------------------------------------------------------------------------------
# a small exact ray caster for synthetic scans (sensor at ``origin`` with heading ``theta``)
# --------------------------------------------------------------------------------------------


def cast(
    origin: FloatArray,
    theta: float,
    circles: list[tuple[float, float, float]],
    segments: list[tuple[float, float, float, float]],
    *,
    inside: bool = False,
) -> FloatArray:
    """Ranges of 360 one-degree beams to the nearest circle or segment (inf: no hit).

    ``inside``: circles are seen from within (far root), as a round room's wall."""
    a = theta + INC * np.arange(BEAMS)
    u = np.column_stack([np.cos(a), np.sin(a)])
    best = np.full(BEAMS, np.inf)
    for cx, cy, r in circles:
        rel = np.array([cx, cy]) - origin
        b = u @ rel
        disc = b * b - (rel @ rel - r * r)
        root = np.sqrt(np.maximum(disc, 0.0))
        t = np.where(disc >= 0, b + root if inside else b - root, np.inf)
        best = np.minimum(best, np.where(t >= 0, t, np.inf))
    for ax, ay, bx, by in segments:
        e = np.array([bx - ax, by - ay])
        w = np.array([ax, ay]) - origin
        det = u[:, 1] * e[0] - u[:, 0] * e[1]
        ok = np.abs(det) > 1e-15
        sd = np.where(ok, det, 1.0)
        t = (w[1] * e[0] - w[0] * e[1]) / sd
        s = (u[:, 0] * w[1] - u[:, 1] * w[0]) / sd
        best = np.minimum(best, np.where(ok & (t >= 0) & (s >= 0) & (s <= 1), t, np.inf))
    return best


def box(x0: float, x1: float, y0: float, y1: float) -> list[tuple[float, float, float, float]]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


def scan_of(
    ranges: FloatArray,
    rng: np.random.Generator | None = None,
    std: float = 0.01,
    *,
    angle_min: float = 0.0,
) -> ScanSample:
    """A LaserScan as the LDS-01 driver gives it: no return -> 0, ranges rounded to 1 mm."""
    r = np.array(ranges, dtype=np.float64)
    if rng is not None:
        r = r + rng.normal(0.0, std, len(r))
    r = np.where(np.isfinite(r) & (r >= 0.12) & (r <= 3.5), np.round(r, 3), 0.0)
    return ScanSample(0, angle_min, INC, 0.12, 3.5, r)


FREE = DetectorConfig(radius_from_beam_width=False)
KNOWN = DetectorConfig(known_radius_m=R_TB3)
WIDTH = DetectorConfig()
MODES = (FREE, KNOWN, WIDTH)


def nees(det_obs_range: float, det_obs_bearing: float, cov: FloatArray, truth: FloatArray) -> float:
    """Normalised squared error of one range-bearing detection against a true base-frame centre."""
    y = np.array(
        [
            det_obs_range - math.hypot(truth[0], truth[1]),
            wrap_angle(det_obs_bearing - math.atan2(truth[1], truth[0])),
        ]
    )
    return float(y @ np.linalg.solve(cov, y))


def assert_close(det: Detections, i: int, truth: FloatArray, cfg: DetectorConfig) -> None:
    """Exact fits (free Hyper, known radius) within the 1 mm range rounding; the width radius
    within its own covariance (99.9 % chi-square(2) gate): it is quantised to one beam."""
    if cfg.radius_from_beam_width and cfg.known_radius_m is None:
        obs = det.observations
        d2 = nees(obs.range_m[i], obs.bearing_rad[i], obs.cov[i], truth)
        assert d2 < chi2.ppf(0.999, 2)
        assert det.centers_base[i] == pytest.approx(truth, abs=0.01)
    else:
        assert det.centers_base[i] == pytest.approx(truth, abs=2e-3)


# --------------------------------------------------------------------------------------------
# circle fit
# --------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    cx=st.floats(-20, 20),
    cy=st.floats(-20, 20),
    radius=st.floats(0.02, 5.0),
    start=st.floats(-math.pi, math.pi),
    span=st.floats(math.radians(60), 2 * math.pi),
    n=st.integers(4, 60),
)
def test_hyper_fit_recovers_exact_circles(
    cx: float, cy: float, radius: float, start: float, span: float, n: int
) -> None:
    t = start + span * np.arange(n) / (n - 1 if span < 2 * math.pi else n)
    pts = np.column_stack([cx + radius * np.cos(t), cy + radius * np.sin(t)])
    fit = fit_circles(pts, np.array([n]))
    scale = max(1.0, abs(cx), abs(cy))
    assert fit.centers[0] == pytest.approx([cx, cy], abs=1e-7 * scale)
    assert fit.radii[0] == pytest.approx(radius, abs=1e-7 * scale)


def test_batched_fit_matches_one_by_one_and_flags_lines() -> None:
    rng = np.random.default_rng(3)
    clusters = []
    for k in range(5):
        t = np.linspace(0, 1.5 + 0.3 * k, 8 + 3 * k)
        c = rng.uniform(-3, 3, 2)
        clusters.append(
            c
            + (0.1 + 0.05 * k) * np.column_stack([np.cos(t), np.sin(t)])
            + rng.normal(0, 0.003, (len(t), 2))
        )
    line = np.column_stack([np.linspace(0, 1, 6), 0.5 * np.linspace(0, 1, 6)])
    clusters.append(line)
    sizes = np.array([len(c) for c in clusters])
    batch = fit_circles(np.vstack(clusters), sizes)
    for k, c in enumerate(clusters[:-1]):
        one = fit_circles(c, np.array([len(c)]))
        assert batch.centers[k] == pytest.approx(one.centers[0], abs=1e-10)
        assert batch.radii[k] == pytest.approx(one.radii[0], abs=1e-10)
    assert np.isnan(batch.radii[-1]) or batch.radii[-1] > 1e6  # collinear: no finite circle


def _geometric_fit(pts: FloatArray, guess: FloatArray) -> FloatArray:
    def residual(p: FloatArray) -> FloatArray:
        out: FloatArray = np.hypot(pts[:, 0] - p[0], pts[:, 1] - p[1]) - p[2]
        return out

    result = least_squares(residual, guess, method="lm", xtol=1e-14, ftol=1e-14)
    sol: FloatArray = result.x
    return sol


def test_hyper_fit_agrees_with_geometric_least_squares_on_noisy_arcs() -> None:
    """The Hyper fit and the geometric (maximum-likelihood) fit differ by far less than the
    noise-driven error of either: both are first-order efficient (Al-Sharadqah & Chernov)."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        radius = rng.uniform(0.05, 1.0)
        span = rng.uniform(math.radians(90), 2 * math.pi)
        n = int(rng.integers(15, 60))
        sigma = 0.01 * radius
        t = rng.uniform(-math.pi, math.pi) + np.linspace(0, span, n)
        c = rng.uniform(-5, 5, 2)
        pts = c + radius * np.column_stack([np.cos(t), np.sin(t)]) + rng.normal(0, sigma, (n, 2))
        fit = fit_circles(pts, np.array([n]))
        ours = np.array([*fit.centers[0], fit.radii[0]])
        geo = _geometric_fit(pts, ours + 0.05 * radius)
        assert np.abs(ours - geo).max() < 0.3 * sigma
        assert np.abs(ours[:2] - c).max() < 10 * sigma  # and both are near the truth


def test_fixed_radius_refinement_recovers_centre() -> None:
    t = np.linspace(-0.6, 0.6, 5) + math.pi
    c = np.array([1.0, 0.3])
    pts = c + R_TB3 * np.column_stack([np.cos(t), np.sin(t)])
    got, radius = refine_fixed_radius(pts, np.array([5]), R_TB3, np.array([[0.98, 0.31]]))
    assert got[0] == pytest.approx(c, abs=1e-9)
    assert radius[0] == R_TB3
    # the width radius: R follows the centre distance, R = |c| sin(half angle)
    half = np.array([math.asin(R_TB3 / math.hypot(*c))])
    got, radius = refine_fixed_radius(
        pts, np.array([5]), 0.05, np.array([[0.98, 0.31]]), half_angle_rad=half, iterations=12
    )
    assert got[0] == pytest.approx(c, abs=1e-6)
    assert radius[0] == pytest.approx(R_TB3, abs=1e-6)


# --------------------------------------------------------------------------------------------
# the detector on synthetic scans
# --------------------------------------------------------------------------------------------


def test_detects_cylinder_in_base_frame_through_the_lidar_mount() -> None:
    mount = Pose2(-0.032, 0.01, 0.2)
    robot = RobotDescription(lidar_mount=mount)
    centre_base = np.array([0.7, -0.4])
    centre_scan = mount.inverse().apply(centre_base)
    ranges = cast(np.zeros(2), 0.0, [(float(centre_scan[0]), float(centre_scan[1]), R_TB3)], [])
    for cfg in MODES:
        det = CylinderDetector(cfg, robot).detect(scan_of(ranges))
        assert len(det) == 1
        assert_close(det, 0, centre_base, cfg)
        obs = det.observations
        assert obs.cov.shape == (1, 2, 2)
        assert np.all(np.linalg.eigvalsh(obs.cov[0]) > 0)
        assert obs.radius_m is not None
        assert obs.radius_m[0] == pytest.approx(R_TB3, abs=3e-3)


@pytest.mark.parametrize("bearing_deg", [0.0, 0.4, 359.6, 1.0])
def test_cylinder_straddling_the_wrap_around_is_reported_once(bearing_deg: float) -> None:
    b = math.radians(bearing_deg)
    centre = 0.5 * np.array([math.cos(b), math.sin(b)])
    ranges = cast(np.zeros(2), 0.0, [(float(centre[0]), float(centre[1]), R_TB3)], [])
    hit = np.flatnonzero(np.isfinite(ranges))
    assert 0 in hit
    assert BEAMS - 1 in hit
    for cfg in MODES:
        det = CylinderDetector(cfg, NO_MOUNT).detect(scan_of(ranges))
        assert len(det) == 1
        assert det.beam_counts[0] == len(hit)
        assert_close(det, 0, centre, cfg)


def test_partial_scan_does_not_wrap() -> None:
    """A 180-degree scan: the first and last beams are not neighbours."""
    ranges = cast(np.zeros(2), 0.0, [(0.5, 0.0, R_TB3)], [])
    half = np.concatenate([ranges[270:], ranges[:90]])  # beams -90..89 degrees
    scan = ScanSample(0, -math.pi / 2, INC, 0.12, 3.5, np.where(np.isfinite(half), half, 0.0))
    for cfg in MODES:
        det = CylinderDetector(cfg, NO_MOUNT).detect(scan)
        assert len(det) == 1
        assert_close(det, 0, np.array([0.5, 0.0]), cfg)
    # the same beams in a scan that claims the full turn would wrap: still one detection
    assert len(CylinderDetector().detect(scan_of(ranges))) == 1


def test_walls_and_corners_are_not_cylinders() -> None:
    rng = np.random.default_rng(11)
    walls = [*box(-2.5, 2.5, -2.5, 2.5), (-1.0, 0.5, 0.2, 0.5), (0.2, 0.5, 0.2, -0.4)]  # an L
    for cfg in MODES:
        detector = CylinderDetector(cfg, NO_MOUNT)
        false = 0
        for _ in range(150):
            origin = rng.uniform(-2.3, 2.3, 2)
            det = detector.detect(scan_of(cast(origin, rng.uniform(-3, 3), [], walls), rng))
            false += len(det)
        assert false == 0


def test_concave_arc_and_flat_partial_arc_are_rejected() -> None:
    # inside of a round room: small arcs of a circle seen from its inside
    room = cast(np.array([0.0, 0.0]), 0.0, [(0.3, 0.0, 0.5)], [], inside=True)
    concave = np.where(np.arange(BEAMS) < 40, room, np.inf)
    for cfg in MODES:
        det = CylinderDetector(cfg, NO_MOUNT).detect(scan_of(concave))
        assert len(det) == 0
        assert det.dropped.clusters == 1
    # a piece of a 22 cm drum, the rest hidden: a partial arc gives no landmark
    drum = cast(np.zeros(2), 0.0, [(0.8, 0.0, 0.22)], [])
    window = (np.arange(BEAMS) < 4) | (np.arange(BEAMS) > 351)
    for cfg in (KNOWN, WIDTH):  # (the free fit reports the drum's own circle: R = 0.22 m)
        det = CylinderDetector(cfg, NO_MOUNT).detect(scan_of(np.where(window, drum, np.inf)))
        assert len(det) == 0
        assert det.dropped.clusters == 1
    # the whole drum is one (unless the radius is known to be 38 mm)
    for cfg in (FREE, WIDTH):
        whole = CylinderDetector(cfg, NO_MOUNT).detect(scan_of(drum))
        assert len(whole) == 1
        assert whole.radii_m[0] == pytest.approx(0.22, abs=0.01)
    # a cylinder hidden in part behind a nearer one: a partial arc
    pair = cast(np.zeros(2), 0.0, [(0.6, 0.0, 0.05), (1.2, 0.1, 0.08)], [])
    for cfg in (FREE, WIDTH):
        det = CylinderDetector(cfg, NO_MOUNT).detect(scan_of(pair))
        assert len(det) == 1
        assert det.centers_base[0] == pytest.approx([0.6, 0.0], abs=0.01)
        assert det.dropped.partial_arc == 1


def test_big_cylinder_with_free_radius_and_known_radius_mismatch() -> None:
    ranges = cast(np.zeros(2), 0.0, [(1.2, 0.4, 0.15)], [])
    for cfg in (FREE, WIDTH):
        det = CylinderDetector(cfg, NO_MOUNT).detect(scan_of(ranges))
        assert len(det) == 1
        assert det.radii_m[0] == pytest.approx(0.15, abs=0.01)
        assert_close(det, 0, np.array([1.2, 0.4]), cfg)
    # with a 38 mm prior a 15 cm cylinder is too wide to be a landmark
    prior = CylinderDetector(KNOWN, NO_MOUNT).detect(scan_of(ranges))
    assert len(prior) == 0
    assert prior.dropped.too_wide == 1


def test_recall_precision_and_calibration_in_a_synthetic_arena() -> None:
    """Twelve 38 mm cylinders in a 5 m arena, 1 cm range noise: every cylinder hit by >= 4
    beams is found, nothing else is, centres within 1 cm RMS, and the covariance is calibrated
    (mean normalised squared error of the centres near 2, its chi-square(2) expectation)."""
    rng = np.random.default_rng(5)
    cyl: list[tuple[float, float, float]] = []
    while len(cyl) < 12:
        c = rng.uniform(-2.2, 2.2, 2)
        if all(math.hypot(c[0] - q[0], c[1] - q[1]) > 0.4 for q in cyl):
            cyl.append((float(c[0]), float(c[1]), R_TB3))
    centres = np.array([q[:2] for q in cyl])
    walls = box(-2.5, 2.5, -2.5, 2.5)
    detector = CylinderDetector(DetectorConfig(), RobotDescription())
    mount = RobotDescription().lidar_mount
    eligible = found = false = 0
    errors, nees = [], []
    for _ in range(120):
        while True:
            base_xy = rng.uniform(-2.3, 2.3, 2)
            if np.min(np.hypot(*(centres - base_xy).T)) > 0.2:
                break
        base = Pose2(base_xy[0], base_xy[1], rng.uniform(-math.pi, math.pi))
        lidar = base @ mount
        clean = cast(lidar.translation, lidar.theta, cyl, walls)
        det = detector.detect(scan_of(clean, rng))
        world = base.apply(det.centers_base) if len(det) else np.zeros((0, 2))
        for j, q in enumerate(cyl):
            alone = cast(lidar.translation, lidar.theta, [q], [])
            beams = int(np.sum(np.isfinite(alone) & (np.abs(alone - clean) < 1e-9)))
            if beams >= 4 and math.hypot(*(centres[j] - base_xy)) <= 3.0:
                eligible += 1
                found += bool(len(world)) and np.min(np.hypot(*(world - centres[j]).T)) < 0.1
        for i, w in enumerate(world):
            d = np.hypot(*(centres - w).T)
            j = int(np.argmin(d))
            if d[j] >= 0.1:
                false += 1
                continue
            errors.append(d[j])
            truth_base = base.inverse().apply(centres[j])
            y = np.array(
                [
                    det.observations.range_m[i] - math.hypot(*truth_base),
                    wrap_angle(
                        det.observations.bearing_rad[i] - math.atan2(truth_base[1], truth_base[0])
                    ),
                ]
            )
            nees.append(float(y @ np.linalg.solve(det.observations.cov[i], y)))
    assert eligible > 200
    assert found / eligible >= 0.99
    assert false == 0
    assert math.sqrt(np.mean(np.square(errors))) <= 0.01
    mean_nees = float(np.mean(nees))
    assert 1.0 <= mean_nees <= 2.6
    assert np.mean(np.array(nees) < chi2.ppf(0.99, 2)) >= 0.97


# --------------------------------------------------------------------------------------------
# bad scans
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fill", "field"),
    [
        (np.nan, "nan"),
        (0.0, "zero"),
        (np.inf, "inf"),
        (-np.inf, "inf"),
        (50.0, "out_of_limits"),
        (-1.0, "out_of_limits"),
    ],
)
def test_degenerate_scans_give_no_detections(fill: float, field: str) -> None:
    scan = ScanSample(0, 0.0, INC, 0.12, 3.5, np.full(BEAMS, fill))
    det = CylinderDetector().detect(scan)
    assert len(det) == 0
    assert len(det.observations) == 0
    assert det.dropped.as_dict()[field] == BEAMS


def test_one_beam_and_empty_scans() -> None:
    for ranges in (np.array([1.0]), np.array([]), np.array([np.nan])):
        det = CylinderDetector().detect(ScanSample(0, 0.0, INC, 0.12, 3.5, ranges))
        assert len(det) == 0


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"angle_increment": INC * 1.01}, "full turn"),  # 360 beams now span > 2 pi
        ({"angle_increment": 0.0}, "angle_increment is 0"),
        ({"angle_increment": math.nan}, "angle_increment is not finite"),
        ({"angle_min": math.inf}, "angle_min is not finite"),
        ({"range_max": math.nan}, "range_max is not finite"),
        ({"range_min": 4.0}, "range limits"),
    ],
)
def test_inconsistent_scans_raise_input_error(kwargs: dict[str, float], needle: str) -> None:
    fields = {"angle_min": 0.0, "angle_increment": INC, "range_min": 0.12, "range_max": 3.5}
    fields.update(kwargs)
    scan = ScanSample(
        7,
        fields["angle_min"],
        fields["angle_increment"],
        fields["range_min"],
        fields["range_max"],
        np.ones(BEAMS),
    )
    with pytest.raises(InputError, match=needle):
        CylinderDetector().detect(scan)


def test_two_dimensional_ranges_raise_input_error() -> None:
    with pytest.raises(InputError, match="one-dimensional"):
        CylinderDetector().detect(ScanSample(0, 0.0, INC, 0.12, 3.5, np.ones((2, 180))))


_any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
_range_value = st.one_of(
    st.sampled_from([0.0, math.nan, math.inf, -math.inf, -1.0, 0.5, 1.0, 3.4, 10.0]),
    st.floats(-5, 5),
)


@settings(max_examples=150, deadline=None)
@given(
    angle_min=st.one_of(st.floats(-10, 10), _any_float),
    angle_increment=st.one_of(st.floats(-0.1, 0.1), st.just(INC), _any_float),
    range_min=st.one_of(st.floats(0, 1), _any_float),
    range_max=st.one_of(st.floats(1, 10), _any_float),
    ranges=st.lists(_range_value, min_size=0, max_size=400),
)
def test_any_scan_gives_detections_or_input_error(
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    ranges: list[float],
) -> None:
    scan = ScanSample(0, angle_min, angle_increment, range_min, range_max, np.array(ranges))
    # a numpy warning would surface as an exception here; underflow is not one (numpy ignores
    # it by default: a denormal angle such as 2.2e-308 rad gives correct, tiny products)
    with np.errstate(all="raise", under="ignore"):
        try:
            det = CylinderDetector().detect(scan)
        except InputError:
            return
    assert len(det.observations) == len(det.radii_m) == len(det.centers_base)
    assert np.all(np.isfinite(det.observations.cov))
    assert det.dropped.beams <= len(ranges)


def test_config_rejects_inconsistent_thresholds() -> None:
    with pytest.raises(ConfigError, match="min_radius_m"):
        DetectorConfig(min_radius_m=0.3, max_radius_m=0.2)
    with pytest.raises(ConfigError, match="min_points"):
        DetectorConfig(min_points=2)
    with pytest.raises(ConfigError, match="cluster_gap_m"):
        DetectorConfig(cluster_gap_m=math.nan)


# --------------------------------------------------------------------------------------------
# a simulated landmark_field run (the benchmark measures whole runs; this is a fast subset)
# --------------------------------------------------------------------------------------------


def test_simulated_landmark_field_recall_precision_centre_error() -> None:
    from twinslam.sim.run import simulate
    from twinslam.sim.scenario import load_scenario
    from twinslam.sim.world import WorldGeometry

    scenario = load_scenario("landmark_field")
    recording = simulate(scenario, seed=3, duration_s=60.0)
    geometry = WorldGeometry(scenario.world)
    assert recording.true_landmarks is not None
    centres = recording.true_landmarks.positions
    truth = {t.stamp_ns: t.pose for t in recording.truth()}
    detector = CylinderDetector(DetectorConfig(), recording.robot)
    mount = recording.robot.lidar_mount
    eligible = found = detections = false = 0
    sq_err: list[float] = []
    scans = recording.of_type(ScanSample)[::2]
    for scan in scans:
        base = truth[scan.stamp_ns]
        lidar = base @ mount
        angles = lidar.theta + scan.angles()
        dirs = np.column_stack([np.cos(angles), np.sin(angles)])
        origins = np.broadcast_to(lidar.translation, dirs.shape).copy()
        t_cyl = geometry.cast_circles(origins, dirs)
        nearest = np.argmin(t_cyl, axis=1)
        t_near = t_cyl[np.arange(len(dirs)), nearest]
        valid = (t_near < geometry.cast_segments(origins, dirs).min(axis=1)) & (
            (t_near >= scan.range_min) & (t_near <= scan.range_max)
        )
        beams = np.bincount(nearest[valid], minlength=len(centres))
        near = np.hypot(*(centres - lidar.translation).T) <= 3.0
        det = detector.detect(scan)
        world = base.apply(det.centers_base) if len(det) else np.zeros((0, 2))
        for j in np.flatnonzero((beams >= 4) & near):
            eligible += 1
            found += bool(len(world)) and np.min(np.hypot(*(world - centres[j]).T)) < 0.1
        detections += len(world)
        for w in world:
            d = float(np.min(np.hypot(*(centres - w).T)))
            if d < 0.1:
                sq_err.append(d * d)
            else:
                false += 1
    assert len(scans) >= 100
    assert eligible >= 200
    assert found / eligible >= 0.98
    assert (detections - false) / detections >= 0.98
    assert math.sqrt(np.mean(sq_err)) <= 0.015


def test_reversed_scan_direction_gives_the_same_cylinder() -> None:
    """A lidar turning clockwise (negative angle_increment) sees the same centre."""
    centre = np.array([0.9, 0.35])
    ranges = cast(np.zeros(2), 0.0, [(float(centre[0]), float(centre[1]), 0.06)], [])
    fwd = scan_of(ranges)
    # beam i of the reversed scan points at -i degrees = beam (360 - i) of the forward one
    rev = ScanSample(0, 0.0, -INC, 0.12, 3.5, np.roll(fwd.ranges[::-1], 1))
    a = CylinderDetector(WIDTH, NO_MOUNT).detect(fwd)
    b = CylinderDetector(WIDTH, NO_MOUNT).detect(rev)
    assert len(a) == len(b) == 1
    assert b.centers_base[0] == pytest.approx(a.centers_base[0], abs=1e-9)


def test_config_round_trips_through_the_parameter_loader() -> None:
    from twinslam.frontend.config import build, to_dict

    cfg = DetectorConfig(known_radius_m=0.05, min_points=5)
    assert build(DetectorConfig, to_dict(cfg)) == cfg
    with pytest.raises(ConfigError, match="known_radius_m"):
        build(DetectorConfig, {"known_radius_m": "big"})

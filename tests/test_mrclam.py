"""The MR.CLAM reader and dataset parameters (UTIAS MR.CLAM, Leung et al., IJRR 2011).

Tests on the real Dataset 6 skip with a reason when ``<repo>/../shared/data`` is absent; the
damaged-file and synthetic-dataset tests write their own files to ``tmp_path``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from twinslam.frontend.errors import ConfigError, SourceError, TwinslamError
from twinslam.frontend.sources.mrclam import (
    CameraModel,
    MrclamParams,
    condition,
    correct_ranges,
    load_mrclam_params,
    mrclam_robots,
    prepare,
    read_mrclam,
)
from twinslam.frontend.types import LandmarkSample, Recording, TruthSample, VelocitySample

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
needs_data = pytest.mark.skipif(
    not DATA.is_dir(), reason=f"MR.CLAM Dataset 6 not found at {DATA} (../shared/data absent)"
)

HEADER = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# test copy\n"


# --------------------------------------------------------------------------------------------
# real data: robot 1 against an independent plain-numpy reading
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robot1() -> Recording:
    if not DATA.is_dir():
        pytest.skip(f"MR.CLAM Dataset 6 not found at {DATA} (../shared/data absent)")
    return read_mrclam(DATA, 1)


@needs_data
def test_dataset6_has_five_robots() -> None:
    assert mrclam_robots(DATA) == [1, 2, 3, 4, 5]


@needs_data
def test_robot1_counts_and_spans_match_plain_numpy(robot1: Recording) -> None:
    odo = np.loadtxt(DATA / "Robot1_Odometry.dat")
    gt = np.loadtxt(DATA / "Robot1_Groundtruth.dat")
    meas = np.loadtxt(DATA / "Robot1_Measurement.dat")
    bc = np.loadtxt(DATA / "Barcodes.dat").astype(int)
    subject_of = {int(b): int(s) for s, b in bc}
    subjects = np.array([subject_of.get(int(b), -1) for b in meas[:, 1]])
    landmark = (subjects >= 6) & (subjects <= 20)

    c = robot1.metadata["counts"]
    assert c["odometry_lines"] == len(odo) == 61785
    assert c["truth_samples"] == len(gt) == 49241
    assert c["measurement_lines"] == len(meas)
    assert c["landmark_measurements"] == int(landmark.sum()) == 1534
    assert c["measurements_of_robots"] == int(((subjects >= 1) & (subjects <= 5)).sum()) == 407
    assert c["measurements_of_unknown_barcodes"] == int((subjects == -1).sum()) == 1
    assert robot1.metadata["unknown_barcodes"] == [43]
    # one sample per camera frame: the detections of one image are logged up to 3 ms apart
    t_ms = np.round(meas[landmark, 0] * 1e3).astype(np.int64)
    frames = 1 + int((np.diff(t_ms) > 20).sum())
    assert c["landmark_samples"] == frames == 962
    assert frames < len(np.unique(t_ms))  # fewer than distinct stamps

    vel = robot1.of_type(VelocitySample)
    truth = robot1.of_type(TruthSample)
    lms = robot1.of_type(LandmarkSample)
    assert len(vel) == len(odo)  # odometry starts after the first Vicon stamp: nothing dropped
    assert len(truth) == len(gt)
    assert sum(len(s.range_m) for s in lms) == int(landmark.sum())
    # a frame sees a landmark once
    assert all(s.ids is not None and len(set(s.ids.tolist())) == len(s.ids) for s in lms)

    # spans: absolute int ns, rounded from the files' millisecond times
    lo, hi = robot1.metadata["truth_span_ns"]
    assert lo == round(gt[0, 0] * 1e3) * 1_000_000
    assert hi == round(gt[-1, 0] * 1e3) * 1_000_000
    assert (hi - lo) / 1e9 == pytest.approx(771.873, abs=1e-3)  # Vicon stops at ~772 s
    assert robot1.start_ns == lo
    assert (vel[-1].stamp_ns - lo) / 1e9 == pytest.approx(odo[-1, 0] - gt[0, 0], abs=1e-3)
    assert any("past the end of the ground truth" in w for w in robot1.metadata["warnings"])
    assert robot1.metadata["odometry_max_gap_s"] == pytest.approx(np.diff(odo[:, 0]).max(), 1e-3)

    # the start pose is the first Vicon pose; samples are in time order
    assert robot1.initial_pose.as_array() == pytest.approx(gt[0, 1:4])
    stamps = np.array([s.stamp_ns for s in robot1.samples])
    assert np.all(np.diff(stamps) >= 0)
    assert robot1.true_landmarks is not None
    assert robot1.true_landmarks.ids.tolist() == list(range(6, 21))
    assert np.isnan(robot1.true_landmarks.radii_m).all()


@needs_data
def test_robot1_barcodes_become_subject_ids(robot1: Recording) -> None:
    # File lines 5-6: "1248444189.599 14 3.787 -0.257" (barcode 14 = robot 2, skipped) and
    # "1248444189.599 90 6.758 -0.005" (barcode 90 = landmark subject 15).
    first = robot1.of_type(LandmarkSample)[0]
    assert first.stamp_ns == 1248444189_599_000_000
    assert first.ids is not None
    assert first.ids.tolist() == [15]
    assert first.range_m.tolist() == [6.758]
    assert first.bearing_rad.tolist() == [-0.005]
    ids = np.concatenate([s.ids for s in robot1.of_type(LandmarkSample) if s.ids is not None])
    assert set(ids.tolist()) <= set(range(6, 21))


# --------------------------------------------------------------------------------------------
# a synthetic dataset: skip counts, carried command, damaged files
# --------------------------------------------------------------------------------------------


def _write(path: Path, rows: list[str]) -> None:
    path.write_text(HEADER + "".join(r + "\n" for r in rows), encoding="utf-8")


def _tiny_dataset(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    _write(d / "Barcodes.dat", ["1 5", "2 14", "6 63", "7 81"])
    _write(d / "Landmark_Groundtruth.dat", ["6 1.0 2.0 0.0001 0.0001", "7 -1.0 0.5 0.0001 0.0001"])
    _write(
        d / "Robot1_Odometry.dat",
        ["99.990 0.1 0.0", "100.020 0.2 0.1", "100.500 0.2 0.1", "101.000 0.0 0.0"],
    )
    _write(
        d / "Robot1_Measurement.dat",
        [
            "99.500 63 2.0 0.1",  # before the first Vicon stamp: dropped
            "100.100 63 2.0 0.1",
            "100.100 14 1.5 0.0",  # robot 2
            "100.100 99 1.5 0.0",  # no such barcode
            "100.300 81 3.0 -0.2",
            "100.300 5 1.0 0.3",  # robot 1 (itself, as in the files)
        ],
    )
    _write(
        d / "Robot1_Groundtruth.dat",
        ["100.000 0.0 0.0 0.0", "100.500 0.05 0.0 0.01", "101.000 0.10 0.0 0.02"],
    )
    return d


def test_synthetic_dataset_counts_skips_and_carries_the_command(tmp_path: Path) -> None:
    d = _tiny_dataset(tmp_path / "tiny")
    assert mrclam_robots(d) == [1]
    rec = read_mrclam(d, 1)
    c = rec.metadata["counts"]
    assert c["measurements_of_robots"] == 2
    assert c["measurements_of_unknown_barcodes"] == 1
    assert c["measurements_before_truth"] == 1
    assert c["landmark_measurements"] == 2
    assert c["odometry_before_truth"] == 1
    assert rec.metadata["unknown_barcodes"] == [99]
    assert rec.metadata["truth_span_ns"] == (100_000_000_000, 101_000_000_000)
    assert rec.start_ns == 100_000_000_000
    vel = rec.of_type(VelocitySample)
    # the command logged at 99.990 s is in force at the first Vicon stamp: carried to it
    assert (vel[0].stamp_ns, vel[0].v_m_s, vel[0].w_rad_s) == (100_000_000_000, 0.1, 0.0)
    assert [s.stamp_ns for s in vel[1:]] == [100_020_000_000, 100_500_000_000, 101_000_000_000]
    lms = rec.of_type(LandmarkSample)
    assert [(s.stamp_ns, s.ids.tolist() if s.ids is not None else None) for s in lms] == [
        (100_100_000_000, [6]),
        (100_300_000_000, [7]),
    ]
    assert len(rec.metadata["warnings"]) >= 2


@pytest.mark.parametrize(
    ("file", "line_index", "replacement", "message"),
    [
        ("Robot1_Measurement.dat", 2, "100.100 63 2.0", "missing column 'bearing [rad]'"),
        ("Robot1_Odometry.dat", 1, "100.020 0.2 fast", "'fast' in number field"),
        ("Robot1_Groundtruth.dat", 1, "99.900 0.05 0.0 0.01", "time goes backwards"),
        ("Robot1_Measurement.dat", 0, "99.500 63.5 2.0 0.1", "expected an integer"),
        ("Robot1_Odometry.dat", 2, "100.500 nan 0.1", "expected a finite number"),
        ("Robot1_Odometry.dat", 0, "99.990 0.1 0.0 7", "4 columns, expected 3"),
        ("Barcodes.dat", 3, "7 63", "barcode 63 given twice"),
    ],
)
def test_damaged_file_gives_one_error_naming_file_and_line(
    tmp_path: Path, file: str, line_index: int, replacement: str, message: str
) -> None:
    d = _tiny_dataset(tmp_path / "damaged")
    path = d / file
    lines = path.read_text(encoding="utf-8").splitlines()
    data_lines = [i for i, t in enumerate(lines) if t and not t.startswith("#")]
    target = data_lines[line_index]
    lines[target] = replacement
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(SourceError) as info:
        read_mrclam(d, 1)
    text = str(info.value)
    assert file in text
    assert f"line {target + 1}:" in text
    assert message in text


@needs_data
def test_damaged_copy_of_real_file_names_the_line(tmp_path: Path) -> None:
    d = tmp_path / "copy"
    d.mkdir()
    for name in ("Barcodes.dat", "Landmark_Groundtruth.dat"):
        (d / name).write_bytes((DATA / name).read_bytes())
    for kind in ("Odometry", "Measurement", "Groundtruth"):
        lines = (DATA / f"Robot1_{kind}.dat").read_text(encoding="utf-8").splitlines()[:3000]
        if kind == "Groundtruth":
            lines[1500] = lines[1500].rsplit(None, 1)[0]  # drop the orientation column
        (d / f"Robot1_{kind}.dat").write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(SourceError, match=r"Robot1_Groundtruth\.dat: line 1501: missing column"):
        read_mrclam(d, 1)


def test_missing_files_and_folders_are_source_errors(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="not a directory"):
        read_mrclam(tmp_path / "nowhere", 1)
    d = _tiny_dataset(tmp_path / "tiny")
    with pytest.raises(SourceError, match=r"Robot2_Odometry\.dat: no such file"):
        read_mrclam(d, 2)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SourceError, match="no RobotN_"):
        mrclam_robots(empty)


# --------------------------------------------------------------------------------------------
# dataset parameters and the camera model
# --------------------------------------------------------------------------------------------


def test_shipped_parameters_load_typed() -> None:
    params = load_mrclam_params()
    assert isinstance(params, MrclamParams)
    # values written in the shipped file (fitted on robot 3), not the code defaults
    assert params.camera.range_scale_bias_per_rad2 == pytest.approx(-0.51)
    assert params.measurement.range_std_per_m > 0
    assert params.odometry_latency_s == pytest.approx(0.19)
    assert params.motion.a3 > 0
    assert params.initial.cov().shape == (3, 3)
    from twinslam.compare.config import mrclam_backend_options

    options = mrclam_backend_options()  # the EKF on this data: the OC-EKF
    assert options["ekf"].jacobians == "observability_constrained"
    assert options["ekf"].iterations == 1
    # the EKF's mixture update of ambiguous observations reuses the association's own figures
    assert options["ekf"].ambiguous == "mixture"
    assert options["ekf"].ambiguous_gate_d2 == params.association.match_gate_d2
    assert options["ekf"].ambiguous_radius_m == params.careful.ambiguity_radius_m
    assert options["ekf"].ambiguous_max_extent_m == params.careful.new_min_distance_m
    assert options["graph"].batch_recheck_matches  # the smoother judges the matches again
    # which landmark a measurement came from is judged on one measurement's spread, the same
    # fractions of the (time-correlation inflated) covariance for both back ends
    ekf, graph = options["ekf"], options["graph"]
    assert 0 < ekf.ambiguous_range_variance_scale < 1
    assert 0 < ekf.ambiguous_bearing_variance_scale < 1
    assert graph.batch_reassociation_range_variance_scale == ekf.ambiguous_range_variance_scale
    assert graph.batch_reassociation_bearing_variance_scale == ekf.ambiguous_bearing_variance_scale
    assert options["keyframes"].enabled  # ~67 Hz odometry composed to ~10 Hz predicts
    assert options["keyframes"].max_interval_s == pytest.approx(0.1)
    # JCBB bounded by its node count only: the figures must not depend on the machine's load
    assert params.association.jcbb_max_time_s >= 1.0
    assert params.association.jcbb_unpaired_cost_d2 == params.association.match_gate_d2


def test_parameter_file_errors_name_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("mrclam:\n  ros__parameters:\n    motion: {a1: fast}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.yaml.*mrclam\.motion\.a1"):
        load_mrclam_params(bad)
    bad.write_text("mrclam:\n  ros__parameters:\n    camera: {range_gain: 1}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="range_gain"):
        load_mrclam_params(bad)


def test_range_correction_inverts_the_bias_model() -> None:
    cam = CameraModel(
        range_scale_bias=0.02, range_scale_bias_per_rad2=-0.5, max_abs_bearing_rad=0.8
    )
    r_meas = np.array([1.0, 3.0, 6.0])
    b = np.array([0.0, 0.3, -0.5])
    r_true = correct_ranges(r_meas, b, cam)
    # the model: r_meas - r_true = r_meas (k0 + k2 b^2)
    assert r_meas - r_true == pytest.approx(r_meas * (0.02 - 0.5 * b * b))
    assert r_true[0] == pytest.approx(0.98)
    assert r_true[2] == pytest.approx(6.0 * (1 - 0.02 + 0.5 * 0.25))


def test_condition_drops_outside_the_camera_window() -> None:
    cam = CameraModel(max_abs_bearing_rad=0.6, min_range_m=0.5, max_range_m=8.0)
    s = LandmarkSample(
        5, np.array([6, 7, 8, 9]), np.array([2.0, 0.2, 9.0, 3.0]), np.array([0.1, 0.0, 0.0, 0.7])
    )
    kept, dropped = condition(s, cam)
    assert dropped == 3
    assert kept is not None
    assert kept.ids is not None
    assert kept.ids.tolist() == [6]
    none, dropped_all = condition(LandmarkSample(5, None, np.array([0.1]), np.array([0.0])), cam)
    assert none is None
    assert dropped_all == 1
    with pytest.raises(ConfigError, match="correction factor"):
        CameraModel(range_scale_bias_per_rad2=-2.0, max_abs_bearing_rad=1.0)


def test_prepare_applies_the_camera_model_to_every_sample(tmp_path: Path) -> None:
    rec = read_mrclam(_tiny_dataset(tmp_path / "tiny"), 1)
    params = MrclamParams(camera=CameraModel(range_scale_bias=0.1))
    out = prepare(rec, params)
    before = [s.range_m[0] for s in rec.of_type(LandmarkSample)]
    after = [s.range_m[0] for s in out.of_type(LandmarkSample)]
    assert after == pytest.approx([0.9 * r for r in before])
    assert out.metadata["counts"]["prefilter_dropped"] == 0
    assert out.metadata["mrclam_params"]["camera"]["range_scale_bias"] == 0.1
    assert len(out.of_type(VelocitySample)) == len(rec.of_type(VelocitySample))
    assert math.isclose(out.initial_pose.theta, 0.0)


# --------------------------------------------------------------------------------------------
# a short slice through both back ends (known association)
# --------------------------------------------------------------------------------------------

SLICE_S = (60.0, 120.0)


def _run_slice(kind: str, robot: int, association: str = "known") -> tuple[float, int, int, int]:
    """Robot ``robot`` of Dataset 6 over ``SLICE_S`` (seconds after the first Vicon stamp),
    started from the Vicon pose there: position RMSE at 10 Hz against Vicon, landmarks mapped.
    With an ``association`` other than ``known`` the barcodes are removed before the update."""
    import dataclasses

    from twinslam.compare.config import mrclam_backend_options
    from twinslam.ekf.slam import EkfSlam
    from twinslam.frontend.odometry import VelocityOdometry
    from twinslam.frontend.sources.mrclam import mrclam_policy, observations
    from twinslam.graph.slam import GraphSlam

    params = load_mrclam_params()
    rec = prepare(read_mrclam(DATA, robot), params)
    truth = rec.of_type(TruthSample)
    t_ns = np.array([s.stamp_ns for s in truth])
    xyt = np.array([s.pose.as_array() for s in truth])
    xyt[:, 2] = np.unwrap(xyt[:, 2])
    lo = int(t_ns[0] + SLICE_S[0] * 1e9)
    hi = int(t_ns[0] + SLICE_S[1] * 1e9)
    k0 = int(np.searchsorted(t_ns, lo))
    lo = int(t_ns[k0])
    start = truth[k0].pose
    policy = mrclam_policy(association, params)
    cov0 = params.initial.cov()
    options = mrclam_backend_options()  # what `twinslam run --mrclam` uses
    backend: EkfSlam | GraphSlam = (
        EkfSlam(options["ekf"], initial_pose=start, initial_cov=cov0, policy=policy)
        if kind == "ekf"
        else GraphSlam(options["graph"], initial_pose=start, initial_cov=cov0, policy=policy)
    )
    odom = VelocityOdometry(params.motion, start)
    in_force: VelocitySample | None = None
    updates = failed = 0
    for s in rec.samples:
        if s.stamp_ns > hi:
            break
        if isinstance(s, VelocitySample):
            if s.stamp_ns <= lo:
                in_force = s
                continue
            if in_force is not None:
                odom.step(VelocitySample(lo, in_force.v_m_s, in_force.w_rad_s))
                in_force = None
            step = odom.step(s)
            if step is not None:
                backend.predict(step)
        elif isinstance(s, LandmarkSample) and s.stamp_ns > lo:
            step = odom.advance(s.stamp_ns)
            if step is not None:
                backend.predict(step)
            updates += 1
            obs = observations(s, params)
            if association != "known":
                obs = dataclasses.replace(obs, ids=None)
            try:
                backend.update(obs)
            except TwinslamError:  # refused, state unchanged (the runner skips and counts too)
                failed += 1
    traj = backend.trajectory()
    est_t = np.array([p.stamp_ns for p in traj], dtype=np.float64)
    est_xy = np.array([[p.pose.x, p.pose.y] for p in traj])
    grid = np.arange(lo, hi, 100_000_000, dtype=np.float64)
    ref = np.column_stack([np.interp(grid, t_ns, xyt[:, 0]), np.interp(grid, t_ns, xyt[:, 1])])
    est = np.column_stack(
        [np.interp(grid, est_t, est_xy[:, 0]), np.interp(grid, est_t, est_xy[:, 1])]
    )
    ate = float(np.sqrt(np.mean(np.sum((est - ref) ** 2, axis=1))))
    return ate, len(backend.estimate().landmark_ids), updates, failed


@needs_data
@pytest.mark.parametrize("kind", ["ekf", "graph"])
def test_short_slice_through_both_back_ends(kind: str) -> None:
    """Robot 3, 60-120 s, known association: 126 camera frames of 13 landmarks.  Dead reckoning
    over this slice has an RMSE of 0.17 m; both back ends measured ~0.05 m."""
    ate, landmarks, updates, failed = _run_slice(kind, 3)
    assert updates == 126
    assert landmarks == 13
    assert ate < 0.10
    assert failed <= 0.05 * updates  # updates a back end refuses (state unchanged) stay rare


def test_prepare_restamps_odometry_by_the_latency(tmp_path: Path) -> None:
    rec = read_mrclam(_tiny_dataset(tmp_path / "tiny"), 1)
    out = prepare(rec, MrclamParams(odometry_latency_s=0.2))
    before = [s.stamp_ns for s in rec.of_type(VelocitySample)]
    after = [s.stamp_ns for s in out.of_type(VelocitySample)]
    assert after == [t + 200_000_000 for t in before]
    stamps = [s.stamp_ns for s in out.samples]
    assert stamps == sorted(stamps)
    assert [s.stamp_ns for s in out.of_type(TruthSample)] == [
        s.stamp_ns for s in rec.of_type(TruthSample)
    ]
    with pytest.raises(ConfigError, match="odometry_latency_s"):
        MrclamParams(odometry_latency_s=-0.1)


def test_gated_known_policy_rejects_a_misread_barcode() -> None:
    from twinslam.frontend.association import LandmarkBelief
    from twinslam.frontend.noise import RangeBearingNoise
    from twinslam.frontend.se2 import Pose2
    from twinslam.frontend.sources.mrclam import GatedKnownPolicy, mrclam_policy
    from twinslam.frontend.types import Decision, Observations

    # one mapped landmark, id 9, predicted at range 3 m, bearing 0.1 rad
    belief = LandmarkBelief(
        Pose2(0.0, 0.0, 0.0),
        np.array([9]),
        np.array([[3.0 * math.cos(0.1), 3.0 * math.sin(0.1)]]),
        np.array([[3.0, 0.1]]),
        np.array([np.diag([0.01**2, 0.005**2])]),
    )
    noise = RangeBearingNoise(range_std_m=0.0, range_std_per_m=0.02, bearing_std_rad=0.02)
    policy = GatedKnownPolicy(16.0)

    def decide(range_m: float, bearing_rad: float, landmark_id: int) -> tuple[Decision, float]:
        r = np.array([range_m])
        obs = Observations(7, r, np.array([bearing_rad]), noise.covs(r), np.array([landmark_id]))
        (a,) = policy.associate(obs, belief)
        return a.decision, math.inf if a.distance is None else a.distance

    good, d2_good = decide(3.05, 0.12, 9)
    assert good is Decision.MATCHED
    assert d2_good < 16.0
    misread, d2_misread = decide(3.0, 0.1 + 2.6, 9)  # barcode 9 read on another tube
    assert misread is Decision.REJECTED
    assert d2_misread > 1000.0
    assert decide(2.0, -0.3, 11)[0] is Decision.NEW  # first sighting of landmark 11
    assert isinstance(mrclam_policy("known", load_mrclam_params()), GatedKnownPolicy)
    assert mrclam_policy("jcbb", load_mrclam_params()).name == "jcbb"


# --------------------------------------------------------------------------------------------
# the iterated EKF update (an option of EkfConfig used for this dataset's large corrections)
# --------------------------------------------------------------------------------------------


def test_iterated_ekf_update_reaches_the_posterior_mode() -> None:
    """A loop closure after a 0.5 rad heading error: two landmarks mapped before, seen again.
    The iterated joint update must land on the minimiser of ``|x - x0|_P^2 + |z - h(x)|_R^2``
    (scipy least squares on the same Gaussian posterior); one linearisation does not."""
    from scipy.optimize import least_squares

    from twinslam.ekf.slam import EkfConfig, EkfSlam
    from twinslam.frontend.association import KnownPolicy
    from twinslam.frontend.se2 import Pose2, wrap_angles
    from twinslam.frontend.types import Observations, OdometryStep

    def build(iterations: int) -> EkfSlam:
        ekf = EkfSlam(
            EkfConfig(iterations=iterations),
            initial_pose=Pose2(0.0, 0.0, 0.0),
            initial_cov=np.diag([1e-4, 1e-4, 1e-4]),
            policy=KnownPolicy(),
        )
        r0 = np.array([4.0, 5.0])
        ekf.update(
            Observations(
                0,
                r0,
                np.array([0.3, -0.4]),
                np.array([np.diag([1e-3, 1e-4])] * 2),
                np.array([1, 2]),
            )
        )
        delta = Pose2(0.5, 0.0, 0.0)
        ekf.predict(OdometryStep(1, 0, delta, np.diag([0.01, 0.01, 0.25]), delta))
        return ekf

    def z_of(pose: Pose2, pts: np.ndarray) -> np.ndarray:
        d = pts - pose.translation
        return np.column_stack(
            [np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]) - pose.theta]
        )

    prior = build(1)
    x0, p0 = prior.state, prior.covariance
    # the true robot turned 0.5 rad the filter does not know about
    truth = Pose2(0.5, 0.0, 0.5)
    z = z_of(truth, x0[3:].reshape(2, 2))
    cov = np.array([np.diag([1e-3, 1e-4])] * 2)
    obs = Observations(2, z[:, 0], wrap_angles(z[:, 1]), cov, np.array([1, 2]))
    l_p = np.linalg.cholesky(np.linalg.inv(p0))
    r_w = np.diag(1.0 / np.sqrt([1e-3, 1e-4, 1e-3, 1e-4]))

    def residual(x: np.ndarray) -> np.ndarray:
        pred = z_of(Pose2(x[0], x[1], x[2]), x[3:].reshape(2, 2))
        e = np.column_stack([z[:, 0] - pred[:, 0], wrap_angles(z[:, 1] - pred[:, 1])]).reshape(-1)
        return np.concatenate([l_p.T @ (x - x0), r_w @ e])

    mode = least_squares(residual, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14).x
    iterated = build(20)
    report = iterated.update(obs)
    assert [o.decision.name for o in report.outcomes] == ["MATCHED", "MATCHED"]
    assert iterated.state == pytest.approx(mode, abs=1e-6)
    once = build(1)
    once.update(obs)
    assert np.max(np.abs(once.state - mode)) > 10 * np.max(np.abs(iterated.state - mode))
    assert np.all(np.linalg.eigvalsh(iterated.covariance) > 0)
    with pytest.raises(ConfigError, match="iterations"):
        EkfConfig(iterations=0)


# --------------------------------------------------------------------------------------------
# unknown association's careful rules (TentativePolicy)
# --------------------------------------------------------------------------------------------


def _two_tube_belief(mapped: int) -> object:
    """Two tubes 0.2 m apart 3 m ahead (the dataset's clusters); ``mapped`` of them in the map,
    with a pose uncertainty that makes both compatible with either observation."""
    from twinslam.frontend.association import LandmarkBelief
    from twinslam.frontend.se2 import Pose2

    pts = np.array([[3.0, 0.1], [3.0, -0.1]])[:mapped]
    d = pts
    pred = np.column_stack([np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0])])
    hph = np.array([np.diag([0.02**2, 0.03**2])] * mapped).reshape(-1, 2, 2)
    return LandmarkBelief(Pose2(0.0, 0.0, 0.0), np.arange(mapped) + 6, pts, pred, hph)


def _tube_obs(bearings: list[float], stamp_ns: int = 0) -> object:
    from twinslam.frontend.noise import RangeBearingNoise
    from twinslam.frontend.types import Observations

    r = np.full(len(bearings), 3.0)
    noise = RangeBearingNoise(range_std_m=0.0, range_std_per_m=0.023, bearing_std_rad=0.0175)
    return Observations(stamp_ns, r, np.array(bearings), noise.covs(r), None)


def test_careful_association_rules() -> None:
    from twinslam.frontend.association import MahalanobisPolicy, TentativePolicy
    from twinslam.frontend.types import Decision

    def policy(confirmations: int = 1) -> TentativePolicy:
        return TentativePolicy(
            MahalanobisPolicy(16.0, 25.0),
            match_gate_d2=16.0,
            new_gate_d2=25.0,
            frame_noise_range_std_per_m=0.010,
            frame_noise_bearing_std_rad=0.0097,
            confirmations=confirmations,
        )

    b1, b2 = math.atan2(0.1, 3.0), math.atan2(-0.1, 3.0)  # +-0.033 rad
    inner = MahalanobisPolicy(16.0, 25.0)
    # 1. ambiguity: one tube seen alone, both mapped and both compatible -> no update
    both = _two_tube_belief(2)
    (a,) = inner.associate(_tube_obs([b1]), both)  # type: ignore[arg-type]
    assert a.decision is Decision.MATCHED  # the inner policy would commit to one of them
    (a,) = policy().associate(_tube_obs([b1]), both)  # type: ignore[arg-type]
    assert a.decision is Decision.REJECTED
    # both seen in one frame: one-to-one, no rival left, both matched to the right tube
    out = policy().associate(_tube_obs([b1, b2]), both)  # type: ignore[arg-type]
    assert [(o.decision, o.landmark_id) for o in out] == [
        (Decision.MATCHED, 6),
        (Decision.MATCHED, 7),
    ]
    # 2. side by side: only tube 6 mapped; the inner policy rejects the second observation
    # (d2 < new gate against tube 6), but 0.067 rad apart in one frame is d2 = 24 > 16 against
    # the per-frame noise of the two: a different tube, so it becomes a new landmark
    one = _two_tube_belief(1)
    first, second = inner.associate(_tube_obs([b1, b2]), one)  # type: ignore[arg-type]
    assert (first.decision, second.decision) == (Decision.MATCHED, Decision.REJECTED)
    first, second = policy().associate(_tube_obs([b1, b2]), one)  # type: ignore[arg-type]
    assert (first.decision, first.landmark_id, second.decision) == (
        Decision.MATCHED,
        6,
        Decision.NEW,
    )
    # 3. tentative landmarks: with 3 confirmations a lone sighting is held back twice
    p = policy(confirmations=3)
    empty = _two_tube_belief(0)
    decisions = [
        p.associate(_tube_obs([b1], stamp_ns=k * 250_000_000), empty)[0].decision  # type: ignore[arg-type]
        for k in range(3)
    ]
    assert decisions == [Decision.REJECTED, Decision.REJECTED, Decision.NEW]
    assert p.candidates == 0
    # a candidate not seen again within the window is forgotten
    p.associate(_tube_obs([b1], stamp_ns=10_000_000_000), empty)  # type: ignore[arg-type]
    p.associate(_tube_obs([b1], stamp_ns=20_000_000_000), empty)  # type: ignore[arg-type]
    assert p.candidates == 1

    # 5. no new landmark next to a mapped one: tube 6 mapped, an observation 0.5 m beyond it
    # is beyond the new gate (NEW for the inner policy) but within 1 m of tube 6 -> rejected;
    # side by side (rule 2) still creates tube 7 next to it; 1.5 m beyond it is a new landmark
    def placed(policy_object: TentativePolicy, r: float) -> Decision:
        obs = _tube_obs([b1])
        far = dataclasses.replace(obs, range_m=np.array([r]))  # type: ignore[type-var]
        return policy_object.associate(far, one)[0].decision  # type: ignore[arg-type]

    near = TentativePolicy(
        MahalanobisPolicy(16.0, 25.0),
        match_gate_d2=16.0,
        new_gate_d2=25.0,
        frame_noise_range_std_per_m=0.010,
        frame_noise_bearing_std_rad=0.0097,
        confirmations=1,
        new_min_distance_m=1.0,
    )
    assert (
        inner.associate(dataclasses.replace(_tube_obs([b1]), range_m=np.array([3.5])), one)[  # type: ignore[arg-type,type-var]
            0
        ].decision
        is Decision.NEW
    )
    assert placed(near, 3.5) is Decision.REJECTED
    assert placed(policy(), 3.5) is Decision.NEW  # the rule is off by default
    assert placed(near, 4.5) is Decision.NEW
    assert [o.decision for o in near.associate(_tube_obs([b1, b2]), one)] == [  # type: ignore[arg-type]
        Decision.MATCHED,
        Decision.NEW,
    ]
    # 4. rigid consistency: two observations 0.2 m apart matched to two landmarks 3 m apart in
    # the map (a constellation that fits only under a wrong pose) -> the worse match is dropped
    from twinslam.frontend.association import Association, LandmarkBelief
    from twinslam.frontend.se2 import Pose2

    far = LandmarkBelief(
        Pose2(0.0, 0.0, 0.0),
        np.array([6, 7]),
        np.array([[3.0, 0.1], [3.0, -2.9]]),
        np.zeros((2, 2)),
        np.zeros((2, 2, 2)),
    )
    decided = [
        Association(0, Decision.MATCHED, 6, 1.0),
        Association(1, Decision.MATCHED, 7, 9.0),
    ]
    checked = policy()._rigid_check(_tube_obs([b1, b2]), far, decided)  # type: ignore[arg-type]
    assert [(a.decision, a.landmark_id) for a in checked] == [
        (Decision.MATCHED, 6),
        (Decision.REJECTED, None),
    ]
    tubes = _two_tube_belief(2)
    assert policy()._rigid_check(_tube_obs([b1, b2]), tubes, decided) == decided  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="confirmations"):
        policy(confirmations=0)
    with pytest.raises(ConfigError, match="new_min_distance_m"):
        TentativePolicy(
            MahalanobisPolicy(16.0, 25.0),
            match_gate_d2=16.0,
            new_gate_d2=25.0,
            frame_noise_range_std_per_m=0.010,
            frame_noise_bearing_std_rad=0.0097,
            new_min_distance_m=-1.0,
        )


@needs_data
@pytest.mark.parametrize("kind", ["ekf", "graph"])
def test_short_slice_unknown_association(kind: str) -> None:
    """The same slice with the barcodes removed (jcbb with the careful rules of mrclam.yaml):
    the same 13 landmarks as with the barcodes; both back ends measured ~0.075 m."""
    ate, landmarks, updates, failed = _run_slice(kind, 3, "jcbb")
    assert updates == 126
    assert landmarks == 13
    assert ate < 0.10
    assert failed <= 0.05 * updates

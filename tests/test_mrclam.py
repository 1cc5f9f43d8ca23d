"""The MR.CLAM source: its reader, its recommended configuration, and runs on the real data
(UTIAS MR.CLAM, Leung et al., IJRR 2011).

Tests on the real Dataset 6 skip with a reason when ``<repo>/../shared/data`` is absent; the
damaged-file and synthetic-dataset tests write their own files to ``tmp_path``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tests.metrics_json import without_runtimes
from twinslam.compare.config import (
    RunConfig,
    SourceConfig,
    config_for,
    config_from_mapping,
    load_config,
)
from twinslam.frontend.conditioning import prepare
from twinslam.frontend.errors import SourceError, TwinslamError
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.sources.mrclam import MrclamSource, mrclam_robots, read_mrclam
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
    assert all(s.ids is not None for s in lms)
    assert all(len(set(s.ids.tolist())) == len(s.ids) for s in lms if s.ids is not None)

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
# the recommended configuration: an overlay beneath a run's own options
# --------------------------------------------------------------------------------------------


def _mrclam_source(robot: int = 3) -> SourceConfig:
    return SourceConfig(mrclam=str(DATA), robot=robot)


def test_the_overlay_configures_the_run_and_yields_to_the_runs_own_options() -> None:
    config = config_for(_mrclam_source())
    overlay = MrclamSource.recommended()
    # everything the overlay names is in the configuration, as ordinary options
    assert config.association.policy == overlay["association"]["policy"]
    assert config.association.careful.enabled is overlay["association"]["careful"]["enabled"]
    assert config.conditioning.odometry_latency_s == overlay["conditioning"]["odometry_latency_s"]
    assert config.noise.velocity is not None
    assert config.noise.landmark is not None
    assert tuple(config.initial_std) == tuple(overlay["initial_std"])
    assert config.keyframes.enabled is overlay["keyframes"]["enabled"]
    # a run's own option wins; what it leaves out still comes from the overlay
    mine = config_from_mapping(
        {"source": {"mrclam": str(DATA), "robot": 3}, "association": {"new_gate_d2": 50.0}}
    )
    assert mine.association.new_gate_d2 == 50.0
    assert mine.association.match_gate_d2 == config.association.match_gate_d2
    assert mine.association.careful == config.association.careful
    # a simulated world recommends nothing: its configuration is the defaults
    assert config_for(SourceConfig(world="landmark_field")) == RunConfig()


def test_a_saved_config_reads_back_to_the_same_configuration(tmp_path: Path) -> None:
    from twinslam.compare.config import config_to_yaml

    config = config_for(_mrclam_source(), association={"policy": "jcbb"})
    path = tmp_path / "config.yaml"
    path.write_text(config_to_yaml(config), encoding="utf-8")
    assert load_config(path) == config


def test_both_back_ends_get_one_measurements_spread_from_the_noise_model() -> None:
    """The camera's errors are correlated in time: the overlay inflates the fused covariance and
    gives one measurement's own spread as a fraction of it, which the observations carry."""
    from twinslam.frontend.measurements import observations_from_landmarks

    noise = config_for(_mrclam_source()).noise.landmark
    assert noise is not None
    assert 0 < noise.single_range_variance_fraction < 1
    assert 0 < noise.single_bearing_variance_fraction < 1
    sample = LandmarkSample(0, np.array([6]), np.array([3.0]), np.array([0.1]))
    obs = observations_from_landmarks(sample, noise)
    assert obs.single_cov is not None
    assert np.all(np.diag(obs.single_cov[0]) < np.diag(obs.cov[0]))


# --------------------------------------------------------------------------------------------
# a short slice through both back ends, configured as `twinslam run --mrclam` configures them
# --------------------------------------------------------------------------------------------

SLICE_S = (60.0, 120.0)


def _run_slice(kind: str, robot: int, association: str = "known") -> tuple[float, int, int, int]:
    """Robot ``robot`` of Dataset 6 over ``SLICE_S`` (seconds after the first Vicon stamp),
    started from the Vicon pose there: position RMSE at 10 Hz against Vicon, landmarks mapped.
    With an ``association`` other than ``known`` the barcodes are removed before the update."""
    from twinslam.ekf.slam import EkfSlam
    from twinslam.frontend.association import make_policy
    from twinslam.frontend.measurements import observations_from_landmarks
    from twinslam.frontend.odometry import VelocityOdometry
    from twinslam.graph.slam import GraphSlam

    config = config_for(_mrclam_source(robot), association={"policy": association})
    assert config.noise.velocity is not None
    assert config.noise.landmark is not None
    rec = prepare(read_mrclam(DATA, robot), config.conditioning)
    truth = rec.of_type(TruthSample)
    t_ns = np.array([s.stamp_ns for s in truth])
    xyt = np.array([s.pose.as_array() for s in truth])
    xyt[:, 2] = np.unwrap(xyt[:, 2])
    lo = int(t_ns[0] + SLICE_S[0] * 1e9)
    hi = int(t_ns[0] + SLICE_S[1] * 1e9)
    k0 = int(np.searchsorted(t_ns, lo))
    lo = int(t_ns[k0])
    start = truth[k0].pose
    policy = make_policy(config.association)
    cov0 = np.diag(np.square(config.initial_std))
    backend: EkfSlam | GraphSlam = (
        EkfSlam(config.ekf, initial_pose=start, initial_cov=cov0, policy=policy)
        if kind == "ekf"
        else GraphSlam(config.graph, initial_pose=start, initial_cov=cov0, policy=policy)
    )
    odom = VelocityOdometry(config.noise.velocity, start)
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
            obs = observations_from_landmarks(s, config.noise.landmark)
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


@needs_data
@pytest.mark.parametrize("kind", ["ekf", "graph"])
def test_short_slice_unknown_association(kind: str) -> None:
    """The same slice with the barcodes removed (jcbb with the careful rules the overlay turns
    on): the same 13 landmarks as with the barcodes; both back ends measured ~0.075 m."""
    ate, landmarks, updates, failed = _run_slice(kind, 3, "jcbb")
    assert updates == 126
    assert landmarks == 13
    assert ate < 0.10
    assert failed <= 0.05 * updates


# --------------------------------------------------------------------------------------------
# the saved config.yaml reproduces a run
# --------------------------------------------------------------------------------------------


@needs_data
def test_rerun_from_the_saved_config_reproduces_an_mrclam_run(tmp_path: Path) -> None:
    """`twinslam run --mrclam ... --robot 3 --association jcbb` (its first 60 s), then
    `twinslam run --config OUT/config.yaml`: the same metrics.json apart from runtimes."""
    import json

    from twinslam.compare.cli import main

    first, second = tmp_path / "first", tmp_path / "second"
    argv = ["run", "--mrclam", str(DATA), "--robot", "3", "--association", "jcbb"]
    assert main([*argv, "--duration", "60", "--out", str(first)]) == 0
    assert main(["run", "--config", str(first / "config.yaml"), "--out", str(second)]) == 0
    a = json.loads((first / "metrics.json").read_text(encoding="utf-8"))
    b = json.loads((second / "metrics.json").read_text(encoding="utf-8"))
    assert without_runtimes(a) == without_runtimes(b)
    # the EKF's mixture update is on there (the overlay turns it on) and its count is reported
    assert a["estimators"]["ekf"]["mixture_updates"] >= 0
    assert "mixture_updates" not in a["estimators"]["graph"]
    # the saved file holds the source's recommended options, written out
    saved = load_config(first / "config.yaml")
    assert saved.association.careful.enabled
    assert saved.conditioning.odometry_latency_s > 0
    assert saved.source.duration_s == 60.0


DATASET1 = DATA.parent / "MRCLAM_Dataset1"


@pytest.mark.skipif(not DATASET1.is_dir(), reason="MR.CLAM Dataset 1 not found beside the repo")
def test_a_dataset_without_robot_ground_truth_reads_from_the_origin() -> None:
    assert mrclam_robots(DATASET1) == [1, 2, 3, 4, 5]
    rec = read_mrclam(DATASET1, 2)
    assert not rec.has_truth
    assert rec.initial_pose == Pose2.identity()
    assert rec.metadata["truth_span_ns"] is None
    assert rec.true_landmarks is not None
    assert len(rec.true_landmarks.ids) == 15
    first = rec.of_type(VelocitySample)[0]
    assert first.stamp_ns == rec.start_ns

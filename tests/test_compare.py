"""The comparison layer: metrics against hand-computed values, the runner's bookkeeping and
failure handling, and the result folder (evo on its TUM files, nulls without truth, atomicity)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core import sync
from evo.tools import file_interface

from twinslam.compare import report as report_module
from twinslam.compare.map_metrics import map_errors
from twinslam.compare.metrics import (
    Alignment,
    association_scores,
    chi2_band,
    consistency,
    mean_chi2_band,
    nis_series,
    trajectory_errors,
)
from twinslam.compare.parity import parity
from twinslam.compare.report import evaluate
from twinslam.compare.results import write_result_folder
from twinslam.compare.runner import run
from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import Association, KnownPolicy, LandmarkBelief
from twinslam.frontend.backend import Backend
from twinslam.frontend.dead_reckoning import OdometryOnly
from twinslam.frontend.errors import InputError
from twinslam.frontend.keyframes import KeyframeConfig, Keyframer, compose_steps
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.pipeline import FrontEnd
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, Twist2D, integrate_twist
from twinslam.frontend.types import (
    Decision,
    Estimate,
    LandmarkSample,
    ObservationOutcome,
    Observations,
    OdometryStep,
    Recording,
    TrajectoryPoint,
    TruthSample,
    UpdateReport,
    WheelSample,
)
from twinslam.graph.slam import GraphConfig, GraphSlam

NS = 1_000_000_000
REQUIRED = (
    "ate_rmse_m",
    "final_position_error_m",
    "final_heading_error_rad",
    "nees_mean",
    "runtime_s",
)


def line_truth(n: int = 101, dt_s: float = 0.1, speed: float = 1.0) -> list[TruthSample]:
    return [TruthSample(int(i * dt_s * NS), Pose2(speed * i * dt_s, 0.0, 0.0)) for i in range(n)]


def points(
    truth: list[TruthSample], fn: object, cov: np.ndarray | None = None
) -> list[TrajectoryPoint]:
    c = np.eye(3) * 0.01 if cov is None else cov
    return [TrajectoryPoint(s.stamp_ns, fn(s.pose), c) for s in truth]  # type: ignore[operator]


# --------------------------------------------------------------------------------------------
# trajectory metrics
# --------------------------------------------------------------------------------------------


def test_constant_offset_gives_its_length_and_alignment_removes_it() -> None:
    truth = line_truth()
    est = points(truth, lambda p: Pose2(p.x + 0.3, p.y + 0.4, p.theta))
    e = trajectory_errors(truth, est)
    assert e is not None
    assert e.ate_rmse_m == pytest.approx(0.5, abs=1e-12)
    assert e.final_position_error_m == pytest.approx(0.5, abs=1e-12)
    assert e.final_heading_error_rad == pytest.approx(0.0, abs=1e-12)
    assert e.rpe_m_per_m == pytest.approx(0.0, abs=1e-9)  # a constant offset does not drift
    assert e.path_length_m == pytest.approx(10.0)
    assert e.drift_fraction == pytest.approx(0.05)
    # NEES of e = (0.3, 0.4, 0) under 0.01 I: (0.09 + 0.16) / 0.01 = 25
    assert np.allclose(e.nees, 25.0)
    # SE(3) Umeyama needs a trajectory that is not a straight line (rank 2 of 3)
    arc = [
        TruthSample(s.stamp_ns, Pose2(math.cos(0.1 * s.pose.x), math.sin(0.1 * s.pose.x), 0.0))
        for s in truth
    ]
    moved = Pose2(0.3, -0.2, 0.4)
    arc_est = points(arc, lambda p: moved @ p)
    with pytest.raises(InputError, match="not possible"):
        trajectory_errors(truth, est, alignment=Alignment.SE3)
    for alignment, ref, est_a in ((Alignment.SE2, truth, est), (Alignment.SE3, arc, arc_est)):
        a = trajectory_errors(ref, est_a, alignment=alignment)
        assert a is not None
        assert a.ate_rmse_m == pytest.approx(0.0, abs=1e-9)
        assert a.alignment is alignment
        assert np.all(np.isnan(a.nees))  # the covariance is not that of an aligned estimate


def test_scale_error_gives_rpe_per_metre_and_per_second() -> None:
    truth = line_truth(speed=1.0)  # 1 m/s for 10 s
    est = points(truth, lambda p: Pose2(1.1 * p.x, 0.0, 0.0))
    e = trajectory_errors(truth, est)
    assert e is not None
    assert e.rpe_m_per_m == pytest.approx(0.1, rel=1e-9)
    assert e.rpe_m_per_s == pytest.approx(0.1, rel=1e-9)
    # ATE: errors 0.1 * x at x = 0, 0.1, ..., 10
    x = np.arange(101) * 0.1
    assert e.ate_rmse_m == pytest.approx(math.sqrt(np.mean((0.1 * x) ** 2)), rel=1e-12)
    assert e.final_position_error_m == pytest.approx(1.0, rel=1e-12)


def test_heading_error_is_wrapped() -> None:
    truth = [TruthSample(i * NS, Pose2(0.0, 0.0, math.pi - 0.01)) for i in range(3)]
    est = [
        TrajectoryPoint(s.stamp_ns, Pose2(0, 0, -math.pi + 0.01), np.eye(3) * 1e-4) for s in truth
    ]
    e = trajectory_errors(truth, est)
    assert e is not None
    assert e.final_heading_error_rad == pytest.approx(0.02, abs=1e-12)
    assert e.nees == pytest.approx(np.full(3, 0.02**2 / 1e-4))


def test_association_uses_only_stamps_within_the_tolerance() -> None:
    truth = line_truth(n=11, dt_s=1.0)  # stamps 0..10 s
    est = [TrajectoryPoint(int(t * NS), Pose2(t, 0.0, 0.0), np.eye(3)) for t in (0.0, 2.005, 4.5)]
    e = trajectory_errors(truth, est, max_time_diff_s=0.01)
    assert e is not None
    assert list(e.stamps_s) == [0.0, 2.0]  # 4.5 s is 0.5 s from any truth stamp
    assert e.error_xyt[1, 0] == pytest.approx(0.005)


def test_no_truth_gives_no_trajectory_errors() -> None:
    est = [TrajectoryPoint(i * NS, Pose2(i, 0, 0), np.eye(3)) for i in range(5)]
    assert trajectory_errors([], est) is None


# --------------------------------------------------------------------------------------------
# map, consistency, parity
# --------------------------------------------------------------------------------------------


def test_map_errors_hungarian_with_gate() -> None:
    true = TrueLandmarks(
        np.array([1, 2, 3]), np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), np.full(3, 0.1)
    )
    est = np.array([[0.05, 0.0], [0.98, 0.0], [1.03, 0.0], [5.0, 5.0]])
    m = map_errors(est, true, gate_m=0.3)
    assert (m.estimated, m.true, m.matched) == (4, 3, 2)
    assert (m.duplicates, m.spurious, m.missed) == (1, 1, 1)
    assert m.rmse_m == pytest.approx(math.sqrt((0.05**2 + 0.02**2) / 2))
    assert set(m.pairs) == {(0, 0), (1, 1)}
    none = map_errors(est, None)
    assert none.rmse_m is None
    assert none.true == 0


def test_chi2_bands_reference_values() -> None:
    lo, hi = chi2_band(2)
    assert lo == pytest.approx(0.05063561596857975)
    assert hi == pytest.approx(7.377758908227871)
    lo3, hi3 = chi2_band(3)
    assert (lo3, hi3) == pytest.approx((0.2157952826, 9.3484036045))
    mlo, mhi = mean_chi2_band(3, 100)
    assert mlo < 3.0 < mhi
    assert mhi - mlo < hi3 - lo3


def test_nis_from_reports_and_fraction_inside() -> None:
    outcomes = (
        ObservationOutcome(0, Decision.MATCHED, 7, np.array([1.0, 0.0]), np.diag([4.0, 1.0]), 0.25),
        ObservationOutcome(1, Decision.MATCHED, 8, np.array([0.0, 3.0]), np.eye(2), 9.0),
        ObservationOutcome(2, Decision.NEW, 9),
        ObservationOutcome(3, Decision.REJECTED, None),
    )
    nis = nis_series([UpdateReport(2 * NS, outcomes)])
    assert list(nis.nis) == pytest.approx([0.25, 9.0])
    assert list(nis.stamps_s) == [2.0, 2.0]
    c = consistency(np.array([1.0, 50.0, np.nan]), nis)
    assert c.nis_mean == pytest.approx(4.625)
    assert c.nis_inside == pytest.approx(0.5)  # 9.0 is above the 7.38 bound
    assert c.nees_mean == pytest.approx(25.5)  # NaN is left out
    assert c.nees_inside == pytest.approx(0.5)


def _estimate(pose: Pose2, cov: np.ndarray, ids: list[int], lms: list[list[float]]) -> Estimate:
    n = len(ids)
    return Estimate(
        0,
        pose,
        cov,
        np.array(ids, dtype=np.int64),
        np.array(lms, dtype=np.float64).reshape(n, 2),
        np.tile(np.eye(2) * 0.01, (n, 1, 1)),
    )


def test_parity_in_metres_and_sigmas() -> None:
    a = _estimate(Pose2(1.0, 2.0, 3.1), np.diag([0.01, 0.01, 0.04]), [1, 2], [[0, 0], [1, 1]])
    b = _estimate(Pose2(1.03, 2.04, -3.1), np.diag([0.04, 0.04, 0.04]), [1, 2], [[0.1, 0], [1, 1]])
    p = parity("ekf", a, "graph", b)
    assert p.final_position_diff_m == pytest.approx(0.05)
    dth = 2 * math.pi - 6.2  # -3.1 - 3.1 wrapped
    assert p.final_heading_diff_rad == pytest.approx(dth)
    assert p.final_pose_diff_sigma_a == pytest.approx(math.sqrt(0.0025 / 0.01 + dth**2 / 0.04))
    assert p.paired_by == "id"
    assert p.landmark_diff_rms_m == pytest.approx(math.sqrt(0.01 / 2))
    assert p.landmark_diff_rms_sigma_a == pytest.approx(math.sqrt((1.0 + 0.0) / 2))


# --------------------------------------------------------------------------------------------
# odometry-only estimator and step composition
# --------------------------------------------------------------------------------------------


def _step(t0: int, t1: int, delta: Pose2, cov: np.ndarray) -> OdometryStep:
    return OdometryStep(t1, t0, delta, cov, Pose2.identity())


def test_composed_steps_equal_sequential_prediction() -> None:
    rng = np.random.default_rng(4)
    steps = []
    for k in range(5):
        a = rng.normal(size=(3, 3)) * 0.01
        steps.append(
            _step(
                k * NS, (k + 1) * NS, Pose2(*rng.normal(size=3) * 0.3), a @ a.T + 1e-6 * np.eye(3)
            )
        )
    p0 = np.diag([0.01, 0.02, 0.003])
    seq = OdometryOnly(initial_pose=Pose2(1, 2, 0.5), initial_cov=p0)
    for s in steps:
        seq.predict(s)
    composed = steps[0]
    for s in steps[1:]:
        composed = compose_steps(composed, s)
    one = OdometryOnly(initial_pose=Pose2(1, 2, 0.5), initial_cov=p0)
    one.predict(composed)
    assert one.estimate().pose.as_array() == pytest.approx(
        seq.estimate().pose.as_array(), abs=1e-12
    )
    assert np.allclose(one.estimate().pose_cov, seq.estimate().pose_cov, atol=1e-15, rtol=1e-10)
    # a single step from zero uncertainty at heading 0: P = Q exactly
    q = steps[0].cov
    fresh = OdometryOnly(initial_pose=Pose2.identity(), initial_cov=np.zeros((3, 3)))
    fresh.predict(steps[0])
    assert np.array_equal(fresh.estimate().pose_cov, q)


def test_keyframer_thresholds() -> None:
    k = Keyframer(KeyframeConfig(enabled=True, max_distance_m=0.25, max_rotation_rad=10.0))
    step = _step(0, NS // 10, Pose2(0.1, 0.0, 0.0), np.eye(3) * 1e-4)
    outs = [k.add(_step(i * NS // 10, (i + 1) * NS // 10, step.delta, step.cov)) for i in range(3)]
    assert outs[0] is None
    assert outs[1] is None
    assert outs[2] is not None
    assert outs[2].delta.x == pytest.approx(0.3)
    assert outs[2].prev_stamp_ns == 0
    assert outs[2].stamp_ns == 3 * NS // 10
    assert k.flush() is None


# --------------------------------------------------------------------------------------------
# the runner on a synthetic recording
# --------------------------------------------------------------------------------------------


def synthetic_recording(
    duration_s: float = 6.0, *, truth: bool = True, v: float = 0.2, w: float = 0.3
) -> Recording:
    """Constant twist, noise-free encoders at 50 Hz, truth at 50 Hz, two landmarks seen at 5 Hz."""
    robot = RobotDescription()
    r, d = robot.wheel_radius_m, robot.track_width_m
    rate_l, rate_r = (v - w * d / 2) / r, (v + w * d / 2) / r
    start = Pose2(0.5, -0.2, 0.3)
    samples: list[object] = []
    lms = np.array([[1.5, 0.5], [0.0, 1.0]])
    for i in range(int(duration_s * 50) + 1):
        t = i / 50
        stamp = round(t * NS)
        samples.append(WheelSample(stamp, rate_l * t, rate_r * t))
        pose = start @ integrate_twist(Twist2D(w * t, v * t))
        if truth:
            samples.append(TruthSample(stamp, pose))
        if i % 10 == 0:
            rel = pose.inverse().apply(lms)
            samples.append(
                LandmarkSample(
                    stamp,
                    np.array([0, 1]),
                    np.hypot(rel[:, 0], rel[:, 1]),
                    np.arctan2(rel[:, 1], rel[:, 0]),
                )
            )
    true_lms = TrueLandmarks(np.array([0, 1]), lms, np.full(2, 0.05)) if truth else None
    return Recording(
        "synthetic",
        robot,
        tuple(samples),  # type: ignore[arg-type]
        initial_pose=start,
        true_landmarks=true_lms,
        metadata={"wheel_noise": {"slip_fraction_std": 0.02}},
    )


class Failing(OdometryOnly):
    """Dead reckoning that raises on its ``fail_at``-th prediction."""

    def __init__(self, name: str, fail_at: int) -> None:
        super().__init__(initial_pose=Pose2.identity(), initial_cov=np.eye(3) * 1e-6)
        self.name = name
        self._left = fail_at

    def predict(self, step: OdometryStep) -> None:
        self._left -= 1
        if self._left == 0:
            raise RuntimeError("indeterminant linear system")
        super().predict(step)


def _odometry(rec: Recording) -> OdometryOnly:
    return OdometryOnly(initial_pose=rec.initial_pose, initial_cov=np.eye(3) * 1e-6)


def test_noise_free_dead_reckoning_follows_the_truth() -> None:
    rec = synthetic_recording()
    result = run(rec, FrontEnd(rec, sensor="fake"), [_odometry(rec)], progress=False)
    assert result.steps == 300
    assert result.updates == 31
    assert result.observations == 62
    e = evaluate(result).estimators["odometry"]
    assert e.trajectory is not None
    assert e.trajectory.ate_rmse_m is not None
    assert e.trajectory.ate_rmse_m < 1e-9
    assert len(e.trajectory.stamps_s) == 301


def test_a_failing_backend_is_dropped_and_reported(tmp_path: Path) -> None:
    rec = synthetic_recording()
    backends = [_odometry(rec), Failing("ekf", fail_at=40)]
    result = run(rec, FrontEnd(rec, sensor="fake"), backends, progress=False)
    assert set(result.failures) == {"ekf"}
    assert "RuntimeError: indeterminant linear system" in result.failures["ekf"]
    assert result.estimators["ekf"].error_stamp_ns == 40 * NS // 50
    assert len(result.estimators["odometry"].trajectory) == 301
    folder = write_result_folder(evaluate(result), tmp_path / "out", config_yaml="x: 1\n")
    m = json.loads(folder.metrics.read_text())
    assert m["estimators"]["ekf"]["error"].startswith("RuntimeError")
    assert m["estimators"]["ekf"]["ate_rmse_m"] is None
    assert m["estimators"]["odometry"]["ate_rmse_m"] < 1e-9
    # the online estimate, kept once per second of data (updates every 0.2 s over 6 s)
    assert m["estimators"]["odometry"]["online_poses"] == 7
    assert m["estimators"]["odometry"]["online_ate_rmse_m"] < 1e-9
    assert m["failures"] == {"ekf": result.failures["ekf"]}
    assert "indeterminant linear system" in folder.report.read_text()


def test_metrics_json_has_every_key_and_evo_on_the_tum_files_agrees(tmp_path: Path) -> None:
    rec = synthetic_recording()
    # dead reckoning with a 5 % wheel-radius error: a drifting estimate
    wrong = RobotDescription(wheel_radius_m=RobotDescription().wheel_radius_m * 1.05)
    rec = Recording(
        rec.name, wrong, rec.samples, rec.initial_pose, rec.true_landmarks, rec.metadata
    )
    result = run(rec, FrontEnd(rec, sensor="fake"), [_odometry(rec)], progress=False)
    folder = write_result_folder(evaluate(result), tmp_path / "out", config_yaml="x: 1\n")
    m = json.loads(folder.metrics.read_text())
    for name in ("odometry", "ekf", "graph", "graph_batch"):
        e = m["estimators"][name]
        for key in REQUIRED:
            assert key in e
        for key in ("estimated", "true", "rmse_m"):
            assert key in e["landmarks"]
    for key in ("final_position_diff_m", "final_heading_diff_rad", "landmark_diff_rms_m"):
        assert key in m["parity"]
    assert m["estimators"]["graph"]["ate_rmse_m"] is None  # not run: null, not 0
    ate = m["estimators"]["odometry"]["ate_rmse_m"]
    assert ate > 0.01
    ref = file_interface.read_tum_trajectory_file(folder.trajectories["ground_truth"])
    est = file_interface.read_tum_trajectory_file(folder.trajectories["odometry"])
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert ape.get_statistic(evo_metrics.StatisticsType.rmse) == pytest.approx(ate, rel=1e-9)
    assert (folder.path / "report.html").is_file()
    for fig in ("trajectories", "map", "errors", "consistency", "drift"):
        assert (folder.path / f"{fig}.png").stat().st_size > 1000


def test_without_ground_truth_error_metrics_are_null(tmp_path: Path) -> None:
    rec = synthetic_recording(truth=False)
    result = run(rec, FrontEnd(rec, sensor="fake"), [_odometry(rec)], progress=False)
    folder = write_result_folder(evaluate(result), tmp_path / "out", config_yaml="x: 1\n")
    m = json.loads(folder.metrics.read_text())
    e = m["estimators"]["odometry"]
    assert m["has_ground_truth"] is False
    for key in ("ate_rmse_m", "final_position_error_m", "final_heading_error_rad", "nees_mean"):
        assert e[key] is None
    assert e["landmarks"]["true"] is None
    assert e["landmarks"]["rmse_m"] is None
    assert e["runtime_s"] > 0
    assert "ground_truth" not in folder.trajectories
    assert "no ground truth" in folder.report.read_text()


def test_result_folder_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rec = synthetic_recording(duration_s=2.0)
    evaluation = evaluate(run(rec, FrontEnd(rec, sensor="fake"), [_odometry(rec)], progress=False))
    out = tmp_path / "out"
    first = write_result_folder(evaluation, out, config_yaml="seed: 1\n")
    before = first.metrics.read_text()

    def broken(*args: object, **kwargs: object) -> list[str]:
        raise OSError("disk full")

    monkeypatch.setattr("twinslam.compare.results.write_figures", broken)
    with pytest.raises(OSError, match="disk full"):
        write_result_folder(evaluation, out, config_yaml="seed: 2\n")
    assert first.metrics.read_text() == before  # the old result is untouched
    assert (out / "config.yaml").read_text() == "seed: 1\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no partial folder left
    with pytest.raises(OSError, match="disk full"):
        write_result_folder(evaluation, tmp_path / "new", config_yaml="")
    assert not (tmp_path / "new").exists()
    # a folder that is not a result folder is never replaced
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    monkeypatch.setattr("twinslam.compare.results.write_figures", report_module.write_figures)
    with pytest.raises(InputError, match="refusing to replace"):
        write_result_folder(evaluation, other, config_yaml="")
    assert (other / "notes.txt").read_text() == "mine"


def test_an_interrupted_pass_still_reports_what_it_estimated(tmp_path: Path) -> None:
    rec = synthetic_recording()
    calls = {"n": 0}

    def stop_after_half() -> bool:
        calls["n"] += 1
        return calls["n"] > len(rec.samples) // 2

    result = run(
        rec,
        FrontEnd(rec, sensor="fake"),
        [_odometry(rec)],
        progress=False,
        should_stop=stop_after_half,
    )
    assert result.interrupted
    assert any("interrupted" in n for n in result.notes)
    n = len(result.estimators["odometry"].trajectory)
    assert 100 < n < 200  # about half of the 301 poses
    folder = write_result_folder(evaluate(result), tmp_path / "out", config_yaml="")
    m = json.loads(folder.metrics.read_text())
    assert m["interrupted"] is True
    assert m["estimators"]["odometry"]["ate_rmse_m"] < 1e-9


class _RejectAll:
    name = "reject"

    def associate(self, obs: Observations, belief: LandmarkBelief) -> list[Association]:
        return [Association(i, Decision.REJECTED, None) for i in range(len(obs))]


def test_shared_association_hands_the_ekf_decisions_to_the_graph() -> None:
    rec = synthetic_recording(duration_s=4.0)
    p0 = np.eye(3) * 1e-6

    def backends() -> list[Backend]:
        return [
            EkfSlam(
                EkfConfig(), initial_pose=rec.initial_pose, initial_cov=p0, policy=KnownPolicy()
            ),
            GraphSlam(
                GraphConfig(), initial_pose=rec.initial_pose, initial_cov=p0, policy=_RejectAll()
            ),
        ]

    own = run(rec, FrontEnd(rec, sensor="fake"), backends(), progress=False, batch=False)
    assert all(
        o.decision is Decision.REJECTED for r in own.estimators["graph"].reports for o in r.outcomes
    )
    shared = run(
        rec,
        FrontEnd(rec, sensor="fake"),
        backends(),
        progress=False,
        batch=False,
        association_from={"graph": "ekf"},
    )
    assert shared.shared_association
    ekf, graph = shared.estimators["ekf"], shared.estimators["graph"]
    assert len(ekf.reports) == len(graph.reports) == 21
    for a, b in zip(ekf.reports, graph.reports, strict=True):
        assert [(o.decision, o.landmark_id) for o in a.outcomes] == [
            (o.decision, o.landmark_id) for o in b.outcomes
        ]
    assert graph.final is not None
    assert sorted(graph.final.landmark_ids.tolist()) == [0, 1]


def test_association_scores_count_the_minority_of_a_landmark_as_wrong() -> None:
    """Landmark 0 collects true 6 three times and true 7 once; landmark 1 true 7 twice;
    landmark 2 true 6 once (so true 6 is mapped twice): 6 of 7 right, one true landmark split."""
    pairs = [(6, 0), (6, 0), (7, 0), (6, 0), (7, 1), (7, 1), (6, 2)]
    scores = association_scores(pairs)
    assert scores is not None
    assert scores.owners == {0: 6, 1: 7, 2: 6}
    assert (scores.scored, scores.right, scores.split) == (7, 6, 1)
    assert scores.right_fraction == pytest.approx(6 / 7)
    assert association_scores([]) is None
    # a tie goes to the smaller true id, whatever the order of arrival
    assert association_scores([(9, 4), (8, 4)]).owners == {4: 8}  # type: ignore[union-attr]


@pytest.mark.parametrize("policy", ["known", "mahalanobis"])
def test_the_pass_scores_every_assignment_against_the_true_ids(policy: str) -> None:
    """The fake sensor carries the true ids; with an unknown-association policy they are not
    used to decide, only to score.  Two landmarks far apart: every assignment is right."""
    from twinslam.frontend.association import AssociationConfig, make_policy

    rec = synthetic_recording(duration_s=4.0)
    p0 = np.eye(3) * 1e-6

    def policy_object() -> object:
        return make_policy(AssociationConfig(policy=policy))  # type: ignore[arg-type]

    backends: list[Backend] = [
        EkfSlam(EkfConfig(), initial_pose=rec.initial_pose, initial_cov=p0, policy=policy_object()),  # type: ignore[arg-type]
        GraphSlam(
            GraphConfig(), initial_pose=rec.initial_pose, initial_cov=p0, policy=policy_object()  # type: ignore[arg-type]
        ),
    ]
    result = run(rec, FrontEnd(rec, sensor="fake"), backends, progress=False)
    ev = evaluate(result)
    for name in ("ekf", "graph", "graph_batch"):
        assert len(result.estimators[name].associations) == 2 * 21, name
        scores = ev.estimators[name].association
        assert scores is not None
        assert scores.right_fraction == 1.0
        assert scores.split == 0
        assert sorted(scores.owners.values()) == [0, 1]
        e = ev.metrics()["estimators"][name]
        assert e["association"]["right_fraction"] == 1.0
        assert e["nees_median"] is not None
    # the graph's smoother keeps the graph's own assignments
    assert result.estimators["graph_batch"].associations == result.estimators["graph"].associations
    # a count of mixture updates is reported only by a back end that has them turned on (the
    # EKF's default rejects; the graph has no such update)
    assert "mixture_updates" not in ev.metrics()["estimators"]["ekf"]
    assert "mixture_updates" not in ev.metrics()["estimators"]["graph"]


def test_composed_step_covariance_is_the_jacobian_sandwich() -> None:
    """The scalar write-out of :func:`compose_steps` equals ``F A F^T + G B G^T``."""
    from twinslam.frontend.keyframes import compose_jacobians, compose_steps

    rng = np.random.default_rng(4)
    for _ in range(20):
        ma, mb = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        cov_a, cov_b = ma @ ma.T * 1e-3, mb @ mb.T * 1e-3
        da = Pose2(*rng.normal(size=3))
        db = Pose2(*rng.normal(size=3))
        a = OdometryStep(10, 0, da, cov_a, da)
        b = OdometryStep(20, 10, db, cov_b, da @ db)
        f, g = compose_jacobians(da.theta, db)
        out = compose_steps(a, b)
        np.testing.assert_allclose(out.cov, f @ cov_a @ f.T + g @ cov_b @ g.T, atol=1e-15)
        assert out.delta == da @ db
        assert (out.prev_stamp_ns, out.stamp_ns) == (0, 20)

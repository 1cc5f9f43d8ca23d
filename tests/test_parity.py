"""Parity of the EKF and the GTSAM graph where theory says they must agree (DESIGN.md,
"Parity, precisely", items 1 and 2), and the default-noise accuracy check of the graph."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import gtsam
import numpy as np
import pytest

from twinslam.compare.study import run_study, study_from_mapping
from twinslam.compare.study.table import read_table
from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import (
    KnownPolicy,
)
from twinslam.frontend.backend import Backend
from twinslam.frontend.measurements import observations_from_landmarks
from twinslam.frontend.noise import RangeBearingNoise, WheelNoise
from twinslam.frontend.odometry import WheelOdometry
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import (
    FloatArray,
    LandmarkSample,
    Observations,
    OdometryStep,
    Recording,
    WheelSample,
)
from twinslam.graph.noise import from_gtsam, joint_frame_matrix, to_gtsam
from twinslam.graph.slam import GraphConfig, GraphSlam
from twinslam.sim.run import simulate
from twinslam.sim.scenario import SimNoise

P0 = np.array([[2e-4, 3e-5, 1e-5], [3e-5, 1e-4, -2e-5], [1e-5, -2e-5, 3e-4]])
RB_COV = np.diag([0.03**2, 0.02**2])  # (range, bearing)


# ------------------------------------------------------------------------------------------
# item 1: one step, one Gauss-Newton iteration
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OneStep:
    ekf_pose: Pose2
    ekf_landmark: FloatArray
    ekf_cov: FloatArray  # 5x5 world frame [x, y, theta, lx, ly]
    gn_pose: Pose2
    gn_landmark: FloatArray
    gn_cov: FloatArray  # 5x5 mapped to the world frame


def one_step(offset: FloatArray) -> OneStep:
    """EKF predict+update vs one GN iteration of the graph the back end built, same point.

    Both start from pose prior ``P0`` and one landmark initialised from a first observation at
    ``X(0)``; then one odometry step and a second observation whose innovation is ``offset``
    (range, bearing) away from the EKF's prediction.
    """
    pose0 = Pose2(0.3, -0.2, 0.6)
    landmark = np.array([1.8, 0.9])
    delta = Pose2(0.25, 0.03, 0.35)
    q = np.array([[4e-4, 2e-5, 1e-5], [2e-5, 1e-4, 3e-5], [1e-5, 3e-5, 6e-4]])

    def measure(pose: Pose2, stamp_ns: int, shift: FloatArray) -> Observations:
        d = pose.inverse().apply(landmark)
        z = np.array([math.hypot(d[0], d[1]), math.atan2(d[1], d[0])]) + shift
        return Observations(stamp_ns, z[:1], z[1:], RB_COV[None], np.array([5]))

    ekf = EkfSlam(
        EkfConfig(jacobians="current"), initial_pose=pose0, initial_cov=P0, policy=KnownPolicy()
    )
    config = GraphConfig(keyframe_distance_m=10.0, keyframe_angle_rad=10.0)
    graph = GraphSlam(config, initial_pose=pose0, initial_cov=P0, policy=KnownPolicy())
    first = measure(pose0, 0, np.array([0.01, -0.005]))  # the landmark seeds slightly off
    for backend in (ekf, graph):
        backend.update(first)
    step = OdometryStep(100_000_000, 0, delta, q, pose0 @ delta)
    for backend in (ekf, graph):
        backend.predict(step)
    # the linearisation point: the EKF's state before its update
    pred = ekf.estimate()
    pred_pose, pred_landmark = pred.pose, pred.landmark(5).copy()
    # the second observation: the EKF's predicted measurement plus the offset
    d = pred_pose.inverse().apply(pred_landmark)
    z_hat = np.array([math.hypot(d[0], d[1]), math.atan2(d[1], d[0])])
    second = Observations(
        100_000_000, (z_hat + offset)[:1], (z_hat + offset)[1:], RB_COV[None], np.array([5])
    )
    for backend in (ekf, graph):
        backend.update(second)
    post = ekf.estimate()
    idx = 3 + 2 * int(np.flatnonzero(ekf.landmark_ids == 5)[0])
    p = ekf.covariance
    sel = [0, 1, 2, idx, idx + 1]
    ekf_cov = p[np.ix_(sel, sel)]

    # one Gauss-Newton iteration of the graph the back end built, at the EKF's point
    fg = graph.factor_graph()
    x0, x1, lk = graph.pose_key(0), graph.pose_key(1), graph.landmark_key(5)
    lin_point = gtsam.Values()
    lin_point.insert(x0, to_gtsam(pose0))
    lin_point.insert(x1, to_gtsam(pred_pose))
    lin_point.insert(lk, pred_landmark)
    linear = fg.linearize(lin_point)
    step_vec = linear.optimize()
    gn = lin_point.retract(step_vec)
    marginals = gtsam.Marginals(linear, lin_point)
    body = np.asarray(marginals.jointMarginalCovariance([x1, lk]).fullMatrix())
    t = joint_frame_matrix(pred_pose, 1)
    return OneStep(
        post.pose,
        post.landmark(5).copy(),
        ekf_cov,
        from_gtsam(gn.atPose2(x1)),
        np.asarray(gn.atPoint2(lk)),
        t @ body @ t.T,
    )


def mean_difference(r: OneStep) -> float:
    dp = np.array(
        [
            r.gn_pose.x - r.ekf_pose.x,
            r.gn_pose.y - r.ekf_pose.y,
            wrap_angle(r.gn_pose.theta - r.ekf_pose.theta),
        ]
    )
    return float(np.linalg.norm(np.concatenate([dp, r.gn_landmark - r.ekf_landmark])))


def test_one_step_covariance_equals_the_ekf_to_numerical_precision() -> None:
    r = one_step(np.array([0.05, 0.03]))
    scale = np.max(np.abs(r.ekf_cov))
    assert np.max(np.abs(r.gn_cov - r.ekf_cov)) < 1e-10 * scale


def test_one_step_mean_difference_shrinks_quadratically() -> None:
    direction = np.array([0.06, 0.04])
    scales = [1.0, 0.1, 0.01]
    diffs = [mean_difference(one_step(s * direction)) for s in scales]
    assert diffs[0] > 1e-7  # the two are different estimators away from the linear regime
    for big, small in itertools.pairwise(diffs):
        ratio = big / small
        assert 70.0 < ratio < 130.0, diffs  # innovation / 10 -> difference / 100


# ------------------------------------------------------------------------------------------
# item 2: a low-noise run with known association
# ------------------------------------------------------------------------------------------


def run(recording: Recording, backends: Sequence[Backend]) -> WheelOdometry:
    """Stream ``recording`` through the front end (wheel odometry, fake landmark sensor) into
    every back end, in time order; returns the odometry (its pose is dead reckoning)."""
    odometry = WheelOdometry(
        recording.robot, WheelNoise(**recording.metadata["wheel_noise"]), recording.initial_pose
    )
    landmark_noise = RangeBearingNoise(**recording.metadata["landmark_noise"])
    for sample in recording.samples:
        if isinstance(sample, WheelSample):
            step = odometry.step(sample)
            if step is not None:
                for b in backends:
                    b.predict(step)
        elif isinstance(sample, LandmarkSample):
            obs = observations_from_landmarks(sample, landmark_noise)
            for b in backends:
                b.update(obs)
    return odometry


def make_backends(recording: Recording, initial_cov: FloatArray) -> tuple[EkfSlam, GraphSlam]:
    ekf = EkfSlam(
        EkfConfig(jacobians="current"),  # the textbook EKF: parity is its claim
        initial_pose=recording.initial_pose,
        initial_cov=initial_cov,
        policy=KnownPolicy(),
    )
    graph = GraphSlam(
        GraphConfig(),
        initial_pose=recording.initial_pose,
        initial_cov=initial_cov,
        policy=KnownPolicy(),
    )
    return ekf, graph


LOW_NOISE = SimNoise(
    wheel_rate_std_rad_s=0.02,
    slip=WheelNoise(slip_fraction_std=0.002),
    encoder_quantisation=False,
    lidar_range_std_m=0.0,
    lidar_quantisation=False,
    landmark=RangeBearingNoise(range_std_m=0.002, bearing_std_rad=0.002),
)


def test_low_noise_run_ekf_and_isam2_agree() -> None:
    recording = simulate("basic", seed=3, noise=LOW_NOISE)
    ekf, graph = make_backends(recording, np.diag([1e-6, 1e-6, 1e-6]))
    run(recording, (ekf, graph))
    e, g = ekf.estimate(), graph.estimate()
    ekf_std = math.sqrt(float(np.trace(e.pose_cov[:2, :2])))
    assert e.pose.distance_to(g.pose) < max(0.1 * ekf_std, 1e-3)
    assert abs(wrap_angle(e.pose.theta - g.pose.theta)) < max(0.1 * math.sqrt(e.pose_cov[2, 2]),
                                                              1e-3)
    order = np.argsort(e.landmark_ids)
    assert np.array_equal(e.landmark_ids[order], np.sort(g.landmark_ids))
    g_order = np.argsort(g.landmark_ids)
    diff = e.landmarks[order] - g.landmarks[g_order]
    assert math.sqrt(float(np.mean(np.sum(diff**2, axis=1)))) < 1e-3
    ratio_pose = np.sqrt(np.diag(g.pose_cov) / np.diag(e.pose_cov))
    np.testing.assert_allclose(ratio_pose, 1.0, atol=0.1)
    ratio_lm = np.sqrt(
        np.diagonal(g.landmark_covs[g_order], axis1=1, axis2=2)
        / np.diagonal(e.landmark_covs[order], axis1=1, axis2=2)
    )
    np.testing.assert_allclose(ratio_lm, 1.0, atol=0.1)


# ------------------------------------------------------------------------------------------
# default noise: the smoother is no worse than the filter
# ------------------------------------------------------------------------------------------


def accuracy(world: str, seeds: tuple[int, ...], out: Path) -> dict[str, tuple[float, float]]:
    """Mean over ``seeds`` of (final position error, APE RMSE) of ekf, graph (iSAM2) and graph
    batch: a study on a 2-worker LocalCluster (fake sensor, known ids, start known to 1 mm)."""
    study = study_from_mapping(
        {
            "base": {
                "source": {"world": world},
                "sensor": "fake",
                "association": {"policy": "known"},
                "backends": ["ekf", "graph"],
                "batch": True,
                "initial_std": [1e-3, 1e-3, 1e-3],
            },
            "seeds": list(seeds),
        }
    )
    result = run_study(study, out, workers=2, progress=False, report=False)
    assert (result.finished, result.failed) == (len(seeds), 0)
    rows = read_table(result.table)

    def mean(name: str, column: str) -> float:
        values = [float(r[column]) for r in rows if r["estimator"] == name]
        assert len(values) == len(seeds)
        return float(np.mean(values))

    return {
        name: (mean(name, "final_position_error_m"), mean(name, "ate_rmse_m"))
        for name in ("ekf", "graph", "graph_batch")
    }


@pytest.mark.parametrize(
    ("world", "seeds"),
    [("basic", (1,)), pytest.param("landmark_field", (1, 2, 3), marks=pytest.mark.slow)],
)
def test_default_noise_graph_no_worse_than_ekf(
    world: str, seeds: tuple[int, ...], tmp_path: Path
) -> None:
    """Mean over ``seeds`` of the final position error and the trajectory RMSE."""
    means = accuracy(world, seeds, tmp_path / "study")
    for name in ("graph", "graph_batch"):
        assert means[name][0] <= 1.25 * means["ekf"][0] + 2e-3, means
        assert means[name][1] <= 1.1 * means["ekf"][1] + 1e-3, means

"""The odometry calibration variable of the graph (graph/odometry_calibration.py)."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X

from tests.test_graph import KnownIds
from twinslam.frontend.config import build, to_dict
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.odometry_calibration import OdometryCalibrationConfig
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import Observations, OdometryStep
from twinslam.graph.odometry_calibration import (
    CALIBRATION_KEY,
    calibrated_between_error,
    calibrated_between_factor,
)
from twinslam.graph.slam import GraphConfig, GraphSlam

RNG_SEED = 22
CALIBRATION = OdometryCalibrationConfig(scale_std=0.05, turn_rate_bias_std=0.02)
DELTA = np.array([0.3, -0.04, 0.2])
DT_S = 0.5
X_I, X_J = gtsam.Pose2(0.4, -0.2, 0.7), gtsam.Pose2(0.62, 0.05, 0.95)


def _error(x_i: gtsam.Pose2, x_j: gtsam.Pose2, c: np.ndarray) -> np.ndarray:
    return np.asarray(calibrated_between_error(x_i, x_j, c, DELTA, DT_S)[0])


@pytest.mark.parametrize("c", [(0.0, 0.0), (0.04, 0.01), (-0.03, -0.05)])
def test_jacobians_match_finite_differences(c: tuple[float, float]) -> None:
    cal = np.array(c)
    _, h_i, h_j, h_c = calibrated_between_error(X_I, X_J, cal, DELTA, DT_S)
    eps = 1e-6
    num_i = np.column_stack([
        (_error(X_I.retract(eps * d), X_J, cal) - _error(X_I.retract(-eps * d), X_J, cal))
        / (2 * eps)
        for d in np.eye(3)
    ])
    num_j = np.column_stack([
        (_error(X_I, X_J.retract(eps * d), cal) - _error(X_I, X_J.retract(-eps * d), cal))
        / (2 * eps)
        for d in np.eye(3)
    ])
    num_c = np.column_stack([
        (_error(X_I, X_J, cal + eps * d) - _error(X_I, X_J, cal - eps * d)) / (2 * eps)
        for d in np.eye(2)
    ])
    np.testing.assert_allclose(h_i, num_i, atol=1e-8)
    np.testing.assert_allclose(h_j, num_j, atol=1e-8)
    np.testing.assert_allclose(h_c, num_c, atol=1e-8)


def test_at_zero_calibration_the_factor_is_gtsams_between_factor() -> None:
    noise = gtsam.noiseModel.Gaussian.Covariance(np.diag([4e-4, 1e-4, 9e-4]))
    delta = Pose2(*DELTA)
    plain = gtsam.BetweenFactorPose2(X(0), X(1), gtsam.Pose2(*DELTA), noise)
    ours = calibrated_between_factor(X(0), X(1), delta, DT_S, noise)
    values = gtsam.Values()
    values.insert(X(0), X_I)
    values.insert(X(1), X_J)
    values.insert(CALIBRATION_KEY, np.zeros(2))
    np.testing.assert_allclose(ours.unwhitenedError(values), plain.unwhitenedError(values),
                               atol=1e-14)
    a_ours, b_ours = ours.linearize(values).jacobian()
    a_plain, b_plain = plain.linearize(values).jacobian()
    np.testing.assert_allclose(a_ours[:, :6], a_plain, atol=1e-12)
    np.testing.assert_allclose(b_ours, b_plain, atol=1e-12)
    # and the calibration moves the error as the model says: a longer step, a smaller turn
    values.update(CALIBRATION_KEY, np.array([0.1, 0.0]))
    longer = np.asarray(ours.unwhitenedError(values))
    values.update(CALIBRATION_KEY, np.zeros(2))
    assert not np.allclose(longer, plain.unwhitenedError(values))


def test_config_is_validated_and_round_trips() -> None:
    config = build(
        GraphConfig,
        {"odometry_calibration": {"scale_std": 0.05, "turn_rate_bias_std": 0.02}},
        "graph",
    )
    assert config.odometry_calibration == CALIBRATION
    assert build(GraphConfig, to_dict(config)) == config
    assert not GraphConfig().odometry_calibration.enabled
    with pytest.raises(ConfigError, match="both 0"):
        build(GraphConfig, {"odometry_calibration": {"scale_std": 0.05}}, "graph")
    with pytest.raises(ConfigError, match="turn_rate_bias_std"):
        build(
            GraphConfig,
            {"odometry_calibration": {"scale_std": 0.05, "turn_rate_bias_std": -0.1}},
            "graph",
        )


# ---------------------------------------------------------------------------------------------
# a synthetic run: odometry that reads 4 % short and turns 0.01 rad/s too much
# ---------------------------------------------------------------------------------------------

TRUE_SCALE, TRUE_BIAS = 0.04, 0.01
STEP_S = 0.1
STEP_COV = np.diag([0.002**2, 0.001**2, 0.002**2])
RB_COV = np.diag([0.03**2, 0.01**2])
FIELD = {i: (4.0 * math.cos(0.7 * i), 2.5 * math.sin(1.3 * i) + 0.3 * i - 1.5) for i in range(10)}


def _run(
    calibration: OdometryCalibrationConfig, n_steps: int = 500, online: bool = True
) -> tuple[GraphSlam, dict[int, Pose2]]:
    """A loop of ~3.2 m radius through ``FIELD``; odometry generated with ``TRUE_SCALE`` and
    ``TRUE_BIAS`` plus the noise of ``STEP_COV``; the landmarks within 4 m seen every 5 steps
    with their ids and ``RB_COV`` noise."""
    rng = np.random.default_rng(RNG_SEED)
    slam = GraphSlam(
        GraphConfig(odometry_calibration=calibration, odometry_calibration_online=online),
        initial_pose=Pose2(0.0, -3.0, 0.0),
        initial_cov=np.eye(3) * 1e-8,
        policy=KnownIds(),
    )
    pose, odom, truth = Pose2(0.0, -3.0, 0.0), Pose2.identity(), {}
    dt_ns = int(STEP_S * 1e9)
    chol = np.linalg.cholesky(STEP_COV)
    for k in range(n_steps):
        true = Pose2(0.05, 0.0, 0.05 / 3.2)
        noise = chol @ rng.standard_normal(3)
        measured = Pose2(
            true.x / (1.0 + TRUE_SCALE) + noise[0],
            noise[1],
            true.theta + TRUE_BIAS * STEP_S + noise[2],
        )
        pose, odom = pose @ true, odom @ measured
        slam.predict(OdometryStep((k + 1) * dt_ns, k * dt_ns, measured, STEP_COV, odom))
        if (k + 1) % 5 == 0:
            truth[(k + 1) * dt_ns] = pose
            ids = sorted(i for i, p in FIELD.items() if math.dist(p, (pose.x, pose.y)) < 4.0)
            local = pose.inverse().apply(np.array([FIELD[i] for i in ids]))
            rb = rng.multivariate_normal(np.zeros(2), RB_COV, size=len(ids))
            slam.update(Observations(
                (k + 1) * dt_ns,
                np.hypot(local[:, 0], local[:, 1]) + rb[:, 0],
                np.arctan2(local[:, 1], local[:, 0]) + rb[:, 1],
                np.repeat(RB_COV[None], len(ids), axis=0),
                np.array(ids, dtype=np.int64),
            ))
    return slam, truth


def _position_rmse(slam: GraphSlam, truth: dict[int, Pose2]) -> float:
    """Over the keyframes at the observation times (the others have no truth kept)."""
    est = {p.stamp_ns: p.pose for p in slam.trajectory() if p.stamp_ns in truth}
    assert len(est) == len(truth)
    squares = [(p.x - truth[t].x) ** 2 + (p.y - truth[t].y) ** 2 for t, p in est.items()]
    return math.sqrt(float(np.mean(squares)))


def test_biased_odometry_recovers_scale_and_bias_and_beats_the_measured_odometry() -> None:
    on, truth = _run(CALIBRATION)
    off, _ = _run(OdometryCalibrationConfig())
    d = on.diagnostics()
    k, b = d["odometry_scale"], d["turn_rate_bias_rad_s"]
    k_std, b_std = d["odometry_scale_std"], d["turn_rate_bias_std_rad_s"]
    assert abs(k - TRUE_SCALE) < 3 * k_std
    assert abs(b - TRUE_BIAS) < 3 * b_std
    assert k_std < 0.01
    assert b_std < 0.003
    assert d["prior_scale_std"] == 0.05
    assert d["prior_turn_rate_bias_std_rad_s"] == 0.02
    rmse_on, rmse_off = _position_rmse(on, truth), _position_rmse(off, truth)
    assert rmse_on < 0.7 * rmse_off, (rmse_on, rmse_off)
    # the batch smoother carries it too, and agrees with iSAM2
    batch = on.batch().diagnostics
    assert abs(batch["odometry_scale"] - k) < k_std
    assert abs(batch["turn_rate_bias_rad_s"] - b) < b_std
    # off: no calibration variable, only GTSAM's own factors, nothing reported
    assert "odometry_scale" not in off.diagnostics()
    assert "odometry_scale" not in off.batch().diagnostics
    assert not off.seed_values().exists(CALIBRATION_KEY)
    graph = off.factor_graph()
    kinds = {type(graph.at(i)).__name__ for i in range(graph.size())}
    assert kinds == {"PriorFactorPose2", "BetweenFactorPose2", "BearingRangeFactor2D"}


def test_the_calibration_in_the_batch_smoother_only() -> None:
    """``odometry_calibration_online: false``: iSAM2 has the measured factors and reports
    nothing; the batch smoother estimates ``(k, b)`` as the online graph's smoother does."""
    only, _ = _run(CALIBRATION, online=False)
    assert "odometry_scale" not in only.diagnostics()
    assert not only.seed_values().exists(CALIBRATION_KEY)
    d = only.batch().diagnostics
    assert abs(d["odometry_scale"] - TRUE_SCALE) < 3 * d["odometry_scale_std"]
    assert abs(d["turn_rate_bias_rad_s"] - TRUE_BIAS) < 3 * d["turn_rate_bias_std_rad_s"]
    assert d["odometry_scale_std"] < 0.01
    assert d["turn_rate_bias_std_rad_s"] < 0.003
    with pytest.raises(ConfigError, match="odometry_calibration_online"):
        GraphConfig(odometry_calibration_online="no")  # type: ignore[arg-type]

"""The EKF's odometry calibration states (ekf/robot_block.py): the augmented prediction against
finite differences and the dense filter, a synthetic run with a known scale error and turn-rate
bias, a simulated run whose floor loses a fixed share of both wheels' motion, the configuration
and the unchanged filter when the calibration is off."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from twinslam.compare.config import config_from_mapping
from twinslam.compare.runner import run_config
from twinslam.ekf import models
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.dense import dense_add_landmark, dense_update
from twinslam.ekf.linearisation import CurrentEstimate, make_linearisation
from twinslam.ekf.robot_block import OdometryCalibrated, PoseOnly
from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import KnownPolicy
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.odometry_calibration import OdometryCalibrationConfig, calibrated_delta
from twinslam.frontend.se2 import Pose2, wrap_angle, wrap_angles
from twinslam.frontend.types import FloatArray, Observations, OdometryStep
from twinslam.sim.events import EventsConfig, SlipPatches
from twinslam.sim.run import simulate
from twinslam.sim.scenario import load_scenario

CAL = OdometryCalibrationConfig(scale_std=0.05, turn_rate_bias_std=0.02)
TRUE_C = np.array([0.04, 0.01])  # k, b [rad/s]


def _ekf(calibration: OdometryCalibrationConfig, jacobians: str = "current") -> EkfSlam:
    return EkfSlam(
        EkfConfig(jacobians=jacobians, odometry_calibration=calibration),  # type: ignore[arg-type]
        initial_pose=Pose2(0.0, 0.0, 0.0),
        initial_cov=1e-6 * np.eye(3),
        policy=KnownPolicy(),
    )


def _obs(
    ranges: list[float], bearings: list[float], ids: list[int], stamp_ns: int
) -> Observations:
    k = len(ranges)
    cov = np.repeat(np.diag([0.05**2, 0.02**2])[None], k, axis=0)
    return Observations(
        stamp_ns, np.array(ranges), np.array(bearings), cov, np.array(ids, dtype=np.int64)
    )


def _numeric_jacobian(f: object, x0: FloatArray, eps: float = 1e-6) -> FloatArray:
    assert callable(f)
    cols = []
    for i in range(len(x0)):
        e = np.zeros(len(x0))
        e[i] = eps
        d = f(x0 + e) - f(x0 - e)
        d[2] = wrap_angle(float(d[2]))
        cols.append(d / (2 * eps))
    return np.column_stack(cols)


# --------------------------------------------------------------------------------------------
# (a) the augmented prediction and update against references
# --------------------------------------------------------------------------------------------


def test_augmented_prediction_equals_the_dense_propagation_with_numeric_jacobians() -> None:
    rng = np.random.default_rng(3)
    n_lm = 4
    robot = np.array([0.4, -0.3, 0.7, 0.03, -0.012])
    a = rng.normal(size=(5 + 2 * n_lm, 5 + 2 * n_lm))
    p0 = 1e-3 * (a @ a.T) + 1e-4 * np.eye(5 + 2 * n_lm)
    st = StateGaussian(robot, p0[:5, :5], capacity=2, growth_factor=2.0)
    landmarks = rng.uniform(-3.0, 3.0, size=(n_lm, 2))
    for j in range(n_lm):  # the landmark rows against everything before them
        rows = slice(5 + 2 * j, 7 + 2 * j)
        st.append_landmark(landmarks[j], p0[rows, : 5 + 2 * j], p0[rows, rows])
    x0 = st.mean.copy()
    delta, dt_s = np.array([0.08, -0.01, 0.15]), 0.1
    cov_u = np.array([[2e-4, 1e-5, 0.0], [1e-5, 5e-5, 0.0], [0.0, 0.0, 3e-4]])

    block = OdometryCalibrated(CAL)
    new, f, q = block.motion(x0[:5], delta, dt_s, cov_u, CurrentEstimate())
    st.mean[:5] = new
    st.propagate_robot(f, q)

    def g(x: FloatArray, u_meas: FloatArray = delta) -> FloatArray:
        out = x.copy()
        u, _, _ = calibrated_delta(u_meas, dt_s, x[3:5])
        out[:3], _, _ = models.motion(x[:3], u)
        return out

    f_num = _numeric_jacobian(g, x0)
    g_num = _numeric_jacobian(lambda u: g(x0, u), delta)
    p_ref = f_num @ p0 @ f_num.T + g_num @ cov_u @ g_num.T
    np.testing.assert_allclose(st.mean, g(x0), atol=1e-15)
    np.testing.assert_allclose(st.dense(), p_ref, atol=1e-9)
    # the calibration has no process noise, the landmark block is untouched
    np.testing.assert_array_equal(st.dense()[3:5, 3:5], p0[3:5, 3:5])
    np.testing.assert_array_equal(st.dense()[5:, 5:], p0[5:, 5:])


def _populated(calibration: OdometryCalibrationConfig) -> EkfSlam:
    ekf = _ekf(calibration)
    ekf.update(_obs([1.0, 2.0, 1.5], [0.3, -0.4, 1.2], [4, 7, 1], 0))
    odom = Pose2.identity()
    for k in range(1, 4):
        d = Pose2(0.1, 0.01, 0.05)
        odom = odom @ d
        cov = np.diag([1e-4, 4e-5, 1e-4])
        ekf.predict(OdometryStep(k * 10**8, (k - 1) * 10**8, d, cov, odom))
        ekf.update(_obs([0.97, 1.9, 1.6], [0.2, -0.5, 1.1], [4, 7, 1], k * 10**8))
    return ekf


def test_update_and_new_landmark_equal_the_dense_filter_with_zero_calibration_columns() -> None:
    ekf = _populated(CAL)
    assert ekf.dim == 5 + 2 * 3
    x, p = ekf.state, ekf.covariance
    assert abs(p[3, 0]) + abs(p[4, 2]) > 0  # the calibration is correlated with the pose
    obs = _obs([0.95, 1.85], [0.25, -0.45], [4, 7], 10**9)
    ekf.update(obs)
    for k, lm_id in enumerate([4, 7]):
        j = int(np.flatnonzero(ekf.landmark_ids == lm_id)[0])
        z = np.array([obs.range_m[k], obs.bearing_rad[k]])
        x, p = dense_update(x, p, j, z, obs.cov[k], joseph=True, robot_dim=5)
    np.testing.assert_allclose(ekf.state, x, atol=1e-12)
    np.testing.assert_allclose(ekf.covariance, p, atol=1e-12)
    new = _obs([1.7], [0.8], [42], 10**9 + 1)
    ekf.update(new)
    x_ref, p_ref = dense_add_landmark(x, p, np.array([1.7, 0.8]), new.cov[0])
    np.testing.assert_allclose(ekf.state, x_ref, atol=1e-14)
    np.testing.assert_allclose(ekf.covariance, p_ref, atol=1e-14)


@pytest.mark.parametrize("jacobians", ["first_estimates", "observability_constrained"])
def test_rotation_and_translation_stay_unobservable_with_the_calibration(jacobians: str) -> None:
    """FEJ / OC: the propagation Jacobian maps the unobservable directions at one step onto
    those at the next (``F N_k = N_{k+1}``), and the calibration rows of ``N`` stay zero."""
    lin = make_linearisation(jacobians, np.zeros(3))  # type: ignore[arg-type]
    block = OdometryCalibrated(CAL)
    robot = np.array([0.0, 0.0, 0.0, 0.02, 0.005])
    for delta in (np.array([0.1, 0.02, 0.2]), np.array([0.12, -0.01, -0.1])):
        p_before = robot[:2].copy()
        new, f, _ = block.motion(robot, delta, 0.1, 1e-4 * np.eye(3), lin)
        rotation = np.array([-p_before[1], p_before[0], 1.0, 0.0, 0.0])
        np.testing.assert_allclose(f @ rotation, [-new[1], new[0], 1.0, 0.0, 0.0], atol=1e-12)
        for t in (np.array([1.0, 0, 0, 0, 0]), np.array([0, 1.0, 0, 0, 0])):
            np.testing.assert_allclose(f @ t, t, atol=1e-15)
        robot = new


# --------------------------------------------------------------------------------------------
# (b) a synthetic run with a known scale error and turn-rate bias
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Event:
    step: OdometryStep
    observations: Observations | None
    truth: Pose2


def _biased_run(seed: int, duration_s: float) -> Iterator[_Event]:
    """A robot on a wobbling circle among 12 landmarks; its odometry reads every distance
    ``1 / (1 + k)`` of the true one and its turn rate ``b`` above the true one (``TRUE_C``),
    with zero-mean noise of the step's covariance on top; known ids."""
    rng = np.random.default_rng(seed)
    lm = rng.uniform([-3.0, -1.5], [3.0, 4.5], size=(12, 2))
    r_cov = np.diag([0.02**2, 0.01**2])
    k_true, b_true = TRUE_C
    dt_s, ns = 0.1, 10**8
    truth = odom = Pose2(0.0, 0.0, 0.0)
    for i in range(1, round(duration_s / dt_s) + 1):
        t = i * dt_s
        s, a = 0.25 * dt_s, (0.25 + 0.15 * math.sin(0.07 * t)) * dt_s
        true_delta = np.array([s * math.cos(a / 2), s * math.sin(a / 2), a])
        sig = np.array([0.02 * s + 1e-4, 0.01 * s + 1e-4, 0.03 * abs(a) + 0.05 * s + 1e-4])
        read = np.array(
            [true_delta[0] / (1 + k_true), true_delta[1] / (1 + k_true), a + b_true * dt_s]
        )
        delta = Pose2.from_array(read + rng.normal(0.0, sig))
        truth = truth @ Pose2.from_array(true_delta)
        odom = odom @ delta
        obs = None
        if i % 2 == 0:
            z, _, _ = models.observe_many(truth.as_array(), lm)
            seen = np.flatnonzero((z[:, 0] < 3.0) & (z[:, 0] > 0.3))
            obs = Observations(
                i * ns,
                z[seen, 0] + rng.normal(0.0, 0.02, len(seen)),
                wrap_angles(z[seen, 1] + rng.normal(0.0, 0.01, len(seen))),
                np.repeat(r_cov[None], len(seen), axis=0),
                seen.astype(np.int64),
            )
        yield _Event(OdometryStep(i * ns, (i - 1) * ns, delta, np.diag(sig**2), odom), obs, truth)


def _position_rms(calibration: OdometryCalibrationConfig, seed: int) -> tuple[float, EkfSlam]:
    ekf = _ekf(calibration, jacobians="observability_constrained")
    sq = []
    for ev in _biased_run(seed, 60.0):
        ekf.predict(ev.step)
        if ev.observations is not None:
            ekf.update(ev.observations)
        p = ekf.pose()
        sq.append((p.x - ev.truth.x) ** 2 + (p.y - ev.truth.y) ** 2)
    return math.sqrt(float(np.mean(sq[len(sq) // 2 :]))), ekf


def test_synthetic_run_recovers_scale_and_bias_and_tracks_better() -> None:
    rms_on, ekf = _position_rms(CAL, seed=0)
    rms_off, _ = _position_rms(OdometryCalibrationConfig(), seed=0)
    est = ekf.calibration()
    assert est is not None
    assert abs(est.scale - TRUE_C[0]) < 3 * est.scale_std
    assert abs(est.turn_rate_bias_rad_s - TRUE_C[1]) < 3 * est.turn_rate_bias_std_rad_s
    # learnt from the run: well inside the prior
    assert est.scale_std < 0.3 * CAL.scale_std
    assert est.turn_rate_bias_std_rad_s < 0.3 * CAL.turn_rate_bias_std
    assert rms_on < 0.5 * rms_off
    diag = ekf.diagnostics()
    assert diag["odometry_scale"] == est.scale
    assert diag["turn_rate_bias_rad_s"] == est.turn_rate_bias_rad_s


# --------------------------------------------------------------------------------------------
# (c) a simulated run end to end: a floor that loses a share of both wheels' motion
# --------------------------------------------------------------------------------------------


def test_simulated_uniform_slip_is_estimated_as_the_odometry_scale() -> None:
    """Over the whole arena the floor sees ``1 - loss`` of both wheels' turning: the robot
    drives ``1 - loss`` of what its odometry says, ``k = -loss`` (its turns shrink by the same
    share, which the model does not hold: a tolerance of a few standard deviations)."""
    loss = 0.05
    config = config_from_mapping(
        {
            "source": {"world": "landmark_field"},
            "backends": ["ekf"],
            "batch": False,
            "association": {"policy": "known"},
            "ekf": {"odometry_calibration": {"scale_std": 0.1, "turn_rate_bias_std": 0.02}},
        },
        "test",
    )
    patch = SlipPatches((-3.0,), (3.0,), (-3.0,), (3.0,), (loss,), (loss,))
    scenario = dataclasses.replace(
        load_scenario("landmark_field"), duration_s=40.0, events=EventsConfig(slip_patches=patch)
    )
    recording = simulate(scenario, seed=1)
    result = run_config(config, recording=recording, progress=False)
    diag = result.estimators["ekf"].diagnostics
    scale, std = diag["odometry_scale"], diag["odometry_scale_std"]
    assert std < 0.1 * 0.1  # a tenth of the prior
    assert abs(scale - (-loss)) < max(3 * std, 0.005)


# --------------------------------------------------------------------------------------------
# (d) configuration, and the filter without calibration
# --------------------------------------------------------------------------------------------


def test_configuration_reads_the_calibration_and_refuses_half_of_it() -> None:
    config = config_from_mapping(
        {"ekf": {"odometry_calibration": {"scale_std": 0.05, "turn_rate_bias_std": 0.02}}}, "t"
    )
    assert config.ekf.odometry_calibration == CAL
    assert not EkfConfig().odometry_calibration.enabled
    with pytest.raises(ConfigError, match="both 0"):
        config_from_mapping({"ekf": {"odometry_calibration": {"scale_std": 0.05}}}, "t")


def test_without_calibration_the_state_is_pose_and_landmarks() -> None:
    ekf = _populated(OdometryCalibrationConfig())
    assert ekf.dim == 3 + 2 * 3
    assert ekf.calibration() is None
    assert "odometry_scale" not in ekf.diagnostics()
    assert PoseOnly().dim == 3


def test_a_vanishing_prior_gives_the_uncalibrated_filter() -> None:
    """A calibration prior of 1e-9 carries two more entries that hold nothing: pose, map and
    their covariance equal the filter without them."""
    tiny = OdometryCalibrationConfig(scale_std=1e-9, turn_rate_bias_std=1e-9)
    on, off = _populated(tiny), _populated(OdometryCalibrationConfig())
    keep = np.r_[0:3, 5 : on.dim]
    np.testing.assert_allclose(on.state[keep], off.state, atol=1e-9)
    np.testing.assert_allclose(on.covariance[np.ix_(keep, keep)], off.covariance, atol=1e-12)
    np.testing.assert_array_equal(on.estimate().landmark_ids, off.estimate().landmark_ids)

"""The EKF's range scale state (ekf/range_scale.py): the update, the new landmark and the belief
against dense references with numeric Jacobians of ``h = ((1 + s) r, bearing)``, the iterated
update, and a synthetic run whose ranges are all 5 % long."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from twinslam.ekf import models
from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import KnownPolicy
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.odometry_calibration import OdometryCalibrationConfig
from twinslam.frontend.se2 import Pose2, wrap_angle, wrap_angles
from twinslam.frontend.types import FloatArray, Observations, OdometryStep

CAL = OdometryCalibrationConfig(scale_std=0.05, turn_rate_bias_std=0.02)


def _ekf(calibration: OdometryCalibrationConfig = CAL, **options: object) -> EkfSlam:
    return EkfSlam(
        EkfConfig(jacobians="current", range_scale_std=0.05, odometry_calibration=calibration,
                  **options),  # type: ignore[arg-type]
        initial_pose=Pose2(0.0, 0.0, 0.0),
        initial_cov=1e-4 * np.eye(3),
        policy=KnownPolicy(),
    )


def _obs(ranges: list[float], bearings: list[float], ids: list[int], stamp_ns: int) -> Observations:
    cov = np.repeat(np.diag([0.03**2, 0.02**2])[None], len(ranges), axis=0)
    return Observations(
        stamp_ns, np.array(ranges), np.array(bearings), cov, np.array(ids, dtype=np.int64)
    )


def _populated(calibration: OdometryCalibrationConfig = CAL, **options: object) -> EkfSlam:
    """Ranges that grow against the first sightings: the scale moves off zero."""
    ekf = _ekf(calibration, **options)
    ekf.update(_obs([1.0, 2.0, 1.5], [0.3, -0.4, 1.2], [4, 7, 1], 0))
    odom = Pose2.identity()
    for k in range(1, 6):
        d = Pose2(0.1, 0.01, 0.05)
        odom = odom @ d
        ekf.predict(OdometryStep(k * 10**8, (k - 1) * 10**8, d, np.diag([1e-6] * 3), odom))
        for z_r, z_b, i in ((1.05, 0.2, 4), (2.1, -0.5, 7), (1.7, 1.1, 1)):  # one at a time
            ekf.update(_obs([z_r], [z_b], [i], k * 10**8))
    return ekf


def _h(x: FloatArray, a: int, si: int) -> FloatArray:
    z, _, _ = models.observe(x[:3], x[a : a + 2])
    return np.array([(1.0 + x[si]) * z[0], z[1]])


def _jacobian(f: Callable[[FloatArray], FloatArray], x0: FloatArray) -> FloatArray:
    eps = 1e-7
    cols = []
    for i in range(len(x0)):
        e = np.zeros(len(x0))
        e[i] = eps
        d = f(x0 + e) - f(x0 - e)
        d[1] = wrap_angle(float(d[1]))
        cols.append(d / (2 * eps))
    return np.column_stack(cols)


@pytest.mark.parametrize("calibration", [CAL, OdometryCalibrationConfig()])
def test_update_equals_the_dense_update_of_the_scaled_range(
    calibration: OdometryCalibrationConfig,
) -> None:
    ekf = _populated(calibration)
    si = 5 if calibration.enabled else 3
    d = si + 1
    x, p = ekf.state, ekf.covariance
    assert ekf.dim == d + 6
    s_now, s_std = ekf.range_scale() or (math.nan, math.nan)
    assert abs(s_now) > 1e-3  # off zero: the (1 + s) factors are exercised
    assert s_std < 0.05
    z = np.array([1.04, -0.55])
    r = np.diag([0.03**2, 0.02**2])
    j = int(np.flatnonzero(ekf.landmark_ids == 7)[0])
    a = d + 2 * j
    h = _jacobian(lambda v: _h(v, a, si), x)
    s = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(s)
    y = z - _h(x, a, si)
    y[1] = wrap_angle(float(y[1]))
    # the belief's predicted measurement and H P H^T are those of the same model
    belief = ekf.belief()
    np.testing.assert_allclose(belief.predicted[j], _h(x, a, si), atol=1e-12)
    np.testing.assert_allclose(belief.hph[j], h @ p @ h.T, rtol=1e-6, atol=1e-12)
    assert belief.joint_hph is not None
    np.testing.assert_allclose(belief.joint_hph([j]), h @ p @ h.T, rtol=1e-6)
    report = ekf.update(_obs([float(z[0])], [float(z[1])], [7], 10**9))
    (outcome,) = report.outcomes
    assert outcome.innovation is not None
    np.testing.assert_allclose(outcome.innovation, y, atol=1e-12)
    np.testing.assert_allclose(ekf.state, x + k @ y, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(ekf.covariance, p - k @ s @ k.T, atol=1e-9)


def test_new_landmark_is_the_inverse_of_the_scaled_range() -> None:
    ekf = _populated()
    x, p = ekf.state, ekf.covariance
    z, r = np.array([1.7, 0.8]), np.diag([0.03**2, 0.02**2])

    def g(v: FloatArray, zz: FloatArray = z) -> FloatArray:
        rho = zz[0] / (1.0 + v[5])
        phi = v[2] + zz[1]
        return np.array([v[0] + rho * math.cos(phi), v[1] + rho * math.sin(phi)])

    def numeric(f: Callable[[FloatArray], FloatArray], v0: FloatArray) -> FloatArray:
        eps = 1e-7
        return np.column_stack(
            [(f(v0 + e) - f(v0 - e)) / (2 * eps) for e in eps * np.eye(len(v0))]
        )

    g_x, g_z = numeric(g, x), numeric(lambda zz: g(x, zz), z)
    ekf.update(_obs([1.7], [0.8], [42], 10**9))
    n = len(x)
    np.testing.assert_allclose(ekf.state[n:], g(x), atol=1e-12)
    np.testing.assert_allclose(ekf.covariance[n:, :n], g_x @ p, atol=1e-9)
    np.testing.assert_allclose(
        ekf.covariance[n:, n:], g_x @ p @ g_x.T + g_z @ r @ g_z.T, atol=1e-9
    )


def test_iterated_update_takes_the_scaled_range_and_its_first_step_is_the_ekf_update() -> None:
    plain = _populated()
    once = _populated(iterations=2, iteration_tol=1e9)  # stops after the first linearisation
    np.testing.assert_allclose(once.state, plain.state, atol=1e-12)
    obs = _obs([1.04], [-0.55], [7], 10**9)
    plain.update(obs)
    once.update(obs)
    np.testing.assert_allclose(once.state, plain.state, atol=1e-8)
    np.testing.assert_allclose(once.covariance, plain.covariance, atol=1e-9)


def test_configuration_refuses_a_negative_range_scale_std() -> None:
    with pytest.raises(ConfigError, match="range_scale_std"):
        EkfConfig(range_scale_std=-0.1)
    plain = EkfSlam(initial_pose=Pose2(0, 0, 0), initial_cov=np.eye(3) * 1e-6,
                    policy=KnownPolicy())
    assert plain.range_scale() is None
    assert "range_scale" not in plain.diagnostics()


def test_synthetic_ranges_five_percent_long_are_estimated() -> None:
    """A robot on a circle among landmarks whose every range reads ``1.05`` times the true
    one: the scale converges to 0.05 within three standard deviations."""
    rng = np.random.default_rng(4)
    lm = rng.uniform([-3.0, -1.5], [3.0, 4.5], size=(12, 2))
    ekf = EkfSlam(
        EkfConfig(range_scale_std=0.1),
        initial_pose=Pose2(0.0, 0.0, 0.0),
        initial_cov=1e-6 * np.eye(3),
        policy=KnownPolicy(),
    )
    truth = odom = Pose2.identity()
    r_cov = np.diag([0.02**2, 0.01**2])
    for i in range(1, 401):
        s, a = 0.025, 0.025 + 0.015 * math.sin(0.007 * i)
        true_delta = np.array([s * math.cos(a / 2), s * math.sin(a / 2), a])
        sig = np.array([0.02 * s + 1e-4, 0.01 * s + 1e-4, 0.03 * abs(a) + 1e-4])
        delta = Pose2.from_array(true_delta + rng.normal(0.0, sig))
        truth, odom = truth @ Pose2.from_array(true_delta), odom @ delta
        ekf.predict(OdometryStep(i * 10**8, (i - 1) * 10**8, delta, np.diag(sig**2), odom))
        if i % 2:
            continue
        z, _, _ = models.observe_many(truth.as_array(), lm)
        seen = np.flatnonzero((z[:, 0] < 3.0) & (z[:, 0] > 0.3))
        ekf.update(Observations(
            i * 10**8,
            1.05 * z[seen, 0] + rng.normal(0.0, 0.02, len(seen)),
            wrap_angles(z[seen, 1] + rng.normal(0.0, 0.01, len(seen))),
            np.repeat(r_cov[None], len(seen), axis=0),
            seen.astype(np.int64),
        ))
    scale, std = ekf.range_scale() or (math.nan, math.nan)
    assert std < 0.01
    assert abs(scale - 0.05) < 3 * std
    assert ekf.diagnostics()["range_scale"] == scale

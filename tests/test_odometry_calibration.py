"""The odometry calibration model: its Jacobians and its configuration's checks."""

from __future__ import annotations

import numpy as np
import pytest

from twinslam.frontend.errors import ConfigError
from twinslam.frontend.odometry_calibration import (
    CalibrationEstimate,
    OdometryCalibrationConfig,
    calibrated_delta,
)


def test_jacobians_match_finite_differences() -> None:
    delta, dt, c = np.array([0.031, -0.004, 0.012]), 0.1, np.array([0.03, -0.02])
    u, du_dmeas, du_dc = calibrated_delta(delta, dt, c)
    np.testing.assert_allclose(u, [1.03 * 0.031, 1.03 * -0.004, 0.012 + 0.002])
    eps = 1e-7
    for j in range(2):
        step = np.zeros(2)
        step[j] = eps
        numeric = (calibrated_delta(delta, dt, c + step)[0] - u) / eps
        np.testing.assert_allclose(du_dc[:, j], numeric, atol=1e-7)
    for j in range(3):
        step = np.zeros(3)
        step[j] = eps
        numeric = (calibrated_delta(delta + step, dt, c)[0] - u) / eps
        np.testing.assert_allclose(du_dmeas[:, j], numeric, atol=1e-7)


def test_zero_calibration_leaves_the_step_as_it_is() -> None:
    delta = np.array([0.2, 0.01, -0.3])
    u, _, _ = calibrated_delta(delta, 0.5, np.zeros(2))
    np.testing.assert_array_equal(u, delta)


def test_config_is_off_or_fully_on() -> None:
    assert not OdometryCalibrationConfig().enabled
    on = OdometryCalibrationConfig(scale_std=0.05, turn_rate_bias_std=0.01)
    assert on.enabled
    np.testing.assert_allclose(on.prior_cov(), np.diag([0.0025, 1e-4]))
    with pytest.raises(ConfigError, match="both 0"):
        OdometryCalibrationConfig(scale_std=0.05)
    with pytest.raises(ConfigError, match="scale_std"):
        OdometryCalibrationConfig(scale_std=-1.0, turn_rate_bias_std=0.01)


def test_estimate_reports_mean_and_marginal_std() -> None:
    prior = OdometryCalibrationConfig(scale_std=0.05, turn_rate_bias_std=0.01)
    est = CalibrationEstimate.from_gaussian(
        np.array([0.02, -0.003]), np.array([[4e-6, 1e-7], [1e-7, 9e-8]]), prior
    )
    d = est.as_dict()
    assert d["odometry_scale"] == pytest.approx(0.02)
    assert d["odometry_scale_std"] == pytest.approx(2e-3)
    assert d["turn_rate_bias_std_rad_s"] == pytest.approx(3e-4)
    assert d["prior_scale_std"] == 0.05

"""The iterated EKF update (``EkfConfig.iterations``): a large correction lands on the mode of
the Gaussian posterior (Bell & Cathey, IEEE TAC 38(2), 1993: the iterated EKF update is a
Gauss-Newton method on the MAP problem)."""

from __future__ import annotations

import numpy as np
import pytest

from twinslam.frontend.errors import ConfigError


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
            EkfConfig(iterations=iterations, jacobians="current"),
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



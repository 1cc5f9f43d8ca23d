"""The close-landmark rule of the EKF (ekf/close_landmarks.py): the second-order term against
finite differences, and which observations the iterated update takes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinslam.ekf.close_landmarks import second_order_ratio
from twinslam.ekf.config import EkfConfig
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.slam import EkfSlam
from twinslam.frontend.association import KnownPolicy
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import FloatArray, Observations, OdometryStep

R = np.diag([0.01**2, 0.01**2])
#: the textbook EKF with the close-landmark rule on
ON = EkfConfig(jacobians="current", close_iterations=3)


def _h(d: FloatArray) -> FloatArray:
    return np.array([math.hypot(d[0], d[1]), math.atan2(d[1], d[0])])


def _numeric_c2(d: FloatArray, sigma_d: FloatArray, eps: float = 1e-4) -> FloatArray:
    hess = np.zeros((2, 2, 2))
    for u in range(2):
        for v in range(2):
            eu, ev = np.eye(2)[u] * eps, np.eye(2)[v] * eps
            hess[:, u, v] = (
                _h(d + eu + ev) - _h(d + eu - ev) - _h(d - eu + ev) + _h(d - eu - ev)
            ) / (4 * eps * eps)
    return np.array(
        [[0.5 * np.trace(hess[a] @ sigma_d @ hess[b] @ sigma_d) for b in range(2)]
         for a in range(2)]
    )


@pytest.mark.parametrize("landmark", [(0.4, 0.1), (-0.3, 0.5), (2.0, -1.5)])
def test_second_order_ratio_is_the_generalised_eigenvalue_of_the_hessian_term(
    landmark: tuple[float, float],
) -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((5, 5)) * 0.05
    cov = a @ a.T + 1e-4 * np.eye(5)
    pose = np.array([0.1, -0.2, 0.3])
    state = StateGaussian(pose, cov[:3, :3], capacity=4, growth_factor=2.0)
    state.append_landmark(np.array(landmark, dtype=float), cov[3:, :3], cov[3:, 3:])
    full = state.dense()
    d = np.array(landmark) - pose[:2]
    sel = np.array([[-1, 0, 0, 1, 0], [0, -1, 0, 0, 1]], dtype=float)
    sigma_d = sel @ full @ sel.T
    c2 = _numeric_c2(d, sigma_d)
    q = float(d @ d)
    r = math.sqrt(q)
    h = np.array([[-d[0] / r, -d[1] / r, 0, d[0] / r, d[1] / r],
                  [d[1] / q, -d[0] / q, -1, -d[1] / q, d[0] / q]])
    s = h @ full @ h.T + R
    expected = float(np.max(np.linalg.eigvals(np.linalg.solve(s, c2)).real))
    assert second_order_ratio(state, 0, R) == pytest.approx(expected, rel=1e-5)


def _filter(config: EkfConfig, pose_std: float) -> EkfSlam:
    """A filter with one landmark at (1, 0) mapped precisely, the robot at the origin with a
    large position uncertainty."""
    ekf = EkfSlam(config, initial_pose=Pose2(0.0, 0.0, 0.0),
                  initial_cov=np.diag([1e-6, 1e-6, 1e-6]), policy=KnownPolicy())
    first = Observations(0, np.array([1.0]), np.array([0.0]), R[None].copy(), np.array([7]))
    ekf.update(first)

    cov = np.diag([pose_std**2, pose_std**2, 1e-4])
    ekf.predict(OdometryStep(100_000_000, 0, Pose2(0.6, 0.0, 0.0), cov, Pose2(0.6, 0.0, 0.0)))
    return ekf


def _see(ekf: EkfSlam, truth: Pose2) -> None:
    rel = truth.inverse().apply(np.array([[1.0, 0.0]]))[0]
    z = Observations(100_000_000, np.array([math.hypot(*rel)]),
                     np.array([wrap_angle(math.atan2(rel[1], rel[0]))]), R[None].copy(),
                     np.array([7]))
    ekf.update(z)


def test_a_close_landmark_seen_from_an_uncertain_pose_is_iterated_and_a_certain_one_is_not(
) -> None:
    truth = Pose2(0.75, 0.15, 0.0)  # 0.3 m from the landmark, 0.2 m from the belief
    close = _filter(ON, pose_std=0.2)
    _see(close, truth)
    assert close.diagnostics()["close_iterated"] == 1
    sure = _filter(ON, pose_std=0.005)
    _see(sure, Pose2(0.6, 0.005, 0.0))
    assert sure.diagnostics()["close_iterated"] == 0
    # off: one linear step; the iterated one ends nearer the truth
    plain = _filter(EkfConfig(jacobians="current"), pose_std=0.2)  # the default: off
    _see(plain, truth)
    assert "close_iterated" not in plain.diagnostics()
    err = [math.hypot(e.pose().x - truth.x, e.pose().y - truth.y) for e in (close, plain)]
    assert err[0] < err[1]


def test_the_rule_is_off_with_first_estimates_or_observability_constrained_jacobians() -> None:
    for jacobians in ("first_estimates", "observability_constrained"):
        ekf = _filter(
            EkfConfig(jacobians=jacobians, close_iterations=3),
            pose_std=0.2,
        )
        _see(ekf, Pose2(0.75, 0.15, 0.0))
        assert "close_iterated" not in ekf.diagnostics()

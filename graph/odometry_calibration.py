"""The odometry calibration as one variable of the graph: odometry factors on ``X_i, X_j, C``.

The model is the front end's (:mod:`twinslam.frontend.odometry_calibration`): the unknowns
``c = (k, b)`` (odometry scale error and turn-rate bias [rad/s]) turn a measured increment
``delta = (dx, dy, dtheta)`` over ``dt`` seconds into ``u(c) = ((1 + k) dx, (1 + k) dy,
dtheta - b dt)``.  In the graph ``c`` is one ``Point2`` variable ``C`` of the whole run with the
prior ``N(0, diag(scale_std^2, turn_rate_bias_std^2))`` and the initial value ``0``, and each
odometry factor between keyframes ``X_i`` and ``X_j`` is the ``BetweenFactorPose2`` error
against the calibrated increment (Dellaert & Kaess, *Factor Graphs for Robot Perception*, 2017,
section 2; Martinelli, Tomatis & Siegwart, Autonomous Robots 22, 2007, for odometry
calibration carried as a state of SLAM)::

    e = Log(U^-1 T),    T = X_i^-1 X_j,    U = Pose2(u(c)),    E = U^-1 T

with the same noise as the uncalibrated factor (the step's covariance in the tangent space at
the end of the increment, :func:`~twinslam.graph.noise.increment_tangent_cov`).

Jacobians, on GTSAM's right-perturbation charts (``X' = X Exp(xi)``) and with
``J = Log'(E)`` the inverse right Jacobian of SE(2) (``Pose2.LogmapDerivative``)::

    de/dX_i = -J Ad(T^-1),    de/dX_j = J,
    de/dc   = -J Ad(E^-1) blkdiag(R(-u_theta), 1) du/dc

the last because a change ``d`` of the components of ``U`` is the right perturbation
``xi = blkdiag(R(-u_theta), 1) d`` to first order, and ``(U Exp(xi))^-1 T = E Exp(-Ad(E^-1) xi)``
(Sola, Deray & Atchuthan, "A micro Lie theory for state estimation in robotics", 2018,
section IV and appendix A).  At ``c = 0`` error and Jacobians are ``BetweenFactorPose2``'s, which
in GTSAM 4.3 includes ``J``; the tests check both and the Jacobians by finite differences.

**Why a CustomFactor.**  GTSAM 4.3's Python wrapper has no ``ExpressionFactor`` (only
``ExpressionFactorGraph``, without the expression types it would take; borglab/gtsam issue
1756) and no built-in factor with a calibrated odometry increment, so the factor is a
``gtsam.CustomFactor``: a Python callback each time GTSAM linearises or evaluates it.

How the graph uses the factor (online in iSAM2, or only in the batch smoother) is
:mod:`twinslam.graph.odometry_model`.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from twinslam.frontend.odometry_calibration import OdometryCalibrationConfig, calibrated_delta
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray

#: The key of the calibration unknown ``c = (k, b)``.
CALIBRATION_KEY = gtsam.symbol("c", 0)


def _adjoint_of_inverse(x: float, y: float, c: float, s: float) -> FloatArray:
    """``Ad(P^-1)`` of ``P = (x, y, theta)``, ``c, s = cos, sin(theta)`` (GTSAM's
    ``Pose2.AdjointMap``, ``[[R, (y, -x)^T], [0, 1]]``, of ``P^-1 = (-R^T t, -theta)``)."""
    xi, yi = -c * x - s * y, s * x - c * y
    return np.array([[c, s, yi], [-s, c, -xi], [0.0, 0.0, 1.0]])


def calibrated_between_error(
    x_i: gtsam.Pose2, x_j: gtsam.Pose2, c: FloatArray, delta: FloatArray, dt_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The error and its Jacobians ``(e, de/dX_i, de/dX_j, de/dc)`` of the odometry factor for
    the measured increment ``delta = (dx, dy, dtheta)`` over ``dt_s`` (module docstring).

    The increment is :func:`~twinslam.frontend.odometry_calibration.calibrated_delta`'s; the
    compositions are written in scalars because GTSAM calls this once per factor at every
    relinearisation."""
    u, _, du_dc = calibrated_delta(delta, dt_s, c)
    ux, uy, uth = float(u[0]), float(u[1]), float(u[2])
    # T = X_i^-1 X_j
    ci, si = math.cos(x_i.theta()), math.sin(x_i.theta())
    wx, wy = x_j.x() - x_i.x(), x_j.y() - x_i.y()
    tx, ty, tth = ci * wx + si * wy, -si * wx + ci * wy, x_j.theta() - x_i.theta()
    # E = U^-1 T
    cu, su = math.cos(uth), math.sin(uth)
    ex, ey = cu * (tx - ux) + su * (ty - uy), -su * (tx - ux) + cu * (ty - uy)
    e_pose = gtsam.Pose2(ex, ey, tth - uth)
    e = gtsam.Pose2.Logmap(e_pose)
    j = gtsam.Pose2.LogmapDerivative(e_pose)
    ct, st = math.cos(tth), math.sin(tth)
    h_i = -j @ _adjoint_of_inverse(tx, ty, ct, st)
    # du/dc in U's right-perturbation chart: blkdiag(R(-u_theta), 1) du/dc
    rotate = np.array([[cu, su, 0.0], [-su, cu, 0.0], [0.0, 0.0, 1.0]])
    dxi = rotate @ du_dc
    ce, se = math.cos(e_pose.theta()), math.sin(e_pose.theta())
    h_c = -j @ (_adjoint_of_inverse(ex, ey, ce, se) @ dxi)
    return e, h_i, j, h_c


def calibrated_between_factor(
    key_i: int, key_j: int, delta: Pose2, dt_s: float, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """The odometry factor on ``X_i, X_j, C`` for the measured increment ``delta`` over
    ``dt_s`` seconds, with ``noise`` (the uncalibrated factor's)."""
    measured = np.array([delta.x, delta.y, delta.theta])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None) -> FloatArray:  # type: ignore[type-arg]
        e, h_i, h_j, h_c = calibrated_between_error(
            values.atPose2(key_i),
            values.atPose2(key_j),
            values.atPoint2(CALIBRATION_KEY),
            measured,
            dt_s,
        )
        if jacobians is not None:
            jacobians[0], jacobians[1], jacobians[2] = h_i, h_j, h_c
        return e

    return gtsam.CustomFactor(noise, [key_i, key_j, CALIBRATION_KEY], error)


def calibration_prior(config: OdometryCalibrationConfig) -> gtsam.PriorFactorPoint2:
    """The prior ``c ~ N(0, config.prior_cov())`` on ``C``."""
    return gtsam.PriorFactorPoint2(
        CALIBRATION_KEY, np.zeros(2), gtsam.noiseModel.Gaussian.Covariance(config.prior_cov())
    )

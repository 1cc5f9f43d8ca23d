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

**Strategies.**  :class:`MeasuredOdometry` is the graph without calibration
(``BetweenFactorPose2``, nothing else); :class:`CalibratedOdometry` adds ``C``, its prior and the
calibrated factors and reports the estimate.  The graph's core asks its strategy and does not
branch on the option (:func:`odometry_model`).  Between keyframes the graph predicts its current
pose with the measured odometry; the calibration enters when the keyframe's factor is solved.
"""

from __future__ import annotations

from typing import Protocol

import gtsam
import numpy as np

from twinslam.frontend.odometry_calibration import (
    CalibrationEstimate,
    OdometryCalibrationConfig,
    calibrated_delta,
)
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray
from twinslam.graph.noise import to_gtsam

#: The key of the calibration unknown ``c = (k, b)``.
CALIBRATION_KEY = gtsam.symbol("c", 0)


def _frame(theta: float) -> FloatArray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # blkdiag(R(-theta), 1)


def calibrated_between_error(
    x_i: gtsam.Pose2, x_j: gtsam.Pose2, c: FloatArray, delta: FloatArray, dt_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The error and its Jacobians ``(e, de/dX_i, de/dX_j, de/dc)`` of the odometry factor for
    the measured increment ``delta = (dx, dy, dtheta)`` over ``dt_s`` (module docstring)."""
    u, _, du_dc = calibrated_delta(delta, dt_s, c)
    measured = gtsam.Pose2(float(u[0]), float(u[1]), float(u[2]))
    t = x_i.between(x_j)
    e_pose = measured.between(t)
    e = gtsam.Pose2.Logmap(e_pose)
    j = gtsam.Pose2.LogmapDerivative(e_pose)
    h_i = -j @ t.inverse().AdjointMap()
    h_c = -j @ e_pose.inverse().AdjointMap() @ _frame(float(u[2])) @ du_dc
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


class OdometryModel(Protocol):
    """How the graph turns odometry into factors, and what it reports of it."""

    def start(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """Add the model's own variables, priors and initial values to the first update."""

    def between(
        self, key_i: int, key_j: int, delta: Pose2, dt_s: float, noise: gtsam.noiseModel.Base
    ) -> gtsam.NonlinearFactor:
        """The odometry factor between keyframes ``key_i`` and ``key_j``."""

    def report(
        self, mean: gtsam.Values | gtsam.ISAM2, marginal: gtsam.Marginals | gtsam.ISAM2
    ) -> dict[str, float]:
        """Diagnostics of the model at a solution (``{}`` without any)."""


class MeasuredOdometry:
    """The odometry as measured: a ``BetweenFactorPose2`` per keyframe, nothing estimated."""

    def start(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        return None

    def between(
        self, key_i: int, key_j: int, delta: Pose2, dt_s: float, noise: gtsam.noiseModel.Base
    ) -> gtsam.NonlinearFactor:
        return gtsam.BetweenFactorPose2(key_i, key_j, to_gtsam(delta), noise)

    def report(
        self, mean: gtsam.Values | gtsam.ISAM2, marginal: gtsam.Marginals | gtsam.ISAM2
    ) -> dict[str, float]:
        return {}


class CalibratedOdometry:
    """The calibration ``C`` in the graph: its prior and initial value at the start, the
    calibrated factor per keyframe, its estimate and marginal standard deviations reported."""

    def __init__(self, config: OdometryCalibrationConfig) -> None:
        self.config = config

    def start(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        graph.add(calibration_prior(self.config))
        values.insert(CALIBRATION_KEY, np.zeros(2))

    def between(
        self, key_i: int, key_j: int, delta: Pose2, dt_s: float, noise: gtsam.noiseModel.Base
    ) -> gtsam.NonlinearFactor:
        return calibrated_between_factor(key_i, key_j, delta, dt_s, noise)

    def estimate(
        self, mean: gtsam.Values | gtsam.ISAM2, marginal: gtsam.Marginals | gtsam.ISAM2
    ) -> CalibrationEstimate:
        """``(k, b)`` and their marginal standard deviations from iSAM2 or a batch solution."""
        if isinstance(mean, gtsam.ISAM2):
            c = np.asarray(mean.calculateEstimatePoint2(CALIBRATION_KEY))
        else:
            c = np.asarray(mean.atPoint2(CALIBRATION_KEY))
        cov = np.asarray(marginal.marginalCovariance(CALIBRATION_KEY))
        return CalibrationEstimate.from_gaussian(c, cov, self.config)

    def report(
        self, mean: gtsam.Values | gtsam.ISAM2, marginal: gtsam.Marginals | gtsam.ISAM2
    ) -> dict[str, float]:
        return {k: float(v) for k, v in self.estimate(mean, marginal).as_dict().items()}


def odometry_model(config: OdometryCalibrationConfig) -> MeasuredOdometry | CalibratedOdometry:
    """The strategy for ``config``: calibrated when its priors are on, else as measured."""
    return CalibratedOdometry(config) if config.enabled else MeasuredOdometry()

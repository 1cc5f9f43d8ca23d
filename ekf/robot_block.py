"""The EKF's robot block: the pose alone, or the pose and the odometry calibration ``c = (k, b)``.

The state is ``[x_r, m_1, m_2, ...]`` with the robot block ``x_r`` first.  Without calibration
``x_r = (x, y, theta)``; with it (``EkfConfig.odometry_calibration``) ``x_r = (x, y, theta, k,
b)``, the odometry's scale error and turn-rate bias of
:mod:`twinslam.frontend.odometry_calibration`, with the prior ``c ~ N(0, prior_cov())``
independent of the pose.  The landmark ``j`` then sits at state entries ``d + 2j, d + 2j + 1``
with ``d = dim`` (:meth:`twinslam.ekf.covariance.StateGaussian.offset`).

Prediction with the measured increment ``u_m`` over ``dt`` seconds (Martinelli, Tomatis &
Siegwart, Autonomous Robots 22, 2007, for the augmented state; the model and its Jacobians
are :func:`~twinslam.frontend.odometry_calibration.calibrated_delta`)::

    u = u(u_m, c),        p' = p (+) u,        c' = c

    F = [[F_x, F_u du/dc],        Q = [[G Sigma_u G^T, 0],        G = F_u du/du_m
         [0,   I_2     ]]              [0,             0]]

``F_x`` and ``F_u`` are those of :func:`twinslam.ekf.models.motion` at ``u``; ``F_x`` passes
through the linearisation strategy as without calibration.  ``c`` is constant over the run (no
process noise of its own), so its information accumulates: it is observable through odometry
steps that must agree with where re-observed landmarks put the robot.  Range and bearing do not
depend on ``c``: the measurement Jacobian has zero columns there, and every update of the
filter, which touches only the pose's and a landmark's columns of ``H``, corrects ``c`` through
its correlation with the pose (``Sigma H^T`` is full columns of ``Sigma``).

The unobservable directions of planar SLAM, a translation of everything and a rotation about
the origin, do not move ``c`` (a rigid motion changes neither the distances travelled nor the
turn rates), so their null-space vectors have zeros in ``c``'s rows: FEJ's propagation condition
``F N_k = N_{k+1}`` concerns ``F_x`` alone (the ``F_u du/dc`` columns multiply those zeros) and
the observability-constrained projection of ``H`` is unchanged (:mod:`twinslam.ekf.linearisation`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from twinslam.ekf import models
from twinslam.ekf.linearisation import Linearisation
from twinslam.frontend.odometry_calibration import (
    CalibrationEstimate,
    OdometryCalibrationConfig,
    calibrated_delta,
)
from twinslam.frontend.types import FloatArray

#: entries of the pose in the robot block (``x, y, theta``), always first
POSE_DIM = 3


class RobotBlock(Protocol):
    """What the filter's robot block holds beyond the pose, and how it moves."""

    dim: int

    def prior(self, pose: FloatArray, pose_cov: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The robot block's initial mean ``(dim,)`` and covariance ``(dim, dim)``."""
        ...

    def motion(
        self,
        robot: FloatArray,
        delta: FloatArray,
        dt_s: float,
        cov_u: FloatArray,
        lin: Linearisation,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The propagated robot block, its Jacobian ``F`` and process noise ``Q`` (both
        ``(dim, dim)``) for the measured increment ``delta`` (covariance ``cov_u``) over
        ``dt_s`` seconds, from the robot block's mean ``robot``."""
        ...

    def estimate(self, robot: FloatArray, cov: FloatArray) -> CalibrationEstimate | None:
        """The calibration's estimate from the robot block's mean and ``(dim, dim)``
        covariance; ``None`` when none is carried."""
        ...


class PoseOnly:
    """The robot block is the pose: the EKF of Thrun, Burgard & Fox, *Probabilistic Robotics*,
    2005, table 10.2, with the odometry taken as it is."""

    dim = POSE_DIM

    def prior(self, pose: FloatArray, pose_cov: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.asarray(pose, dtype=np.float64), pose_cov

    def motion(
        self,
        robot: FloatArray,
        delta: FloatArray,
        dt_s: float,
        cov_u: FloatArray,
        lin: Linearisation,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        new, f_x, f_u = models.motion(robot, delta)
        f_x = lin.propagation(new, f_x)
        return new, f_x, f_u @ cov_u @ f_u.T

    def estimate(self, robot: FloatArray, cov: FloatArray) -> CalibrationEstimate | None:
        return None


class OdometryCalibrated:
    """The robot block is the pose and ``c = (k, b)`` (module docstring)."""

    dim = POSE_DIM + 2

    def __init__(self, config: OdometryCalibrationConfig) -> None:
        self.config = config

    def prior(self, pose: FloatArray, pose_cov: FloatArray) -> tuple[FloatArray, FloatArray]:
        mean = np.zeros(self.dim)
        mean[:POSE_DIM] = pose
        cov = np.zeros((self.dim, self.dim))
        cov[:POSE_DIM, :POSE_DIM] = pose_cov
        cov[POSE_DIM:, POSE_DIM:] = self.config.prior_cov()
        return mean, cov

    def motion(
        self,
        robot: FloatArray,
        delta: FloatArray,
        dt_s: float,
        cov_u: FloatArray,
        lin: Linearisation,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        c = robot[POSE_DIM:]
        u, du_dmeas, du_dc = calibrated_delta(delta, dt_s, c)
        pose, f_x, f_u = models.motion(robot[:POSE_DIM], u)
        f = np.eye(self.dim)
        f[:POSE_DIM, :POSE_DIM] = lin.propagation(pose, f_x)
        f[:POSE_DIM, POSE_DIM:] = f_u @ du_dc
        g = f_u @ du_dmeas
        q = np.zeros((self.dim, self.dim))
        q[:POSE_DIM, :POSE_DIM] = g @ cov_u @ g.T
        new = robot.copy()
        new[:POSE_DIM] = pose
        return new, f, q

    def estimate(self, robot: FloatArray, cov: FloatArray) -> CalibrationEstimate | None:
        c = slice(POSE_DIM, POSE_DIM + 2)
        return CalibrationEstimate.from_gaussian(robot[c], cov[c, c], self.config)


def make_robot_block(calibration: OdometryCalibrationConfig) -> RobotBlock:
    """The robot block for ``EkfConfig.odometry_calibration``."""
    return OdometryCalibrated(calibration) if calibration.enabled else PoseOnly()

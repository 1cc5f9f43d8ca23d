"""The EKF's robot block: the pose, then the odometry calibration ``c = (k, b)`` and the range
scale ``s`` where the filter carries them.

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

The range scale ``s`` (``EkfConfig.range_scale_std``), when carried, is the robot block's last
entry, constant like ``c`` (``F`` has an identity row and column for it, no process noise); the
measurement model that uses it is :mod:`twinslam.ekf.range_scale`.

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
    #: the state entry of the range scale, ``None`` when it is not carried
    range_scale_index: int | None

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


def _with_range_scale(
    mean: FloatArray, cov: FloatArray, range_scale_std: float
) -> tuple[FloatArray, FloatArray]:
    """The robot block's prior with the range scale ``s ~ N(0, range_scale_std^2)`` appended
    (``range_scale_std = 0``: as it is)."""
    if range_scale_std == 0.0:
        return mean, cov
    d = len(mean)
    out_mean = np.zeros(d + 1)
    out_mean[:d] = mean
    out_cov = np.zeros((d + 1, d + 1))
    out_cov[:d, :d] = cov
    out_cov[d, d] = range_scale_std**2
    return out_mean, out_cov


def _embed(f: FloatArray, q: FloatArray, dim: int) -> tuple[FloatArray, FloatArray]:
    """``F`` and ``Q`` of the leading entries, extended over ``dim`` entries whose trailing
    ones are constant (identity in ``F``, no process noise)."""
    k = len(f)
    if k == dim:
        return f, q
    f_out = np.eye(dim)
    f_out[:k, :k] = f
    q_out = np.zeros((dim, dim))
    q_out[:k, :k] = q
    return f_out, q_out


class PoseOnly:
    """The robot block is the pose (and the range scale, with ``range_scale_std > 0``): the
    EKF of Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005, table 10.2, with the
    odometry taken as it is."""

    def __init__(self, range_scale_std: float = 0.0) -> None:
        self.range_scale_std = range_scale_std
        self.dim = POSE_DIM + (range_scale_std > 0)
        self.range_scale_index = POSE_DIM if range_scale_std > 0 else None

    def prior(self, pose: FloatArray, pose_cov: FloatArray) -> tuple[FloatArray, FloatArray]:
        return _with_range_scale(np.asarray(pose, dtype=np.float64), pose_cov,
                                 self.range_scale_std)

    def motion(
        self,
        robot: FloatArray,
        delta: FloatArray,
        dt_s: float,
        cov_u: FloatArray,
        lin: Linearisation,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        pose, f_x, f_u = models.motion(robot[:POSE_DIM], delta)
        f_x = lin.propagation(pose, f_x)
        f, q = _embed(f_x, f_u @ cov_u @ f_u.T, self.dim)
        if self.dim == POSE_DIM:
            return pose, f, q
        new = robot.copy()
        new[:POSE_DIM] = pose
        return new, f, q

    def estimate(self, robot: FloatArray, cov: FloatArray) -> CalibrationEstimate | None:
        return None


class OdometryCalibrated:
    """The robot block is the pose and ``c = (k, b)`` (and the range scale, with
    ``range_scale_std > 0``; module docstring)."""

    def __init__(self, config: OdometryCalibrationConfig, range_scale_std: float = 0.0) -> None:
        self.config = config
        self.range_scale_std = range_scale_std
        self.dim = POSE_DIM + 2 + (range_scale_std > 0)
        self.range_scale_index = POSE_DIM + 2 if range_scale_std > 0 else None

    def prior(self, pose: FloatArray, pose_cov: FloatArray) -> tuple[FloatArray, FloatArray]:
        d = POSE_DIM + 2
        mean = np.zeros(d)
        mean[:POSE_DIM] = pose
        cov = np.zeros((d, d))
        cov[:POSE_DIM, :POSE_DIM] = pose_cov
        cov[POSE_DIM:, POSE_DIM:] = self.config.prior_cov()
        return _with_range_scale(mean, cov, self.range_scale_std)

    def motion(
        self,
        robot: FloatArray,
        delta: FloatArray,
        dt_s: float,
        cov_u: FloatArray,
        lin: Linearisation,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        c = robot[POSE_DIM : POSE_DIM + 2]
        u, du_dmeas, du_dc = calibrated_delta(delta, dt_s, c)
        pose, f_x, f_u = models.motion(robot[:POSE_DIM], u)
        f = np.eye(self.dim)
        f[:POSE_DIM, :POSE_DIM] = lin.propagation(pose, f_x)
        f[:POSE_DIM, POSE_DIM : POSE_DIM + 2] = f_u @ du_dc
        g = f_u @ du_dmeas
        q = np.zeros((self.dim, self.dim))
        q[:POSE_DIM, :POSE_DIM] = g @ cov_u @ g.T
        new = robot.copy()
        new[:POSE_DIM] = pose
        return new, f, q

    def estimate(self, robot: FloatArray, cov: FloatArray) -> CalibrationEstimate | None:
        c = slice(POSE_DIM, POSE_DIM + 2)
        return CalibrationEstimate.from_gaussian(robot[c], cov[c, c], self.config)


def make_robot_block(
    calibration: OdometryCalibrationConfig, range_scale_std: float = 0.0
) -> RobotBlock:
    """The robot block for ``EkfConfig.odometry_calibration`` and ``EkfConfig.range_scale_std``."""
    if calibration.enabled:
        return OdometryCalibrated(calibration, range_scale_std)
    return PoseOnly(range_scale_std)

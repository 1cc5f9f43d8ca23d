"""The front end's noise models in GTSAM's coordinates, and the range-bearing Jacobians.

Both back ends take their noise from the same physical models (``frontend/noise.py``); what
differs is the chart in which a covariance is expressed.

- **EKF / front end.** A pose perturbation is additive on ``[x, y, theta]`` in the world frame;
  an odometry increment's noise is additive on ``[dx, dy, dtheta]`` expressed in the body frame at
  the *start* of the increment (:class:`~twinslam.frontend.types.OdometryStep`).
- **GTSAM.** ``Pose2`` is perturbed on the right, ``X' = X * Exp(xi)``, ``xi = [vx, vy, omega]``
  in the body frame of ``X`` (``Pose2.retract`` is ``Expmap`` in this build).  To first order
  ``X * Exp(xi) = (t + R(theta) xi_xy, theta + xi_theta)``, so a world-frame covariance ``P_w``
  and a tangent covariance ``P_b`` are related by ``P_w = M P_b M^T``,
  ``M = blkdiag(R(theta), 1)`` (:func:`tangent_to_world_cov`, :func:`world_to_tangent_cov`).
- **BetweenFactorPose2.** Its error is ``Log(measured^-1 * X_a^-1 * X_b)``: a tangent vector at
  the *end* of the increment.  For an increment ``d = (dx, dy, dtheta)`` whose true value is
  ``d + e`` (additive ``e`` on the components), ``d^-1 * (d + e) = (R(-dtheta) e_xy, e_theta)``
  exactly, and ``Log`` of that equals it to first order.  Hence the factor's covariance is
  ``A Q A^T`` with ``A = blkdiag(R(-dtheta), 1)`` (:func:`increment_tangent_cov`).
- **Composition of increments** (keyframes spanning several odometry steps).  The steps are
  composed by the front end's one composer (:func:`~twinslam.frontend.keyframes.compose_steps`),
  whose covariance is again additive on the composed increment's components at its start; the
  factor's covariance is then ``A Q A^T`` as above, with ``dtheta`` the composed heading change.
  This is the same linear map as composing tangent covariances step by step,
  ``C' = Ad(d^-1) C Ad(d^-1)^T + A Q A^T`` (``A_{D d} F = Ad(d^-1) A_D`` and ``A_{D d} G = A_d``
  for the composer's Jacobians ``F``, ``G``), written once.
- **Range-bearing.** GTSAM's ``BearingRangeFactor2D`` orders its error (bearing, range); the front
  end orders covariances (range, bearing): :func:`range_bearing_noise` swaps them.

The Jacobians here are written out rather than taken from GTSAM factors because the belief
needs them at a pose that is not yet in the graph, for many candidates at once, without building
a factor and a ``Values`` container per candidate; the tests check each against GTSAM
(``AdjointMap``, ``Logmap``, ``retract``, ``BearingRangeFactor2D.linearize``) and against
finite differences.

References: Barfoot, *State Estimation for Robotics* (2017), sections 7.1.7-7.1.8 and 7.3
(perturbations and uncertainty on Lie groups); Sola, Deray & Atchuthan, "A micro Lie theory for
state estimation in robotics" (2018), section IV and appendix A (SE(2) adjoint, right Jacobians).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from twinslam.frontend.se2 import Pose2, rotation_matrix
from twinslam.frontend.types import FloatArray
from twinslam.graph.errors import GraphInputError


def to_gtsam(pose: Pose2) -> gtsam.Pose2:
    """Our :class:`Pose2` as a ``gtsam.Pose2``."""
    return gtsam.Pose2(pose.x, pose.y, pose.theta)


def from_gtsam(pose: gtsam.Pose2) -> Pose2:
    """A ``gtsam.Pose2`` as our :class:`Pose2`."""
    return Pose2(pose.x(), pose.y(), pose.theta())


def frame_matrix(theta: float) -> FloatArray:
    """``M = blkdiag(R(theta), 1)``: body tangent ``[vx, vy, omega]`` -> world ``[x, y, theta]``."""
    m = np.eye(3)
    m[:2, :2] = rotation_matrix(theta)
    return m


def tangent_to_world_cov(pose: Pose2, cov_tangent: FloatArray) -> FloatArray:
    """A GTSAM ``Pose2`` marginal (body-frame tangent at ``pose``) in the world frame.

    ``P_w = M P_b M^T`` with ``M = blkdiag(R(theta), 1)``.
    """
    m = frame_matrix(pose.theta)
    out: FloatArray = m @ cov_tangent @ m.T
    return 0.5 * (out + out.T)


def world_to_tangent_cov(pose: Pose2, cov_world: FloatArray) -> FloatArray:
    """A world-frame ``[x, y, theta]`` covariance at ``pose`` in GTSAM's body-frame tangent space.

    ``P_b = M^T P_w M`` with ``M = blkdiag(R(theta), 1)``.
    """
    m = frame_matrix(pose.theta)
    out: FloatArray = m.T @ cov_world @ m
    return 0.5 * (out + out.T)


def joint_frame_matrix(pose: Pose2, n_points: int) -> FloatArray:
    """``blkdiag(M, I_2n)``: maps a joint (pose, points) tangent covariance to the world frame.

    Point2 tangent vectors are already world-frame; only the pose block is rotated.
    """
    t = np.eye(3 + 2 * n_points)
    t[:3, :3] = frame_matrix(pose.theta)
    return t


def increment_tangent_cov(delta: Pose2, step_cov: FloatArray) -> FloatArray:
    """Covariance of a ``BetweenFactorPose2`` error for one odometry increment.

    ``step_cov`` is the covariance of additive noise on ``[dx, dy, dtheta]`` in the body frame at
    the start of the increment; the result is ``A Q A^T``, ``A = blkdiag(R(-dtheta), 1)``, the
    covariance of the tangent error at the end of the increment (module docstring).
    """
    a = frame_matrix(-delta.theta)
    out: FloatArray = a @ step_cov @ a.T
    return 0.5 * (out + out.T)


def adjoint(pose: Pose2) -> FloatArray:
    """GTSAM's ``Pose2.AdjointMap`` in the tangent order ``[vx, vy, omega]``.

    ``Ad(T) = [[R, (y, -x)^T], [0, 1]]``: ``T Exp(xi) T^-1 = Exp(Ad(T) xi)``.
    """
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    return np.array([[c, -s, pose.y], [s, c, -pose.x], [0.0, 0.0, 1.0]])


def floor_covariance(cov: FloatArray, floor: float) -> FloatArray:
    """``cov`` with its eigenvalues raised to at least ``floor`` (unchanged if already above).

    A singular increment covariance (one arc step of a differential drive has rank 2; a robot at
    rest has no sideways noise at all) is a hard constraint that a Gaussian noise model cannot
    express; flooring its null directions at a tiny variance keeps the factor well defined
    without changing any direction the model does describe.
    """
    w, u = np.linalg.eigh(cov)
    if w.min() >= floor:
        return cov
    out: FloatArray = (u * np.maximum(w, floor)) @ u.T
    return 0.5 * (out + out.T)


def range_bearing_noise(cov_range_bearing: FloatArray) -> gtsam.noiseModel.Base:
    """The GTSAM noise model of a ``BearingRangeFactor2D`` from a (range, bearing) covariance.

    GTSAM orders the error (bearing, range): the covariance is permuted accordingly.  A diagonal
    covariance gives a ``Diagonal`` model (cheaper whitening), else a full ``Gaussian``.
    """
    c = np.asarray(cov_range_bearing, dtype=np.float64)
    swapped = c[::-1, ::-1].copy()
    if swapped[0, 1] == 0.0 and swapped[1, 0] == 0.0:
        return gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(np.diag(swapped)))
    return gtsam.noiseModel.Gaussian.Covariance(swapped)


def robust(base: gtsam.noiseModel.Base, kernel: str, k: float) -> gtsam.noiseModel.Base:
    """Wrap ``base`` in a robust M-estimator (``"huber"`` or ``"cauchy"``; ``"none"`` keeps it).

    ``k`` is the kernel's threshold in whitened units (sigmas of the measurement).
    """
    if kernel == "none":
        return base
    if kernel == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), base)
    if kernel == "cauchy":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(k), base)
    raise GraphInputError(f"unknown robust kernel {kernel!r} (expected none, huber or cauchy)")


def range_bearing_jacobians(
    pose: Pose2, landmark: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted ``(range, bearing)`` of ``landmark`` from ``pose`` and its Jacobians.

    With ``d = R(theta)^T (l - t)`` (the landmark in the body frame), ``r = |d|``,
    ``b = atan2(d_y, d_x)``.  Jacobians are with respect to GTSAM's body-frame tangent of the
    pose (``X * Exp(xi)``: ``dd/dxi_xy = -I``, ``dd/dxi_theta = (d_y, -d_x)``) and to the
    world-frame landmark (``dd/dl = R^T``)::

        H_pose = [[-dx/r,    -dy/r,     0],        H_l = [[ dx/r,   dy/r  ],  R^T
                  [ dy/r^2,  -dx/r^2,  -1]]               [-dy/r^2, dx/r^2]]

    Rows are in the front end's (range, bearing) order.  Returns ``(z_hat, H_pose, H_l)``.
    """
    rt = rotation_matrix(pose.theta).T
    d = rt @ (np.asarray(landmark, dtype=np.float64) - pose.translation)
    dx, dy = float(d[0]), float(d[1])
    r2 = dx * dx + dy * dy
    r = math.sqrt(r2)
    z_hat = np.array([r, math.atan2(dy, dx)])
    dz_dd = np.array([[dx / r, dy / r], [-dy / r2, dx / r2]])
    h_pose = np.array([[-dx / r, -dy / r, 0.0], [dy / r2, -dx / r2, -1.0]])
    h_l: FloatArray = dz_dd @ rt
    return z_hat, h_pose, h_l


def range_bearing_jacobians_many(
    pose: Pose2, landmarks: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`range_bearing_jacobians` for ``(k, 2)`` landmarks at once.

    Returns ``z_hat (k, 2)``, ``H_pose (k, 2, 3)`` and ``H_l (k, 2, 2)``.
    """
    rt = rotation_matrix(pose.theta).T
    d = (np.asarray(landmarks, dtype=np.float64) - pose.translation) @ rt.T
    dx, dy = d[:, 0], d[:, 1]
    r2 = dx * dx + dy * dy
    r = np.sqrt(r2)
    k = len(d)
    z_hat = np.column_stack([r, np.arctan2(dy, dx)])
    dz_dd = np.empty((k, 2, 2))
    dz_dd[:, 0, 0], dz_dd[:, 0, 1] = dx / r, dy / r
    dz_dd[:, 1, 0], dz_dd[:, 1, 1] = -dy / r2, dx / r2
    h_pose = np.zeros((k, 2, 3))
    h_pose[:, :, :2] = -dz_dd
    h_pose[:, 1, 2] = -1.0
    h_l: FloatArray = dz_dd @ rt
    return z_hat, h_pose, h_l


def range_bearing_factor(
    pose_key: int,
    landmark_key: int,
    range_m: float,
    bearing_rad: float,
    cov: FloatArray,
    kernel: str = "none",
    k: float = 1.345,
) -> gtsam.BearingRangeFactor2D:
    """The factor of one range-bearing observation with its (range, bearing) covariance
    (:func:`range_bearing_noise`), optionally robust (:func:`robust`)."""
    noise = robust(range_bearing_noise(cov), kernel, k)
    return gtsam.BearingRangeFactor2D(
        pose_key, landmark_key, gtsam.Rot2(bearing_rad), range_m, noise
    )

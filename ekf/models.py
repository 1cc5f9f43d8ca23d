"""The EKF's motion and measurement models with their analytic Jacobians.

Frames and units: the robot pose ``x_r = (x, y, theta)`` is ``T_map_base`` (metres, radians);
landmarks ``m = (m_x, m_y)`` are points in the map frame (metres); observations
``z = (range_m, bearing_rad)`` are measured from the base frame origin, bearing from the base
x axis, counter-clockwise.  Reference: Thrun, Burgard & Fox, *Probabilistic Robotics*, sections
10.2 (EKF SLAM with known correspondences) and 10.3, written here for a body-frame odometry
increment instead of a velocity command.

Motion (composition on SE(2), the odometry increment ``u = (dx, dy, dtheta)`` is in the body
frame at the start of the step, with additive noise ``w ~ N(0, Sigma_u)`` on those components)::

    x' = x + cos(theta) dx - sin(theta) dy
    y' = y + sin(theta) dx + cos(theta) dy
    theta' = theta + dtheta

    F_x = d x' / d x_r = [[1, 0, -sin(theta) dx - cos(theta) dy],
                          [0, 1,  cos(theta) dx - sin(theta) dy],
                          [0, 0,  1]]
    F_u = d x' / d u   = [[R(theta), 0], [0, 1]]           Q = F_u Sigma_u F_u^T

Measurement, with ``d = m - (x, y)``, ``q = |d|^2``::

    h(x_r, m) = (sqrt(q), wrap(atan2(d_y, d_x) - theta))
    H_r = [[-d_x / r, -d_y / r,  0], [ d_y / q, -d_x / q, -1]]
    H_m = [[ d_x / r,  d_y / r],     [-d_y / q,  d_x / q]]

Inverse measurement (landmark initialisation), with ``phi = theta + bearing``::

    g(x_r, z) = (x + r cos(phi), y + r sin(phi))
    G_r = [[1, 0, -r sin(phi)], [0, 1, r cos(phi)]]
    G_z = [[cos(phi), -r sin(phi)], [sin(phi), r cos(phi)]]
"""

from __future__ import annotations

import math

import numpy as np

from twinslam.frontend.se2 import wrap_angle, wrap_angles
from twinslam.frontend.types import FloatArray

#: Squared distance below which a landmark counts as sitting on the robot: the bearing and its
#: Jacobian are undefined there, so ``q`` is clamped to this floor (1 micrometre squared).
MIN_SQUARED_RANGE_M2 = 1e-12


def motion(pose: FloatArray, delta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``pose (+) delta`` and its Jacobians ``(F_x, F_u)`` (see the module docstring)."""
    th = float(pose[2])
    dx, dy, dth = float(delta[0]), float(delta[1]), float(delta[2])
    c, s = math.cos(th), math.sin(th)
    new = np.array(
        [float(pose[0]) + c * dx - s * dy, float(pose[1]) + s * dx + c * dy, wrap_angle(th + dth)]
    )
    f_x = np.array([[1.0, 0.0, -s * dx - c * dy], [0.0, 1.0, c * dx - s * dy], [0.0, 0.0, 1.0]])
    f_u = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return new, f_x, f_u


def observe(pose: FloatArray, landmark: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted ``(range, bearing)`` of one landmark and the Jacobians ``(H_r, H_m)``."""
    dx = float(landmark[0]) - float(pose[0])
    dy = float(landmark[1]) - float(pose[1])
    q = max(dx * dx + dy * dy, MIN_SQUARED_RANGE_M2)
    r = math.sqrt(q)
    z = np.array([r, wrap_angle(math.atan2(dy, dx) - float(pose[2]))])
    h_r = np.array([[-dx / r, -dy / r, 0.0], [dy / q, -dx / q, -1.0]])
    h_m = np.array([[dx / r, dy / r], [-dy / q, dx / q]])
    return z, h_r, h_m


def observe_many(
    pose: FloatArray, landmarks: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Vectorised :func:`observe` for ``(m, 2)`` landmarks: ``z (m, 2)``, ``H_r (m, 2, 3)``,
    ``H_m (m, 2, 2)``."""
    d = landmarks - pose[:2]
    dx, dy = d[:, 0], d[:, 1]
    q = np.maximum(dx * dx + dy * dy, MIN_SQUARED_RANGE_M2)
    r = np.sqrt(q)
    m = len(landmarks)
    z = np.empty((m, 2))
    z[:, 0] = r
    z[:, 1] = wrap_angles(np.arctan2(dy, dx) - pose[2])
    h_m = np.empty((m, 2, 2))
    h_m[:, 0, 0] = dx / r
    h_m[:, 0, 1] = dy / r
    h_m[:, 1, 0] = -dy / q
    h_m[:, 1, 1] = dx / q
    h_r = np.zeros((m, 2, 3))
    h_r[:, :, :2] = -h_m
    h_r[:, 1, 2] = -1.0
    return z, h_r, h_m


def inverse_observe(
    pose: FloatArray, range_m: float, bearing_rad: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Map-frame landmark position from one observation and the Jacobians ``(G_r, G_z)``."""
    phi = float(pose[2]) + bearing_rad
    c, s = math.cos(phi), math.sin(phi)
    m = np.array([float(pose[0]) + range_m * c, float(pose[1]) + range_m * s])
    g_r = np.array([[1.0, 0.0, -range_m * s], [0.0, 1.0, range_m * c]])
    g_z = np.array([[c, -range_m * s], [s, range_m * c]])
    return m, g_r, g_z


def constrain_observability(
    h_r: FloatArray, h_m: FloatArray, robot_xy: FloatArray, landmarks: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The measurement Jacobians closest (Frobenius norm) to ``(H_r, H_m)`` that are blind to
    the three unobservable directions of planar SLAM: a translation of everything and a rotation
    about the origin, ``u = [-y_r, x_r, 1, -y_m, x_m]`` with ``(x_r, y_r) = robot_xy`` and
    ``(x_m, y_m)`` the landmark's row of ``landmarks``.  ``h_r (m, 2, 3)``, ``h_m (m, 2, 2)``,
    ``landmarks (m, 2)``; returns ``(H*_r, H*_m)``.

    Over the five columns ``H = [H_r, H_m]`` touches, ``H* = H (I - N (N^T N)^-1 N^T)`` with
    ``N = [t_x, t_y, u]`` (the observability-constrained update of Hesch, Kottas, Bowman &
    Roumeliotis, IEEE T-RO 30(1), 2014, for the planar case of Huang, Mourikis & Roumeliotis,
    IJRR 29(5), 2010).  A range-bearing Jacobian depends on the landmark-robot difference only,
    so ``H t_x = H t_y = 0`` already, and the projection reduces to the rank-1 correction along
    ``u``'s part orthogonal to the translations, ``w = u - [(u_0 + u_3) / 2, (u_1 + u_4) / 2,
    0, (u_0 + u_3) / 2, (u_1 + u_4) / 2]``: ``H* = H - (H w) w^T / |w|^2`` (exact; a test
    checks it against the full projection)."""
    e = landmarks - robot_xy  # (m, 2); w in terms of e = landmark - robot:
    ex, ey = 0.5 * e[:, 0], 0.5 * e[:, 1]
    w = np.column_stack([ey, -ex, np.ones(len(e)), -ey, ex])  # |w|^2 = 1 + |e|^2 / 2
    h = np.concatenate([h_r, h_m], axis=2)  # (m, 2, 5)
    hw = np.einsum("mij,mj->mi", h, w)
    h = h - hw[:, :, None] * (w / (1.0 + 0.5 * np.einsum("mj,mj->m", e, e))[:, None])[:, None, :]
    return h[:, :, :3], h[:, :, 3:]

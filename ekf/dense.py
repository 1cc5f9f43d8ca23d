"""The textbook dense EKF SLAM step, written with full n x n matrices.

This is the literal form of Thrun, Burgard & Fox, *Probabilistic Robotics*, table 10.1
(lines 5-6 and 17-18): ``P <- F P F^T + G Q G^T`` with ``F`` the (n x n) identity except its robot
block, and ``K = P H^T S^-1``, ``P <- (I - K H) P`` with ``H`` the dense 2 x n Jacobian.  It is
not used by :class:`twinslam.ekf.slam.EkfSlam`; it exists as an independent cross-check of the
structured implementation (tests compare the two to rounding) and as the naive baseline of the
benchmark.  Everything here costs O(n^3).
"""

from __future__ import annotations

import numpy as np

from twinslam.ekf import models
from twinslam.frontend.se2 import wrap_angle
from twinslam.frontend.types import FloatArray


def dense_predict(
    x: FloatArray, p: FloatArray, delta: FloatArray, cov_u: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """One prediction with dense ``F`` (n x n) and ``G`` (n x 3): returns new ``(x, P)``."""
    n = len(x)
    new, f_x, f_u = models.motion(x[:3], delta)
    f = np.eye(n)
    f[:3, :3] = f_x
    g = np.zeros((n, 3))
    g[:3, :3] = f_u
    x_out = x.copy()
    x_out[:3] = new
    p_out: FloatArray = f @ p @ f.T + g @ cov_u @ g.T
    return x_out, p_out


def dense_update(
    x: FloatArray,
    p: FloatArray,
    j: int,
    z: FloatArray,
    r: FloatArray,
    *,
    joseph: bool = False,
    robot_dim: int = 3,
) -> tuple[FloatArray, FloatArray]:
    """One range-bearing update of landmark ``j`` with a dense 2 x n ``H``.

    ``joseph=False``: ``P <- (I - K H) P``; ``joseph=True``:
    ``P <- (I - K H) P (I - K H)^T + K R K^T`` (Bucy & Joseph 1968), the reference form.
    ``robot_dim``: the entries of the robot block before the landmarks (the pose first; the
    measurement does not depend on the others, their columns of ``H`` are zero).
    """
    n = len(x)
    a = robot_dim + 2 * j
    zhat, h_r, h_m = models.observe(x[:3], x[a : a + 2])
    h = np.zeros((2, n))
    h[:, :3] = h_r
    h[:, a : a + 2] = h_m
    s = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(s)
    y = np.array([z[0] - zhat[0], wrap_angle(float(z[1] - zhat[1]))])
    x_out = x + k @ y
    x_out[2] = wrap_angle(float(x_out[2]))
    i_kh = np.eye(n) - k @ h
    p_out: FloatArray = i_kh @ p
    if joseph:
        p_out = p_out @ i_kh.T + k @ r @ k.T
    return x_out, p_out


def dense_add_landmark(
    x: FloatArray, p: FloatArray, z: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Augment the state with the inverse measurement model, written as one dense Jacobian:
    ``x_aug = [x; g(x_r, z)]``, ``P_aug = J P J^T + J_z R J_z^T`` with ``J = [I; G_r 0]``."""
    n = len(x)
    mean, g_r, g_z = models.inverse_observe(x[:3], float(z[0]), float(z[1]))
    jac = np.zeros((n + 2, n))
    jac[:n, :n] = np.eye(n)
    jac[n:, :3] = g_r
    jac_z = np.zeros((n + 2, 2))
    jac_z[n:, :] = g_z
    x_out = np.concatenate([x, mean])
    p_out: FloatArray = jac @ p @ jac.T + jac_z @ r @ jac_z.T
    return x_out, p_out

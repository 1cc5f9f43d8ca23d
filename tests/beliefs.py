"""Test helper: the :class:`LandmarkBelief` of an EKF-ordered joint Gaussian, to give the
association policies a belief with the cross terms of a real back end."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from twinslam.frontend.association import LandmarkBelief
from twinslam.frontend.errors import InputError
from twinslam.frontend.se2 import Pose2, wrap_angles
from twinslam.frontend.types import FloatArray, IntArray


def belief_from_state(
    pose: Pose2,
    landmark_ids: IntArray,
    positions: FloatArray,
    covariance: FloatArray,
) -> LandmarkBelief:
    """The :class:`LandmarkBelief` of a joint Gaussian over ``[x, y, theta, m1x, m1y, ...]``
    (world frame, EKF state order), for the range-bearing model
    ``h_j = (|m_j - t|, atan2(m_jy - y, m_jx - x) - theta)``.

    With ``d = m_j - t``, ``q = |d|^2``: ``dh/d(x, y, theta) = [[-dx, -dy, 0] / sqrt(q),
    [dy / q, -dx / q, -1]]`` and ``dh/dm_j = [[dx, dy] / sqrt(q), [-dy / q, dx / q]]``
    (Thrun, Burgard & Fox, *Probabilistic Robotics*, eq. 10.19-10.20 in this state order).
    ``joint_hph`` stacks those rows for the requested landmarks and returns ``H P H^T``.
    """
    ids = np.asarray(landmark_ids, dtype=np.int64)
    lm = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    m = len(ids)
    p = np.asarray(covariance, dtype=np.float64)
    if lm.shape != (m, 2) or p.shape != (3 + 2 * m, 3 + 2 * m):
        raise InputError(
            f"belief_from_state: {m} landmark ids need positions (m, 2) and a "
            f"({3 + 2 * m}, {3 + 2 * m}) covariance, got {lm.shape} and {p.shape}"
        )
    d = lm - pose.translation
    q = d[:, 0] ** 2 + d[:, 1] ** 2
    if (q <= 0).any():
        raise InputError("belief_from_state: a landmark coincides with the robot position")
    r = np.sqrt(q)
    predicted = np.column_stack([r, wrap_angles(np.arctan2(d[:, 1], d[:, 0]) - pose.theta)])
    jac = np.zeros((m, 2, 5))  # columns: x, y, theta, m_jx, m_jy
    jac[:, 0, 0], jac[:, 0, 1] = -d[:, 0] / r, -d[:, 1] / r
    jac[:, 1, 0], jac[:, 1, 1], jac[:, 1, 2] = d[:, 1] / q, -d[:, 0] / q, -1.0
    jac[:, :, 3:] = -jac[:, :, :2]
    cols = (
        np.stack([np.array([0, 1, 2, 3 + 2 * j, 4 + 2 * j]) for j in range(m)])
        if m
        else (np.zeros((0, 5), dtype=np.int64))
    )
    sub = p[cols[:, :, None], cols[:, None, :]] if m else np.zeros((0, 5, 5))
    hph = jac @ sub @ np.swapaxes(jac, 1, 2)

    def joint_hph(indices: Sequence[int]) -> FloatArray:
        idx = [int(j) for j in indices]
        h = np.zeros((2 * len(idx), 3 + 2 * m))
        for t, j in enumerate(idx):
            h[2 * t : 2 * t + 2, :3] = jac[j, :, :3]
            h[2 * t : 2 * t + 2, 3 + 2 * j : 5 + 2 * j] = jac[j, :, 3:]
        out: FloatArray = h @ p @ h.T
        return out

    return LandmarkBelief(pose, ids, lm, predicted, hph, joint_hph)

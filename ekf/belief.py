"""The EKF's map as an association policy sees it: predicted measurements and their covariances.

For every landmark ``j``, ``predicted[j] = h(mu_r, m_j)`` and ``hph[j] = H_j Sigma H_j^T`` from
the robot block, the robot-landmark cross block and the landmark's own block (the columns
``H_j`` touches: the pose, the landmark and, when the filter carries it, the range scale), with
the Jacobians the update will use (the filter's linearisation strategy,
:mod:`twinslam.ekf.linearisation`, and its range model, :mod:`twinslam.ekf.range_scale`).
``joint_hph`` stacks several landmarks with their cross terms, for a joint compatibility test
(Neira & Tardos, IEEE T-RA 17(6), 2001).  ``R`` is not included: the policy adds each
observation's own.  Cost O(m) for the per-landmark blocks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from twinslam.ekf import models
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.errors import EkfError
from twinslam.ekf.linearisation import Linearisation
from twinslam.ekf.range_scale import RangeModel
from twinslam.frontend.association import LandmarkBelief
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray, IntArray


def predicted_belief(
    st: StateGaussian,
    lin: Linearisation,
    range_model: RangeModel,
    pose: Pose2,
    ids: IntArray,
    kinds: IntArray | None,
    current: Callable[[], bool],
) -> LandmarkBelief:
    """The belief of the filter whose state is ``st`` (module docstring); ``current()`` says
    whether the filter is still where it was, which ``joint_hph`` requires."""
    m = st.landmarks
    x = st.mean
    positions = x[st.robot_dim :].reshape(m, 2).copy()
    z, h_r, h_m = models.observe_many(x[:3], positions)
    h_r, h_m = lin.measurements(x[:3], h_r, h_m)
    z, h_r, h_m, h_e = range_model.many(x, z, h_r, h_m)
    extra = list(range_model.columns)
    p_rr = st.robot_block()
    p_rm = st.robot_cross().reshape(m, 2, 3).transpose(0, 2, 1)  # (m, 3, 2), from P_mr
    p_mm = st.landmark_blocks()
    h_r_t = h_r.transpose(0, 2, 1)
    h_m_t = h_m.transpose(0, 2, 1)
    cross = h_r @ p_rm @ h_m_t
    hph = h_r @ p_rr @ h_r_t + cross + cross.transpose(0, 2, 1) + h_m @ p_mm @ h_m_t
    if extra:  # the range scale's terms: H_e P_ee H_e^T and its cross terms
        p_e = st.columns(extra)  # (n, e)
        h_e_t = h_e.transpose(0, 2, 1)
        p_me = p_e[st.robot_dim :].reshape(m, 2, len(extra))
        cross_e = (h_r @ p_e[:3] + h_m @ p_me) @ h_e_t
        hph += h_e @ p_e[extra] @ h_e_t + cross_e + cross_e.transpose(0, 2, 1)
    hph = 0.5 * (hph + hph.transpose(0, 2, 1))
    if m and not np.all(hph[:, (0, 1), (0, 1)] >= 0.0):
        # a broken covariance must stop the filter here: a policy would only see no match
        raise EkfError("the covariance is not positive semi-definite: a landmark's "
                       "predicted measurement has a negative variance")

    def joint_hph(indices: Sequence[int]) -> FloatArray:
        if not current():
            raise EkfError("joint_hph called on a belief the filter has moved past")
        idx = [int(i) for i in indices]
        for i in idx:
            if not 0 <= i < m:
                raise EkfError(f"joint_hph: landmark index {i} outside 0..{m - 1}")
        k = len(idx)
        cols = [0, 1, 2]
        h = np.zeros((2 * k, 3 + 2 * k + len(extra)))
        for row, i in enumerate(idx):
            cols += [st.offset(i), st.offset(i) + 1]
            h[2 * row : 2 * row + 2, :3] = h_r[i]
            h[2 * row : 2 * row + 2, 3 + 2 * row : 5 + 2 * row] = h_m[i]
            h[2 * row : 2 * row + 2, 3 + 2 * k :] = h_e[i]
        out: FloatArray = h @ st.block(cols + extra) @ h.T
        return 0.5 * (out + out.T)

    return LandmarkBelief(
        pose=pose,
        landmark_ids=ids,
        positions=positions,
        predicted=z,
        hph=hph,
        joint_hph=joint_hph,
        kinds=kinds,
    )

"""The candidate belief: the map as an association policy needs it, from iSAM2's marginals.

The graph associates with the same front-end policies as the EKF, fed with its own belief
(:class:`~twinslam.frontend.association.LandmarkBelief`).  For a new observation batch the
belief covers *candidate* landmarks only: those whose current estimate lies within a Euclidean
pre-gate of some observation's map-frame point (:class:`PreGate`), plus any landmark whose id
the sensor reports.

- One ``jointMarginalCovariance`` of the latest keyframe and the ``k`` candidates gives their
  joint covariance ``Sigma`` (body tangent for the pose).  GTSAM builds it from the Bayes
  tree's shortcuts (Kaess et al., "iSAM2", IJRR 2012); recovering the few covariances
  association needs from the square-root information is Kaess & Dellaert, "Covariance
  recovery from a square root information matrix for data association", RAS 57(12), 2009.
- The odometry since that keyframe is carried into it: ``Sigma <- T Sigma T^T + C`` with
  ``T = blkdiag(Ad(D^-1), I)`` and ``C`` the pending odometry's tangent covariance on the pose
  block (:class:`~twinslam.graph.keyframes.PendingOdometry`).
- ``hph_j = H_j Sigma H_j^T`` with the range-bearing Jacobians ``H_j = [H_pose | H_l]`` in the
  same chart (:func:`~twinslam.graph.noise.range_bearing_jacobians_many`); ``joint_hph`` stacks
  the rows of several candidates over the same ``Sigma``, cross terms included, as joint
  compatibility needs (Neira & Tardos, IEEE T-RA 17(6), 2001).

Cost per observation batch: one joint marginal over ``1 + k`` keys (cubic in ``k`` only for
the small dense joint, and cheaper than ``k`` separate pairwise joints), one marginal of the
last keyframe for the pre-gate's width (the root of the Bayes tree: cheap), one
``calculateEstimatePoint2`` per mapped landmark and vectorised ``2 x 5`` products.  It is
computed once per batch and shared by every observation of the batch and by ``joint_hph``.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L

from twinslam.frontend.association import LandmarkBelief
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import Decision, FloatArray, ObservationOutcome, Observations
from twinslam.graph.errors import GraphInputError
from twinslam.graph.keyframes import PendingOdometry
from twinslam.graph.noise import adjoint, range_bearing_jacobians_many


@dataclass(frozen=True)
class PreGate:
    """The Euclidean pre-gate of the candidates: ``gate_m`` widened by ``sigmas`` times the
    pose's own uncertainty (``GraphConfig.candidate_gate_m`` / ``candidate_sigmas``)."""

    gate_m: float
    sigmas: float

    def radius(
        self, isam: gtsam.ISAM2, last_key: int, pending: PendingOdometry, obs: Observations
    ) -> float:
        """``gate_m + sigmas (sigma_xy + r_max sigma_theta)``, with ``sigma_xy`` the largest
        position standard deviation of the current pose, ``sigma_theta`` its heading's and
        ``r_max`` the longest observed range."""
        cov = np.asarray(isam.marginalCovariance(last_key))
        _, cov = pending.carry(Pose2.identity(), cov)
        sigma_xy = math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2])[-1]), 0.0))
        sigma_th = math.sqrt(max(float(cov[2, 2]), 0.0))
        r_max = float(np.max(obs.range_m))
        return self.gate_m + self.sigmas * (sigma_xy + r_max * sigma_th)


def candidate_belief(
    isam: gtsam.ISAM2,
    landmark_ids: Sequence[int],
    last_key: int,
    pending: PendingOdometry,
    pose: Pose2,
    wanted_ids: Collection[int],
    obs: Observations | None = None,
    pre_gate: PreGate | None = None,
    merged: Collection[int] = (),
) -> LandmarkBelief:
    """The belief at ``pose`` (the last keyframe ``last_key`` followed by ``pending``) over
    the landmarks ``L(j)`` whose id ``landmark_ids[j]`` is in ``wanted_ids`` or, with ``obs``
    and ``pre_gate``, that pass the pre-gate (module docstring); never the indices ``merged``
    (copies merged into another landmark, :mod:`twinslam.graph.merging`)."""
    m = len(landmark_ids)
    positions = np.zeros((m, 2))
    for j in range(m):
        positions[j] = isam.calculateEstimatePoint2(L(j))
    mask = np.array([lid in wanted_ids for lid in landmark_ids], dtype=bool)
    if pre_gate is not None and obs is not None and m and len(obs):
        pts = pose.apply(obs.points())
        dist = np.linalg.norm(positions[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
        mask |= dist <= pre_gate.radius(isam, last_key, pending, obs)
    if merged:
        mask[list(merged)] = False
    cand = np.flatnonzero(mask)
    k = len(cand)
    ids = np.array([landmark_ids[int(j)] for j in cand], dtype=np.int64)
    if k == 0:
        return LandmarkBelief(
            pose, ids, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)), _no_joint
        )
    keys = [last_key] + [L(int(j)) for j in cand]
    sigma = np.asarray(isam.jointMarginalCovariance(keys).fullMatrix())
    if not pending.empty:
        t = np.eye(3 + 2 * k)
        t[:3, :3] = adjoint(pending.delta.inverse())
        sigma = t @ sigma @ t.T
        sigma[:3, :3] += pending.cov
    predicted, h_pose, h_l = range_bearing_jacobians_many(pose, positions[cand])
    rows = np.concatenate([h_pose, h_l], axis=2)  # (k, 2, 5): [H_pose | H_l]
    cols = np.zeros((k, 5), dtype=np.int64)
    cols[:, 1], cols[:, 2] = 1, 2
    cols[:, 3] = 3 + 2 * np.arange(k)
    cols[:, 4] = cols[:, 3] + 1
    blocks = sigma[cols[:, :, None], cols[:, None, :]]  # (k, 5, 5) joint of (pose, L_c)
    hph = np.einsum("kad,kde,kbe->kab", rows, blocks, rows)
    hph = 0.5 * (hph + np.swapaxes(hph, 1, 2))

    def joint_hph(indices: Sequence[int]) -> FloatArray:
        sel = list(indices)
        h = np.zeros((2 * len(sel), 3 + 2 * k))
        for r, c in enumerate(sel):
            h[2 * r : 2 * r + 2, :3] = h_pose[c]
            h[2 * r : 2 * r + 2, 3 + 2 * c : 5 + 2 * c] = h_l[c]
        out: FloatArray = h @ sigma @ h.T
        return 0.5 * (out + out.T)

    return LandmarkBelief(pose, ids, positions[cand], predicted, hph, joint_hph)


def matched_outcome(
    i: int, lid: int, obs: Observations, belief: LandmarkBelief | None
) -> ObservationOutcome:
    """A match's innovation ``y = z - h(x)`` (bearing wrapped), ``S = H Sigma H^T + R`` and
    ``d2 = y^T S^-1 y`` at the belief's point (only the decision where the belief lacks it)."""
    if belief is None:
        return ObservationOutcome(i, Decision.MATCHED, lid)
    where = np.flatnonzero(belief.landmark_ids == lid)
    if len(where) == 0:
        return ObservationOutcome(i, Decision.MATCHED, lid)
    c = int(where[0])
    z_hat = belief.predicted[c]
    y = np.array([obs.range_m[i] - z_hat[0], wrap_angle(float(obs.bearing_rad[i] - z_hat[1]))])
    s = belief.hph[c] + obs.cov[i]
    det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
    d2 = float((s[1, 1] * y[0] ** 2 - 2.0 * s[0, 1] * y[0] * y[1] + s[0, 0] * y[1] ** 2) / det)
    return ObservationOutcome(i, Decision.MATCHED, lid, y, s, d2)


def _no_joint(indices: Sequence[int]) -> FloatArray:
    """``joint_hph`` of an empty belief: only the empty selection exists."""
    if len(indices):
        raise GraphInputError(f"no landmark candidates to select {list(indices)} from")
    return np.zeros((0, 0))

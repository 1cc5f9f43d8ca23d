"""Reading a solution (iSAM2's or the batch smoother's) as front-end types.

GTSAM's ``Pose2`` marginals are in the body-frame tangent space; they are rotated to the world
frame (:func:`~twinslam.graph.noise.tangent_to_world_cov`) before they leave the graph.  The
current pose after the last keyframe is that keyframe carried through the pending odometry
(:meth:`~twinslam.graph.keyframes.PendingOdometry.carry`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray, IntArray, TrajectoryPoint
from twinslam.graph.keyframes import PendingOdometry
from twinslam.graph.noise import from_gtsam, tangent_to_world_cov


def read_landmarks(
    landmark_ids: Sequence[int],
    position: Callable[[int], FloatArray],
    covariance: Callable[[int], FloatArray],
) -> tuple[IntArray, FloatArray, FloatArray]:
    """``(ids, (m, 2) positions, (m, 2, 2) covariances)`` of ``L(j)``, ``j < m``."""
    m = len(landmark_ids)
    ids = np.array(landmark_ids, dtype=np.int64)
    points = np.zeros((m, 2))
    covs = np.zeros((m, 2, 2))
    for j in range(m):
        points[j] = position(j)
        covs[j] = covariance(j)
    return ids, points, covs


def read_trajectory(
    values: gtsam.Values,
    covariance: Callable[[int], FloatArray],
    stamps: Sequence[int | None],
    latest: Pose2,
    pending: PendingOdometry,
    odom_stamp_ns: int | None,
) -> list[TrajectoryPoint]:
    """Every keyframe ``X(i)`` at ``stamps[i]`` with its world-frame covariance, and the current
    pose if odometry arrived after the last keyframe."""
    out: list[TrajectoryPoint] = []
    last_cov = np.zeros((3, 3))
    pose = latest
    for i, stamp in enumerate(stamps):
        pose = from_gtsam(values.atPose2(X(i)))
        last_cov = covariance(X(i))
        out.append(
            TrajectoryPoint(
                stamp if stamp is not None else 0, pose, tangent_to_world_cov(pose, last_cov)
            )
        )
    if not pending.empty and odom_stamp_ns is not None:
        cur, cov = pending.carry(pose, last_cov)
        out.append(TrajectoryPoint(odom_stamp_ns, cur, tangent_to_world_cov(cur, cov)))
    return out

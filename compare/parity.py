"""Parity: how far two back ends' final beliefs lie apart, in metres and in their own sigmas.

For the final poses, ``d = [dx, dy, wrap(dtheta)]`` (second minus first, map frame) and the
Mahalanobis distances ``sqrt(d^T P_a^-1 d)`` under each estimator's own pose covariance.  For the
maps, landmarks are paired by id where both back ends share ids (known or shared association)
and otherwise by Hungarian assignment on distance with a gate; per pair the distance [m] and
``sqrt(d^T P^-1 d)`` under each one's landmark covariance.  With known association and low
noise these stay a small fraction of a sigma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from twinslam.frontend.se2 import wrap_angle
from twinslam.frontend.types import Estimate, FloatArray


@dataclass(frozen=True)
class Parity:
    """Differences between estimators ``a`` and ``b`` (``b`` minus ``a``)."""

    a: str
    b: str
    final_position_diff_m: float
    final_heading_diff_rad: float
    final_pose_diff_sigma_a: float | None
    final_pose_diff_sigma_b: float | None
    landmarks_paired: int
    paired_by: str
    landmark_diff_rms_m: float | None
    landmark_diff_max_m: float | None
    landmark_diff_rms_sigma_a: float | None
    landmark_diff_rms_sigma_b: float | None


def _mahalanobis(d: FloatArray, cov: FloatArray) -> float | None:
    try:
        value = float(d @ np.linalg.solve(cov, d))
    except np.linalg.LinAlgError:
        return None
    return math.sqrt(value) if math.isfinite(value) and value >= 0 else None


def _rms(values: list[float | None]) -> float | None:
    finite = [v for v in values if v is not None]
    if not finite or len(finite) != len(values):
        return None
    return float(np.sqrt(np.mean(np.square(finite))))


def landmark_pairs(a: Estimate, b: Estimate, gate_m: float) -> tuple[list[tuple[int, int]], str]:
    """Index pairs ``(i in a, j in b)`` of the same landmark and how they were paired."""
    if len(a.landmark_ids) == 0 or len(b.landmark_ids) == 0:
        return [], "none"
    index_b = {int(k): j for j, k in enumerate(b.landmark_ids)}
    by_id = [(i, index_b[int(k)]) for i, k in enumerate(a.landmark_ids) if int(k) in index_b]
    if len(by_id) >= min(len(a.landmark_ids), len(b.landmark_ids)):
        close = [
            p for p in by_id if np.linalg.norm(a.landmarks[p[0]] - b.landmarks[p[1]]) <= gate_m
        ]
        if len(close) == len(by_id):
            return by_id, "id"
    dist = np.linalg.norm(a.landmarks[:, None, :] - b.landmarks[None, :, :], axis=2)
    big = gate_m * (len(dist) + len(dist[0])) + 1.0
    rows, cols = linear_sum_assignment(np.where(dist <= gate_m, dist, big))
    pairs = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if dist[r, c] <= gate_m]
    return pairs, "nearest"


def parity(a_name: str, a: Estimate, b_name: str, b: Estimate, *, gate_m: float = 0.3) -> Parity:
    """Final pose and landmark differences of ``b`` against ``a``."""
    d = np.array(
        [b.pose.x - a.pose.x, b.pose.y - a.pose.y, wrap_angle(b.pose.theta - a.pose.theta)]
    )
    pairs, how = landmark_pairs(a, b, gate_m)
    dist: list[float] = []
    sig_a: list[float | None] = []
    sig_b: list[float | None] = []
    for i, j in pairs:
        dl = b.landmarks[j] - a.landmarks[i]
        dist.append(float(np.linalg.norm(dl)))
        sig_a.append(_mahalanobis(dl, a.landmark_covs[i]))
        sig_b.append(_mahalanobis(dl, b.landmark_covs[j]))
    return Parity(
        a=a_name,
        b=b_name,
        final_position_diff_m=float(math.hypot(d[0], d[1])),
        final_heading_diff_rad=float(d[2]),
        final_pose_diff_sigma_a=_mahalanobis(d, a.pose_cov),
        final_pose_diff_sigma_b=_mahalanobis(d, b.pose_cov),
        landmarks_paired=len(pairs),
        paired_by=how,
        landmark_diff_rms_m=float(np.sqrt(np.mean(np.square(dist)))) if dist else None,
        landmark_diff_max_m=max(dist) if dist else None,
        landmark_diff_rms_sigma_a=_rms(sig_a),
        landmark_diff_rms_sigma_b=_rms(sig_b),
    )

"""Gates on the Mahalanobis distance, and the checks and decisions every policy shares.

An observation ``z_i`` and a landmark ``j`` with predicted measurement ``h_j`` give the
innovation ``y_ij = z_i - h_j`` (bearing wrapped), its covariance ``S_ij = H_j P H_j^T + R_i``
and the squared Mahalanobis distance ``d2_ij = y_ij^T S_ij^-1 y_ij``, chi-square distributed
with 2 degrees of freedom for a correct pairing.  A *validation gate* keeps the pairings with
``d2`` below a threshold (Bar-Shalom & Fortmann, *Tracking and Data Association*, Academic Press,
1988, the validation region); the joint test of ``n`` pairings uses the chi-square quantile with
``2 n`` degrees of freedom (:func:`joint_gates`).

Two gates decide what an observation left unmatched is (:func:`unmatched`): beyond the upper
gate ``new_gate_d2`` of every landmark it is a new landmark, between the gates it is rejected
(no update), since it may be a mapped landmark seen with a larger error than its covariance says.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.stats import chi2

from twinslam.frontend.association.belief import LandmarkBelief
from twinslam.frontend.errors import InputError
from twinslam.frontend.types import Association, Decision, FloatArray, Observations

#: Cost of a gated-out pair in the assignment problem: larger than any sum of gated distances.
INFEASIBLE = 1e12


@lru_cache(maxsize=64)
def joint_gates(confidence: float, levels: int) -> tuple[float, ...]:
    """The chi-square gates of hypotheses with 1..``levels`` pairings (2 dof each),
    ``chi2.ppf(confidence, 2 n)``, cached: ``chi2.ppf`` costs more than a small frame's whole
    joint compatibility search."""
    return tuple(float(g) for g in chi2.ppf(confidence, 2 * np.arange(1, levels + 1)))


def check_belief(belief: LandmarkBelief) -> None:
    """Shapes ``positions (m, 2)``, ``predicted (m, 2)``, ``hph (m, 2, 2)``; finite values."""
    m = len(belief.landmark_ids)
    shapes = (np.shape(belief.positions), np.shape(belief.predicted), np.shape(belief.hph))
    if shapes != ((m, 2), (m, 2), (m, 2, 2)):
        raise InputError(
            f"landmark belief: expected positions (m, 2), predicted (m, 2), hph (m, 2, 2) for "
            f"m = {m} landmarks, got shapes {shapes}"
        )
    if not (np.isfinite(belief.predicted).all() and np.isfinite(belief.hph).all()):
        raise InputError("landmark belief: predicted and hph must be finite")


def trivial(observations: Observations, belief: LandmarkBelief) -> list[Association] | None:
    """Validate the inputs; the decisions where there is nothing to choose (no observation, or
    an empty map: every observation is new), else ``None``."""
    observations.validate(error=InputError)
    check_belief(belief)
    if len(observations) == 0:
        return []
    if len(belief) == 0:
        return [Association(i, Decision.NEW, None) for i in range(len(observations))]
    return None


def unmatched(d2_row: FloatArray, new_gate_d2: float) -> tuple[Decision, float | None]:
    """An unmatched observation: ``NEW`` when beyond the upper gate of every landmark, else
    ``REJECTED``; with the least ``d2`` (``None`` for an empty map)."""
    if d2_row.size == 0:
        return Decision.NEW, None
    best = float(np.min(d2_row))
    return (Decision.NEW if best > new_gate_d2 else Decision.REJECTED), best


def decisions(
    matched: dict[int, int], d2: FloatArray, belief: LandmarkBelief, new_gate_d2: float
) -> list[Association]:
    """One association per observation row of ``d2``: the ``matched`` landmark index where it
    has one, otherwise ``NEW`` or ``REJECTED`` by :func:`unmatched`."""
    out = []
    for i in range(d2.shape[0]):
        if i in matched:
            j = matched[i]
            landmark = int(belief.landmark_ids[j])
            out.append(Association(i, Decision.MATCHED, landmark, float(d2[i, j])))
        else:
            decision, best = unmatched(d2[i], new_gate_d2)
            out.append(Association(i, decision, None, best))
    return out

"""Held observations: what the association policy rejected online, offered again to the batch
smoother.

Online, a policy rejects an observation it cannot place safely: between the gates of a landmark,
or compatible with two neighbours that the pose's uncertainty at that moment cannot tell apart.
With unknown association among clustered landmarks that can be a large share.  At the end of the
run the smoother knows every pose far better than the policy did when the observation arrived:
an observation the policy could not place then may fit exactly one landmark now.  Leaving it out
costs the smoother information that known association gets; taking it blindly would bring back
the mistakes the policy avoided.  So each held observation gets the policy's own tests again, at
the batch solution:

- candidates: the landmarks within ``pre_gate_m`` of the observation's map-frame point;
- ``d2_j = y_j^T S_j^-1 y_j`` with ``S_j = H_j Sigma_j H_j^T + R``, where ``Sigma_j`` is the joint
  marginal of the keyframe pose and landmark ``j`` (body tangent for the pose, from
  ``gtsam.Marginals``): the relative uncertainty, not the absolute one (which carries the whole
  map's unobservable drift and would make every neighbour compatible).  ``R`` is one
  measurement's own spread (:meth:`~twinslam.frontend.types.Observations.one_measurement_cov`):
  a factor's covariance may be inflated beyond it, because errors correlated over successive
  sightings must not count as independent information, while the test asks how far this one
  measurement lies from a landmark, which its own spread answers
  (:class:`~twinslam.frontend.noise.RangeBearingNoise`);
- the observation is given to the best candidate when ``d2 < gate_d2`` and every other
  candidate is worse by at least ``margin_d2`` (a neighbour within the margin: still ambiguous,
  left out), and no other observation of its frame was given to, or matched, that landmark.

The new factors are added and the graph solved again; with
``GraphConfig.batch_reassociation_rounds`` above 1 the test is repeated on what is still held
(the solution moved), until nothing more is placed or the rounds are used up.  Observations
the policy made ``NEW`` are not revisited.  Written here because GTSAM has no data
association; the marginals and solves are GTSAM's.  The test is the individual-compatibility
test of Neira & Tardos ("Data association in stochastic mapping using the joint compatibility
test", IEEE T-RA 17(6), 2001) with a margin against the nearest rival, made at the smoothed
estimate instead of the online one.

**Matches judged again** (``GraphConfig.batch_recheck_matches``).  The policy matched an
observation when it fitted a landmark at the pose it knew then; a held one is placed only when
it fits one landmark better than every other by the margin at the solution.  With the re-check
the matches get that same test, at the first solution, before anything is placed: a match
whose own landmark is not the clear best there (a neighbour within the margin, or a better
one, or its own beyond the gate) is taken out of the graph, which is solved again, and joins
the held observations.  Each observation the smoother keeps has then passed one test, at one
estimate, whichever way the policy decided online.  Its own factor is in the solution it is
judged at, which favours keeping it.
"""

from __future__ import annotations

from collections.abc import Mapping, Set
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L

from twinslam.frontend.se2 import wrap_angle
from twinslam.frontend.types import FloatArray
from twinslam.graph.noise import from_gtsam, range_bearing_jacobians_many


@dataclass(frozen=True)
class HeldObservation:
    """One observation the smoother revisits: where it came from and what it measured.

    ``cov`` is its factor's (range, bearing) covariance, ``single_cov`` one measurement's own
    spread, which the test takes (the module docstring).
    """

    stamp_ns: int
    index: int  #: its row in the frame's Observations
    frame: int  #: the update (frame) it belongs to
    pose_key: int
    range_m: float
    bearing_rad: float
    cov: FloatArray
    single_cov: FloatArray


@dataclass(frozen=True)
class FitCriteria:
    """The module docstring's test: match gate and margin over every other landmark (squared
    Mahalanobis distances), and the Euclidean pre-gate of the candidates (metres)."""

    gate_d2: float
    margin_d2: float
    pre_gate_m: float


def place(
    held: list[HeldObservation],
    values: gtsam.Values,
    marginals: gtsam.Marginals,
    landmarks: list[int],
    claimed: Mapping[int, Set[int]],
    criteria: FitCriteria,
) -> dict[int, int]:
    """One round of the module docstring's test: ``{position in held: landmark index}``.

    ``landmarks`` are the landmark indices ``j`` (variables ``L(j)``) that may take
    observations; ``claimed[frame]`` the landmark indices already observed in that frame.
    """
    best = _fits(held, values, marginals, landmarks, criteria)
    # one observation per landmark and frame: a landmark the frame already saw is taken, and
    # of two held observations of one frame wanting one landmark the closer gets it
    taken: dict[tuple[int, int], tuple[float, int]] = {}
    for h, (d2_h, j) in best.items():
        frame = held[h].frame
        if j in claimed.get(frame, ()):
            continue
        other = taken.get((frame, j))
        if other is None or d2_h < other[0]:
            taken[(frame, j)] = (d2_h, h)
    return {h: j for (_, j), (_, h) in taken.items()}


def unmatch(
    matches: list[tuple[HeldObservation, int]],
    values: gtsam.Values,
    marginals: gtsam.Marginals,
    landmarks: list[int],
    criteria: FitCriteria,
) -> list[int]:
    """The positions in ``matches`` (observation, its landmark index) whose observation does not
    pass the module docstring's test for its own landmark at this solution ("Matches judged
    again"): another landmark fits within the margin, or better, or its own is beyond the
    gate."""
    seen = [o for o, _ in matches]
    fits = _fits(seen, values, marginals, landmarks, criteria)
    return [m for m, (_, j) in enumerate(matches) if fits.get(m, (0.0, -1))[1] != j]


def _fits(
    held: list[HeldObservation],
    values: gtsam.Values,
    marginals: gtsam.Marginals,
    landmarks: list[int],
    criteria: FitCriteria,
) -> dict[int, tuple[float, int]]:
    """``{position: (d2, landmark index)}`` of the observations whose best landmark is within
    the gate and beats every other by the margin."""
    if not held or not landmarks:
        return {}
    points = np.array([np.asarray(values.atPoint2(L(j))) for j in landmarks])
    best: dict[int, tuple[float, int]] = {}  # held position -> (d2, landmark index)
    for h, obs in enumerate(held):
        pose = from_gtsam(values.atPose2(obs.pose_key))
        seen = pose.apply(
            np.array([obs.range_m * np.cos(obs.bearing_rad), obs.range_m * np.sin(obs.bearing_rad)])
        )
        near = np.flatnonzero(np.hypot(*(points - seen).T) <= criteria.pre_gate_m)
        if len(near) == 0:
            continue
        keys = [obs.pose_key] + [L(landmarks[c]) for c in near]
        joint = marginals.jointMarginalCovariance(keys)
        z_hat, h_pose, h_l = range_bearing_jacobians_many(pose, points[near])
        d2 = np.empty(len(near))
        for t, c in enumerate(near):
            lk = L(landmarks[c])
            sigma = np.block(
                [
                    [joint.at(obs.pose_key, obs.pose_key), joint.at(obs.pose_key, lk)],
                    [joint.at(lk, obs.pose_key), joint.at(lk, lk)],
                ]
            )
            jac = np.hstack([h_pose[t], h_l[t]])
            s = jac @ sigma @ jac.T + obs.single_cov
            y = np.array([obs.range_m - z_hat[t, 0], wrap_angle(obs.bearing_rad - z_hat[t, 1])])
            d2[t] = float(y @ np.linalg.solve(s, y))
        order = np.argsort(d2)
        first = float(d2[order[0]])
        if first >= criteria.gate_d2:
            continue
        if len(order) > 1 and float(d2[order[1]]) - first < criteria.margin_d2:
            continue
        best[h] = (first, landmarks[int(near[order[0]])])
    return best

"""Policies that decide each observation from its own distances: known ids (optionally gated),
Euclidean nearest neighbour, and Mahalanobis gates with a one-to-one assignment."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import linear_sum_assignment

from twinslam.frontend.association.belief import LandmarkBelief, innovations, same_kind
from twinslam.frontend.association.gates import INFEASIBLE, check_belief, decisions, trivial
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.types import Association, Decision, Observations

if TYPE_CHECKING:
    from twinslam.frontend.association.config import AssociationConfig


class KnownPolicy:
    """Known association: the landmark ids the sensor reports (simulated sensors, barcoded
    landmarks).

    ``MATCHED`` when the id is already in the belief, ``NEW`` with that id otherwise.
    Observations without ids, or with one id twice in a scan, raise :class:`InputError`.
    """

    name = "known"

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        observations.validate(error=InputError)
        if observations.ids is None:
            raise InputError(
                f"observations at {observations.stamp_ns} ns carry no landmark ids: the 'known' "
                f"association policy needs a sensor that reports them (choose nearest, "
                f"mahalanobis or jcbb)"
            )
        ids = np.asarray(observations.ids, dtype=np.int64)
        uniq, counts = np.unique(ids, return_counts=True)
        if (counts > 1).any():
            raise InputError(
                f"observations at {observations.stamp_ns} ns: landmark id "
                f"{int(uniq[counts > 1][0])} is reported twice in one scan"
            )
        known = {int(i) for i in belief.landmark_ids}
        return [
            Association(i, Decision.MATCHED if int(lid) in known else Decision.NEW, int(lid))
            for i, lid in enumerate(ids)
        ]


class GatedKnownPolicy:
    """Known association with a Mahalanobis gate against misread ids (``known_gate_d2``).

    Each ``MATCHED`` decision of :class:`KnownPolicy` is checked: with ``d2 = y^T S^-1 y`` of
    the observation against the landmark its id names, ``d2 > known_gate_d2`` makes it
    ``REJECTED`` (the validation gate, :mod:`~twinslam.frontend.association.gates`).  ``NEW``
    decisions (a first sighting) pass.  ``distance`` of a checked decision is that ``d2``.
    It is the default known association (``known_gate_d2 = 100``): it guards against a sensor
    whose ids are sometimes wrong, such as a camera reading barcodes, and keeps an innovation
    that the estimator's models cannot explain out of the estimate, reported as ``REJECTED``.
    """

    name = "known"

    def __init__(self, config: AssociationConfig) -> None:
        if config.known_gate_d2 is None:
            raise ConfigError("GatedKnownPolicy needs AssociationConfig.known_gate_d2")
        self.config = config
        self.gate_d2: float = config.known_gate_d2
        self._known = KnownPolicy()

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        chosen = self._known.associate(observations, belief)
        if len(belief) == 0:
            return chosen
        d2 = innovations(observations, belief).d2
        column = {int(lid): j for j, lid in enumerate(belief.landmark_ids)}
        out = []
        for a in chosen:
            if a.decision is Decision.MATCHED and a.landmark_id is not None:
                dist = float(d2[a.index, column[a.landmark_id]])
                decision = Decision.MATCHED if dist <= self.gate_d2 else Decision.REJECTED
                a = Association(a.index, decision, a.landmark_id, dist)
            out.append(a)
        return out


class NearestPolicy:
    """Euclidean nearest neighbour in the map frame (``nearest_max_distance_m``).

    Each observation ``(r, b)`` is projected with the belief's pose,
    ``p = T_map_base (r cos b, r sin b)``, and compared with every landmark estimate; the nearest
    one within ``nearest_max_distance_m`` is a match, otherwise the observation is a new
    landmark; landmarks of another kind are not candidates.  Observations are decided
    independently (two may match one landmark);
    ``distance`` is the nearest distance in metres.
    """

    name = "nearest"

    def __init__(self, config: AssociationConfig) -> None:
        self.config = config

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        observations.validate(error=InputError)
        check_belief(belief)
        if len(observations) == 0:
            return []
        pts = belief.pose.apply(observations.points())
        if len(belief) == 0:
            return [Association(i, Decision.NEW, None) for i in range(len(observations))]
        diff = pts[:, None, :] - belief.positions[None, :, :]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        same = same_kind(observations, belief)
        if same is not None:
            dist = np.where(same, dist, np.inf)
        nearest = np.argmin(dist, axis=1)
        limit = self.config.nearest_max_distance_m
        out = []
        for i, j in enumerate(nearest):
            d = float(dist[i, j])
            if d <= limit:
                out.append(Association(i, Decision.MATCHED, int(belief.landmark_ids[j]), d))
            else:
                out.append(Association(i, Decision.NEW, None, d))
        return out


class MahalanobisPolicy:
    """Mahalanobis gating with a lower and an upper gate (``match_gate_d2``, ``new_gate_d2``).

    For observation ``i`` and landmark ``j``: ``y_ij = z_i - h_j`` (bearing wrapped),
    ``S_ij = H_j P H_j^T + R_i`` (``R_i`` the observation's own covariance) and
    ``d2_ij = y_ij^T S_ij^-1 y_ij``.  Pairs with ``d2 < match_gate_d2`` are candidates; the
    matches are the one-to-one assignment (each observation to at most one landmark and each
    landmark to at most one observation per scan) with the most matches and, among those, the
    least total ``d2`` (a global nearest neighbour): ``scipy.optimize.linear_sum_assignment`` on
    the gated cost.  An observation left unmatched is ``NEW`` if ``d2 > new_gate_d2`` for every
    landmark, and ``REJECTED`` (no update) otherwise.  ``distance`` is the squared distance used.
    """

    name = "mahalanobis"

    def __init__(self, config: AssociationConfig) -> None:
        self.config = config

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        chosen = trivial(observations, belief)
        if chosen is not None:
            return chosen
        d2 = innovations(observations, belief).d2
        gated = d2 < self.config.match_gate_d2
        matched: dict[int, int] = {}
        if gated.any():
            cost = np.where(gated, d2, INFEASIBLE)
            rows, cols = linear_sum_assignment(cost)
            matched = {int(r): int(c) for r, c in zip(rows, cols, strict=True) if gated[r, c]}
        return decisions(matched, d2, belief, self.config.new_gate_d2)

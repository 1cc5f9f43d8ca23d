"""Careful rules around an association policy, for real data with unknown association.

:class:`TentativePolicy` wraps a policy (``mahalanobis`` or ``jcbb``) with five rules, set by
:class:`~twinslam.frontend.association.config.CarefulConfig`: an ambiguity test between close
landmarks, landmarks seen side by side in one frame, tentative landmarks confirmed by repeated
sightings, a rigid-geometry check of one frame's matches, and no new landmark next to a mapped
one.  :func:`~twinslam.frontend.association.config.make_policy` builds it when
``careful.enabled``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from twinslam.frontend.association.belief import AssociationPolicy, LandmarkBelief, innovations
from twinslam.frontend.se2 import wrap_angles
from twinslam.frontend.types import Association, Decision, FloatArray, Observations

if TYPE_CHECKING:
    from twinslam.frontend.association.config import AssociationConfig, CarefulConfig


@dataclass
class _Candidate:
    """A landmark seen but not yet in the map: mean map-frame point, sightings, last stamp."""

    point: FloatArray
    sightings: int
    last_ns: int


class TentativePolicy:
    """An association policy wrapped with five rules for real data (unknown association).

    The settings are ``config.careful``
    (:class:`~twinslam.frontend.association.config.CarefulConfig`) and the gates
    ``config.match_gate_d2`` and ``config.new_gate_d2``.  The inner policy (``mahalanobis`` or
    ``jcbb``) decides first; then, per observation ``i``:

    1. **Ambiguity** (a one-to-one variant of the ratio test of Lowe, "Distinctive image
       features from scale-invariant keypoints", IJCV 60(2), 2004): a ``MATCHED`` ``i -> j`` is
       ``REJECTED`` when another landmark ``j'`` that no observation of this batch was matched
       to is also compatible (``d2_ij' < match_gate_d2``), not clearly worse
       (``d2_ij' - d2_ij < ambiguity_margin_d2``) and stands within ``ambiguity_radius_m`` of
       ``j`` in the map.  Two landmarks standing close together and seen from afar can then not
       trade observations; an observation of one of them is used once the geometry tells them
       apart.  (Landmarks far apart that are compatible only because the pose is uncertain are
       left to the inner policy: rejecting those would starve the filter of the very updates
       that shrink that uncertainty.)
    2. **Side by side**: an observation the inner policy left unmatched (``REJECTED``) whose
       most compatible landmark was matched to another observation ``i'`` of the same batch is
       a different landmark when ``i`` and ``i'`` differ by more than noise *relative to each
       other*: ``(z_i - z_i')^T (R_i + R_i')^-1 (z_i - z_i') > distinct_d2`` with the *per-frame*
       ``R`` (``frame_range_std_per_m``, ``frame_bearing_std_rad``; the pose error, common to
       both, cancels), and when it is beyond ``new_gate_d2`` of every landmark no observation
       of the batch claimed (else it may be one of those, seen with a pose error).  It becomes
       a candidate as in rule 3.
    3. **Tentative landmarks**: an observation that would be ``NEW`` is projected into the map
       frame with the belief's pose and joins the nearest candidate within
       ``candidate_radius_m + 3 sqrt(R_rr + r^2 R_bb)`` (three times the observation's own
       spread in the map frame) or starts one.  Only when a candidate has been seen
       ``confirmations`` times, each sighting within ``window_s`` of the one before, is the
       observation handed on as ``NEW``; until then it is ``REJECTED``.  A single outlier, or a
       landmark's image in a moment of a large pose error, is then not added to the map.
    4. **Rigid consistency** (:meth:`_rigid_check`): the matches of one batch must reproduce the
       distances between their landmarks in the map, which no pose error changes.  A jointly
       compatible but wrong hypothesis -- possible when the pose is so uncertain that a whole
       constellation fits elsewhere -- is cut back to the matches that agree.
    5. **No new landmark next to a mapped one** (``new_min_distance_m``, off at 0): an
       observation the inner policy would make ``NEW`` is ``REJECTED`` when, placed with the
       belief's pose, it lands within ``new_min_distance_m`` of a mapped landmark.  Where the
       landmarks stand in clusters with a known gap between them, a point that close belongs to
       that landmark's cluster: either it is that landmark, seen with a pose error the
       covariance under-states (a landmark mapped twice), or a neighbour, which rule 2 creates
       when both are seen in one frame.  Rule 2's new landmarks are exempt.

    ``distance`` keeps the inner policy's value.  The candidates are this object's state: use one
    policy object per run.
    """

    def __init__(self, inner: AssociationPolicy, config: AssociationConfig) -> None:
        self.inner = inner
        self.name = inner.name
        self.config = config
        self.careful: CarefulConfig = config.careful
        self.frame_range_std_per_m, self.frame_bearing_std_rad = config.careful.frame_noise()
        self.window_ns = int(config.careful.window_s * 1e9)
        self._candidates: list[_Candidate] = []

    @property
    def candidates(self) -> int:
        """Tentative landmarks currently held."""
        return len(self._candidates)

    def _distinct(self, obs: Observations, i: int, k: int) -> bool:
        """Rule 2's test of observations ``i`` and ``k`` against the per-frame noise."""
        dr = float(obs.range_m[i] - obs.range_m[k])
        db = float(wrap_angles(np.array([obs.bearing_rad[i] - obs.bearing_rad[k]]))[0])
        ri, rk = float(obs.range_m[i]), float(obs.range_m[k])
        vr = self.frame_range_std_per_m**2 * (ri * ri + rk * rk)
        vb = 2.0 * self.frame_bearing_std_rad**2
        return bool(dr * dr / vr + db * db / vb > self.careful.distinct_d2)

    def _near_mapped(self, obs: Observations, belief: LandmarkBelief, i: int) -> bool:
        """Whether observation ``i``, placed with the belief's pose, lands within
        ``new_min_distance_m`` of a mapped landmark."""
        if self.careful.new_min_distance_m <= 0.0 or len(belief) == 0:
            return False
        p = belief.pose.apply(obs.points()[i])
        return bool(np.min(np.hypot(*(belief.positions - p).T)) < self.careful.new_min_distance_m)

    def _rigid_check(
        self, obs: Observations, belief: LandmarkBelief, decided: list[Association]
    ) -> list[Association]:
        """Rule 4: the matches of one batch must agree with the map's own geometry.

        For two matched observations ``i -> j``, ``k -> l``, the distance between the observed
        points in the robot frame, ``|p_i - p_k|``, and the distance between the mapped landmarks,
        ``|m_j - m_l|``, are both independent of the pose; they must agree within
        ``rigid_tolerance_m + rigid_tolerance_per_m (r_i + r_k)``.  While some pairs disagree,
        the match in the most disagreeing pairs (ties: the larger ``d2``) is ``REJECTED``.
        """
        idx = [
            t
            for t, a in enumerate(decided)
            if a.decision is Decision.MATCHED and a.landmark_id is not None
        ]
        if len(idx) < 2:
            return decided
        column = {int(lid): j for j, lid in enumerate(belief.landmark_ids)}
        rows = [decided[t].index for t in idx]
        pts = obs.points()[rows]
        maps = belief.positions[[column[int(decided[t].landmark_id or 0)] for t in idx]]
        r = np.asarray(obs.range_m)[rows]
        d_obs = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        d_map = np.hypot(*(maps[:, None, :] - maps[None, :, :]).transpose(2, 0, 1))
        c = self.careful
        tol = c.rigid_tolerance_m + c.rigid_tolerance_per_m * (r[:, None] + r[None, :])
        bad = np.abs(d_obs - d_map) > tol
        alive = np.ones(len(idx), dtype=bool)
        out = list(decided)
        while True:
            live = bad & alive[:, None] & alive[None, :]
            counts = live.sum(axis=1)
            if not counts.any():
                break
            worst = int(np.argmax(counts))
            ties = np.flatnonzero(counts == counts[worst])
            dist = [decided[idx[t]].distance or 0.0 for t in ties]
            worst = int(ties[int(np.argmax(dist))])
            alive[worst] = False
            a = decided[idx[worst]]
            out[idx[worst]] = Association(a.index, Decision.REJECTED, None, a.distance)
        return out

    def diagnostics(self) -> dict[str, float]:
        """The wrapped policy's diagnostics (e.g. the joint searches' stops), if it has any."""
        inner = getattr(self.inner, "diagnostics", None)
        return dict(inner()) if callable(inner) else {}

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        chosen = self.inner.associate(observations, belief)
        stamp = observations.stamp_ns
        self._candidates = [c for c in self._candidates if stamp - c.last_ns <= self.window_ns]
        d2 = innovations(observations, belief).d2 if len(belief) else np.zeros((len(chosen), 0))
        column = {int(lid): j for j, lid in enumerate(belief.landmark_ids)}
        owner = {
            column[a.landmark_id]: a.index
            for a in chosen
            if a.decision is Decision.MATCHED and a.landmark_id is not None
        }
        out: list[Association] = []
        wants_new: list[Association] = []
        for a in chosen:
            row = d2[a.index] if d2.shape[1] else np.zeros(0)
            if a.decision is Decision.MATCHED and a.landmark_id is not None:
                j = column[a.landmark_id]
                gap = np.hypot(*(belief.positions - belief.positions[j]).T)
                rivals = [
                    jj
                    for jj in np.flatnonzero(row < self.config.match_gate_d2).tolist()
                    if jj != j and jj not in owner and gap[jj] <= self.careful.ambiguity_radius_m
                ]
                if any(row[jj] - row[j] < self.careful.ambiguity_margin_d2 for jj in rivals):
                    a = Association(a.index, Decision.REJECTED, None, a.distance)
                out.append(a)
            elif a.decision is Decision.NEW:
                if self._near_mapped(observations, belief, a.index):
                    out.append(Association(a.index, Decision.REJECTED, None, a.distance))
                else:
                    wants_new.append(a)
            elif row.size and int(np.argmin(row)) in owner:
                other = owner[int(np.argmin(row))]
                free = [jj for jj in range(row.size) if jj not in owner]
                alone = not free or float(np.min(row[free])) > self.config.new_gate_d2
                if alone and self._distinct(observations, a.index, other):
                    wants_new.append(a)
                else:
                    out.append(a)
            else:
                out.append(a)
        out = self._rigid_check(observations, belief, out)
        if wants_new:
            pts = belief.pose.apply(observations.points()[[a.index for a in wants_new]])
            used: set[int] = set()
            for a, p in zip(wants_new, pts, strict=True):
                r_i, cov_i = float(observations.range_m[a.index]), observations.cov[a.index]
                spread = math.sqrt(float(cov_i[0, 0]) + r_i * r_i * float(cov_i[1, 1]))
                best, best_d = -1, self.careful.candidate_radius_m + 3.0 * spread
                for t, c in enumerate(self._candidates):
                    dist = float(np.hypot(*(c.point - p)))
                    if t not in used and dist <= best_d:
                        best, best_d = t, dist
                if best < 0:
                    self._candidates.append(_Candidate(p.copy(), 1, stamp))
                    best = len(self._candidates) - 1
                else:
                    c = self._candidates[best]
                    c.point = (c.point * c.sightings + p) / (c.sightings + 1)
                    c.sightings += 1
                    c.last_ns = stamp
                used.add(best)
                if self._candidates[best].sightings >= self.careful.confirmations:
                    out.append(Association(a.index, Decision.NEW, None, a.distance))
                else:
                    out.append(Association(a.index, Decision.REJECTED, None, a.distance))
            self._candidates = [
                c
                for t, c in enumerate(self._candidates)
                if not (t in used and c.sightings >= self.careful.confirmations)
            ]
        out.sort(key=lambda a: a.index)
        return out

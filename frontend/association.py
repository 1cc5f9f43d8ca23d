"""Data association: which landmark, if any, each observation belongs to.

One module that every back end calls with its *own* belief (DESIGN.md, "Data flow").  A back end
describes its map at the current pose as a :class:`LandmarkBelief` (predicted measurements and
the ``H P H^T`` part of each innovation covariance); a policy adds each observation's own
measurement covariance ``R_i`` to form ``S_ij = H_j P H_j^T + R_i`` and returns, per observation,
an :class:`Association`: matched to a landmark, new, or rejected, with the distance it used.

Policies: ``known`` (ids carried by the sensor), ``nearest`` (Euclidean nearest neighbour in the
map frame, seed 000), ``mahalanobis`` (lower and upper gates, seed 002), ``jcbb`` (joint
compatibility branch and bound, Neira & Tardos 2001).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal, Protocol

import numpy as np
from scipy.linalg.lapack import dtrtrs
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.se2 import Pose2, wrap_angles
from twinslam.frontend.types import Association as Association
from twinslam.frontend.types import Decision, FloatArray, IntArray, Observations


@dataclass(frozen=True)
class LandmarkBelief:
    """A back end's map as an association policy needs it, at the current pose estimate.

    - ``pose``: map-frame robot pose estimate.
    - ``landmark_ids``: ``(m,)`` ids of the mapped landmarks.
    - ``positions``: ``(m, 2)`` their map-frame estimates.
    - ``predicted``: ``(m, 2)`` predicted ``(range, bearing)`` from ``pose`` (bearing wrapped).
    - ``hph``: ``(m, 2, 2)`` ``H_j P H_j^T`` per landmark, without measurement noise.
    - ``joint_hph``: given landmark *indices* (into the arrays above) ``j_1..j_k``, the stacked
      ``(2k, 2k)`` ``H P H^T`` with the cross terms, for joint compatibility; ``None`` when the
      back end cannot form it (then ``jcbb`` refuses with a clear error).
    """

    pose: Pose2
    landmark_ids: IntArray
    positions: FloatArray
    predicted: FloatArray
    hph: FloatArray
    joint_hph: Callable[[Sequence[int]], FloatArray] | None = None

    def __len__(self) -> int:
        return len(self.landmark_ids)


class AssociationPolicy(Protocol):
    """``associate(observations, belief)`` gives one :class:`Association` per observation."""

    name: str

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        ...


# --------------------------------------------------------------------------------------------
# policies
# --------------------------------------------------------------------------------------------

log = logging.getLogger(__name__)

PolicyName = Literal["known", "nearest", "mahalanobis", "jcbb"]

#: Cost of a gated-out pair in the assignment problem: larger than any sum of gated distances.
_INFEASIBLE = 1e12


@dataclass(frozen=True, slots=True)
class AssociationConfig:
    """Which policy, and its gates.

    Gates are on the **squared** Mahalanobis distance ``d2 = y^T S^-1 y`` (chi-square with 2
    degrees of freedom for a correct match).  Seed 002 (section 5.2.1) gives "a lower gamma
    bound of 4 and an upper gamma bound of 50" on the Mahalanobis distance and says the lower
    one admits matches "not less than 0.0003 % likely"; that probability fits ``gamma`` as the
    distance itself, not its square: ``P(chi2_2 > 4^2) = e^-8 = 3.4e-4`` (read as a fraction),
    whereas ``P(chi2_2 > 4) = 0.135``.  So:

    - ``match_gate_d2 = 16`` (the seed's lower bound 4, squared): below it an observation may
      match; a correct match exceeds it with probability 3.4e-4.
    - ``new_gate_d2 = 100`` (10 sigma): above it for every landmark, an observation is a new
      landmark; between the gates it is rejected (no update), as in the seed.  The seed's upper
      bound 50 read as a distance (``d2 = 2500``) would keep any detection within 50 sigma of a
      mapped cylinder out of the map forever: with landmark sigmas of 2-5 cm that is 1-2.5 m,
      the spacing of the simulator's ``landmark_field`` (1 m and more), so a cylinder next to a
      mapped one would never be added.  A correct match exceeds 100 with probability 2e-22.
    - ``nearest_max_distance_m = 0.3``: the ``nearest`` policy's threshold on the map-frame
      Euclidean distance (seed 000); under half the 1 m spacing of ``landmark_field``.
    - ``jcbb_confidence``: the joint compatibility gate of ``jcbb`` is
      ``chi2.ppf(jcbb_confidence, 2 n)`` for ``n`` pairings; individual compatibility
      (``d2 < match_gate_d2``) pre-gates the candidates.
    - ``jcbb_max_nodes`` / ``jcbb_max_time_s``: the search stops after this many nodes or this
      much wall time and returns the best hypothesis found so far.
    - ``jcbb_ambiguity_margin_d2`` / ``jcbb_ambiguity_radius_m``: above 0, a pairing of
      ``jcbb``'s best hypothesis is dropped when another hypothesis with as many pairings,
      jointly compatible and within this much joint ``D2`` of the best, pairs that observation
      with a landmark farther than the radius from the best's (:class:`JcbbPolicy`); a margin
      of 0 (the default) is the classic JCBB, which always commits to its best hypothesis.
    - ``jcbb_unpaired_cost_d2``: what leaving an observation unpaired costs in ``jcbb``'s
      ranking of hypotheses, in units of joint ``D2``.  Infinite (the default) is the classic
      JCBB: the most pairings win, then the least ``D2``.  Finite, the best hypothesis is the one
      of least ``D2 + cost * unpaired``: a pairing is only worth adding when it raises the joint
      ``D2`` by less than ``cost`` (:class:`JcbbPolicy`, "What a pairing must be worth").
    """

    policy: PolicyName = "mahalanobis"
    nearest_max_distance_m: float = 0.3
    match_gate_d2: float = 16.0
    new_gate_d2: float = 100.0
    jcbb_confidence: float = 0.999
    jcbb_max_nodes: int = 20_000
    jcbb_max_time_s: float = 0.05
    jcbb_ambiguity_margin_d2: float = 0.0
    jcbb_ambiguity_radius_m: float = 0.0
    jcbb_unpaired_cost_d2: float = math.inf

    def __post_init__(self) -> None:
        if self.policy not in ("known", "nearest", "mahalanobis", "jcbb"):
            raise ConfigError(
                f"AssociationConfig.policy must be one of known, nearest, mahalanobis, jcbb; "
                f"got {self.policy!r}"
            )
        for name in ("nearest_max_distance_m", "match_gate_d2", "new_gate_d2", "jcbb_max_time_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"AssociationConfig.{name} must be positive, got {value!r}")
        if self.new_gate_d2 < self.match_gate_d2:
            raise ConfigError(
                f"AssociationConfig.new_gate_d2 ({self.new_gate_d2}) must be at least "
                f"match_gate_d2 ({self.match_gate_d2})"
            )
        for name in ("jcbb_ambiguity_margin_d2", "jcbb_ambiguity_radius_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"AssociationConfig.{name} must be a number >= 0, got {value!r}")
        cost = self.jcbb_unpaired_cost_d2
        if not (isinstance(cost, (int, float)) and cost > 0 and not math.isnan(cost)):
            raise ConfigError(
                f"AssociationConfig.jcbb_unpaired_cost_d2 must be positive (inf: the classic "
                f"JCBB), got {cost!r}"
            )
        if not 0.0 < self.jcbb_confidence < 1.0:
            raise ConfigError(
                f"AssociationConfig.jcbb_confidence must be in (0, 1), got {self.jcbb_confidence}"
            )
        if not (isinstance(self.jcbb_max_nodes, int) and self.jcbb_max_nodes >= 1):
            raise ConfigError(
                f"AssociationConfig.jcbb_max_nodes must be a positive integer, "
                f"got {self.jcbb_max_nodes!r}"
            )


def make_policy(config: AssociationConfig) -> AssociationPolicy:
    """The policy ``config.policy`` names, with its gates."""
    if config.policy == "known":
        return KnownPolicy()
    if config.policy == "nearest":
        return NearestPolicy(config.nearest_max_distance_m)
    if config.policy == "mahalanobis":
        return MahalanobisPolicy(config.match_gate_d2, config.new_gate_d2)
    return JcbbPolicy(
        config.match_gate_d2,
        config.new_gate_d2,
        confidence=config.jcbb_confidence,
        max_nodes=config.jcbb_max_nodes,
        max_time_s=config.jcbb_max_time_s,
        ambiguity_margin_d2=config.jcbb_ambiguity_margin_d2,
        ambiguity_radius_m=config.jcbb_ambiguity_radius_m,
        unpaired_cost_d2=config.jcbb_unpaired_cost_d2,
    )


# --------------------------------------------------------------------------------------------
# checks and the shared innovation computation
# --------------------------------------------------------------------------------------------


def _check_observations(obs: Observations) -> None:
    k = len(obs.range_m)
    where = f"observations at {obs.stamp_ns} ns"
    if np.shape(obs.bearing_rad) != (k,) or np.shape(obs.cov) != (k, 2, 2):
        raise InputError(
            f"{where}: expected range_m (k,), bearing_rad (k,) and cov (k, 2, 2), got shapes "
            f"{np.shape(obs.range_m)}, {np.shape(obs.bearing_rad)}, {np.shape(obs.cov)}"
        )
    finite = np.isfinite(obs.range_m).all() and np.isfinite(obs.bearing_rad).all()
    if not (finite and np.isfinite(obs.cov).all()):
        raise InputError(f"{where}: range, bearing and cov must be finite")


def _check_belief(belief: LandmarkBelief) -> None:
    m = len(belief.landmark_ids)
    shapes = (np.shape(belief.positions), np.shape(belief.predicted), np.shape(belief.hph))
    if shapes != ((m, 2), (m, 2), (m, 2, 2)):
        raise InputError(
            f"landmark belief: expected positions (m, 2), predicted (m, 2), hph (m, 2, 2) for "
            f"m = {m} landmarks, got shapes {shapes}"
        )
    if not (np.isfinite(belief.predicted).all() and np.isfinite(belief.hph).all()):
        raise InputError("landmark belief: predicted and hph must be finite")


@dataclass(frozen=True, slots=True)
class Innovations:
    """Every observation against every landmark: ``y (k, m, 2)`` with the bearing wrapped,
    ``S (k, m, 2, 2) = hph_j + R_i`` and ``d2 (k, m) = y^T S^-1 y``."""

    y: FloatArray
    s: FloatArray
    d2: FloatArray


#: the last call's arguments and result: a wrapped policy and its inner policy ask for the
#: same frame's innovations in turn (the references keep the objects, so identity is safe)
_last_innovations: tuple[Observations, LandmarkBelief, Innovations] | None = None


def innovations(observations: Observations, belief: LandmarkBelief) -> Innovations:
    """Innovations of all observation-landmark pairs (range-bearing, bearing wrapped with
    :func:`twinslam.frontend.se2.wrap_angles`); a singular ``S`` gives ``d2 = inf``.

    The arrays are read-only: the next call for the same two objects returns them again."""
    global _last_innovations
    last = _last_innovations
    if last is not None and last[0] is observations and last[1] is belief:
        return last[2]
    out = _innovations(observations, belief)
    for arr in (out.y, out.s, out.d2):
        arr.flags.writeable = False
    _last_innovations = (observations, belief, out)
    return out


def _innovations(observations: Observations, belief: LandmarkBelief) -> Innovations:
    z = np.column_stack([observations.range_m, observations.bearing_rad])
    y = z[:, None, :] - belief.predicted[None, :, :]
    y[..., 1] = wrap_angles(y[..., 1])
    s = belief.hph[None, :, :, :] + observations.cov[:, None, :, :]
    a, b, d = s[..., 0, 0], 0.5 * (s[..., 0, 1] + s[..., 1, 0]), s[..., 1, 1]
    det = a * d - b * b
    ok = det > 0.0
    safe = np.where(ok, det, 1.0)
    d2 = (d * y[..., 0] ** 2 - 2.0 * b * y[..., 0] * y[..., 1] + a * y[..., 1] ** 2) / safe
    d2 = np.where(ok & (a > 0.0), d2, np.inf)
    return Innovations(y, s, d2)


def _unmatched(d2_row: FloatArray, new_gate_d2: float) -> tuple[Decision, float | None]:
    """NEW when beyond the upper gate of every landmark, else REJECTED (seed 002)."""
    if d2_row.size == 0:
        return Decision.NEW, None
    best = float(np.min(d2_row))
    return (Decision.NEW if best > new_gate_d2 else Decision.REJECTED), best


def _trivial(observations: Observations, belief: LandmarkBelief) -> list[Association] | None:
    """Validate the inputs; the decisions where there is nothing to choose (no observation, or
    an empty map: every observation is new), else ``None``."""
    _check_observations(observations)
    _check_belief(belief)
    if len(observations) == 0:
        return []
    if len(belief) == 0:
        return [Association(i, Decision.NEW, None) for i in range(len(observations))]
    return None


def _decisions(
    matched: dict[int, int], d2: FloatArray, belief: LandmarkBelief, new_gate_d2: float
) -> list[Association]:
    """One association per observation row of ``d2``: the ``matched`` landmark index where it
    has one, otherwise NEW or REJECTED by :func:`_unmatched`."""
    out = []
    for i in range(d2.shape[0]):
        if i in matched:
            j = matched[i]
            landmark = int(belief.landmark_ids[j])
            out.append(Association(i, Decision.MATCHED, landmark, float(d2[i, j])))
        else:
            decision, best = _unmatched(d2[i], new_gate_d2)
            out.append(Association(i, decision, None, best))
    return out


# --------------------------------------------------------------------------------------------
# known, nearest, mahalanobis
# --------------------------------------------------------------------------------------------


class KnownPolicy:
    """Known association: the landmark ids the sensor reports (fake sensor, barcoded datasets).

    ``MATCHED`` when the id is already in the belief, ``NEW`` with that id otherwise.
    Observations without ids, or with one id twice in a scan, raise :class:`InputError`.
    """

    name = "known"

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        _check_observations(observations)
        if observations.ids is None:
            raise InputError(
                f"observations at {observations.stamp_ns} ns carry no landmark ids: the 'known' "
                f"association policy needs a sensor that reports them (choose nearest, "
                f"mahalanobis or jcbb)"
            )
        ids = np.asarray(observations.ids, dtype=np.int64)
        if ids.shape != (len(observations),):
            raise InputError(
                f"observations at {observations.stamp_ns} ns: {ids.shape} ids for "
                f"{len(observations)} observations"
            )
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


class NearestPolicy:
    """Euclidean nearest neighbour in the map frame (seed 000, "Unknown Data Association").

    Each observation ``(r, b)`` is projected with the belief's pose,
    ``p = T_map_base (r cos b, r sin b)``, and compared with every landmark estimate; the nearest
    one within ``max_distance_m`` is a match, otherwise the observation is a new landmark.
    Observations are decided independently (two may match one landmark), as the seed's detector
    does; ``distance`` is the nearest distance in metres.
    """

    name = "nearest"

    def __init__(self, max_distance_m: float = 0.3) -> None:
        if not (math.isfinite(max_distance_m) and max_distance_m > 0):
            raise ConfigError(f"nearest: max_distance_m must be positive, got {max_distance_m}")
        self.max_distance_m = max_distance_m

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        _check_observations(observations)
        _check_belief(belief)
        if len(observations) == 0:
            return []
        pts = belief.pose.apply(observations.points())
        if len(belief) == 0:
            return [Association(i, Decision.NEW, None) for i in range(len(observations))]
        diff = pts[:, None, :] - belief.positions[None, :, :]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        nearest = np.argmin(dist, axis=1)
        out = []
        for i, j in enumerate(nearest):
            d = float(dist[i, j])
            if d <= self.max_distance_m:
                out.append(Association(i, Decision.MATCHED, int(belief.landmark_ids[j]), d))
            else:
                out.append(Association(i, Decision.NEW, None, d))
        return out


class MahalanobisPolicy:
    """Mahalanobis gating with a lower and an upper gate (seed 002, section 5.2.1).

    For observation ``i`` and landmark ``j``: ``y_ij = z_i - h_j`` (bearing wrapped),
    ``S_ij = H_j P H_j^T + R_i`` (``R_i`` the observation's own covariance) and
    ``d2_ij = y_ij^T S_ij^-1 y_ij``.  Pairs with ``d2 < match_gate_d2`` are candidates; the
    matches are the one-to-one assignment (each observation to at most one landmark and each
    landmark to at most one observation per scan) with the most matches and, among those, the
    least total ``d2``: ``scipy.optimize.linear_sum_assignment`` on the gated cost.  An
    observation left unmatched is ``NEW`` if ``d2 > new_gate_d2`` for every landmark, and
    ``REJECTED`` (no update) otherwise.  ``distance`` is the squared distance used.
    """

    name = "mahalanobis"

    def __init__(self, match_gate_d2: float = 16.0, new_gate_d2: float = 100.0) -> None:
        AssociationConfig(match_gate_d2=match_gate_d2, new_gate_d2=new_gate_d2)  # validates
        self.match_gate_d2 = match_gate_d2
        self.new_gate_d2 = new_gate_d2

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        trivial = _trivial(observations, belief)
        if trivial is not None:
            return trivial
        d2 = innovations(observations, belief).d2
        gated = d2 < self.match_gate_d2
        matched: dict[int, int] = {}
        if gated.any():
            cost = np.where(gated, d2, _INFEASIBLE)
            rows, cols = linear_sum_assignment(cost)
            matched = {int(r): int(c) for r, c in zip(rows, cols, strict=True) if gated[r, c]}
        return _decisions(matched, d2, belief, self.new_gate_d2)


# --------------------------------------------------------------------------------------------
# joint compatibility branch and bound
# --------------------------------------------------------------------------------------------


@lru_cache(maxsize=64)
def _joint_gates(confidence: float, levels: int) -> tuple[float, ...]:
    """The chi-square gates of hypotheses with 1..``levels`` pairings (2 dof each), cached:
    ``chi2.ppf`` costs more than a small frame's whole search."""
    return tuple(float(g) for g in chi2.ppf(confidence, 2 * np.arange(1, levels + 1)))


class JcbbPolicy:
    """Joint compatibility branch and bound (Neira & Tardos, "Data association in stochastic
    mapping using the joint compatibility test", IEEE Trans. Robotics and Automation 17(6),
    2001).

    A hypothesis pairs some observations one-to-one with landmarks.  Its joint innovation
    ``nu = [y_1; ...; y_n]`` has covariance ``C = H P H^T + blockdiag(R_i)``, where ``H P H^T``
    is ``belief.joint_hph`` over the paired landmarks: it holds the cross terms through the
    shared pose uncertainty, so a pose error that moves every observation alike is recognised
    as one error.  The hypothesis is jointly compatible when ``D2 = nu^T C^-1 nu`` is below
    ``chi2.ppf(confidence, 2 n)``.  Depth-first over the observations (fewest candidates
    first), each one paired with an individually compatible landmark (``d2 < match_gate_d2``,
    nearest first) or left unpaired; a branch is cut when it cannot reach the best number of
    pairings found so far.  The best hypothesis has the most pairings and, among those, the
    least ``D2``.  The search stops after ``max_nodes`` nodes or ``max_time_s`` seconds (then it
    returns the best so far and logs that it was cut short).

    Unpaired observations: ``NEW`` when ``d2 > new_gate_d2`` for every landmark, otherwise
    ``REJECTED``.  ``distance`` of a match is its individual ``d2``.  Written here because no
    library in the stack implements JCBB.

    **Ambiguous hypotheses** (``ambiguity_margin_d2 > 0``).  With a large pose uncertainty a
    whole constellation can fit two places of the map: after a long stretch without landmarks
    two clusters of look-alike landmarks are both jointly compatible, and the best ``D2`` only
    says which one the drifted pose happens to favour.  Committing to it is a coin toss that a
    filter cannot undo and that moves the map.  So the search also keeps every hypothesis with
    the best number of pairings (the bound already visits them all), and a pairing ``i -> j``
    of the best hypothesis is ``REJECTED`` when some other of them with
    ``D2 < D2_best + ambiguity_margin_d2`` pairs ``i`` with a landmark ``k`` standing farther
    than ``ambiguity_radius_m`` from ``j``.  The margin is the likelihood ratio
    ``exp(margin / 2)`` the best must win by (4: about 7.4).  Pairings every close rival agrees
    on are kept, and so are rivals that only trade ``j`` for a neighbour within the radius: a
    cluster's own landmarks seen from afar are told apart by :class:`TentativePolicy`'s rule 1,
    and rejecting every frame in which two neighbours could swap starves the estimator of the
    updates that shrink its uncertainty.

    **What a pairing must be worth** (``unpaired_cost_d2`` finite).  The classic ranking puts
    any hypothesis with more pairings first, however much worse its ``D2``.  Where landmarks
    stand in a row at the spacing of their neighbours, a robot seeing a mapped one and an
    unmapped one next to it can pair both by shifting the row one place: jointly compatible,
    and preferred to the hypothesis that pairs the mapped one with its own landmark and leaves
    the other unpaired (a new landmark).  Priced, the best hypothesis is the one of least
    ``D2 + unpaired_cost_d2 * (unpaired observations)``, so a pairing is kept only when it
    raises the joint ``D2`` by less than the cost: with the cost at ``match_gate_d2``, the
    innovation a pairing adds *given the others* must pass the same gate an observation
    matched alone must pass.  The bound cuts a branch once its ``D2`` plus the cost of the
    observations it left unpaired reaches the best score (plus the ambiguity margin when
    rivals are kept); rivals are the hypotheses within the margin of the best score.
    """

    name = "jcbb"

    def __init__(
        self,
        match_gate_d2: float = 16.0,
        new_gate_d2: float = 100.0,
        *,
        confidence: float = 0.999,
        max_nodes: int = 20_000,
        max_time_s: float = 0.05,
        ambiguity_margin_d2: float = 0.0,
        ambiguity_radius_m: float = 0.0,
        unpaired_cost_d2: float = math.inf,
    ) -> None:
        AssociationConfig(  # validates
            match_gate_d2=match_gate_d2,
            new_gate_d2=new_gate_d2,
            jcbb_confidence=confidence,
            jcbb_max_nodes=max_nodes,
            jcbb_max_time_s=max_time_s,
            jcbb_ambiguity_margin_d2=ambiguity_margin_d2,
            jcbb_ambiguity_radius_m=ambiguity_radius_m,
            jcbb_unpaired_cost_d2=unpaired_cost_d2,
        )
        self.match_gate_d2 = match_gate_d2
        self.new_gate_d2 = new_gate_d2
        self.confidence = confidence
        self.max_nodes = max_nodes
        self.max_time_s = max_time_s
        self.ambiguity_margin_d2 = ambiguity_margin_d2
        self.ambiguity_radius_m = ambiguity_radius_m
        self.unpaired_cost_d2 = unpaired_cost_d2
        #: nodes visited by the last call (for diagnostics and tests)
        self.last_nodes = 0
        #: observations whose pairing the last call dropped as ambiguous
        self.last_ambiguous: tuple[int, ...] = ()

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        trivial = _trivial(observations, belief)
        if trivial is not None:
            return trivial
        k = len(observations)
        if belief.joint_hph is None:
            raise InputError(
                "jcbb needs the joint H P H^T of the candidate landmarks, and this back end's "
                "belief does not provide joint_hph: choose the mahalanobis policy"
            )
        inn = innovations(observations, belief)
        d2 = inn.d2
        compat = d2 < self.match_gate_d2
        cands = [np.flatnonzero(compat[i])[np.argsort(d2[i, compat[i]])] for i in range(k)]
        pairable = sorted((i for i in range(k) if len(cands[i])), key=lambda i: len(cands[i]))
        best: dict[int, int] = {}
        self.last_ambiguous = ()
        if pairable:
            best, rivals = self._search(observations, belief, inn, cands, pairable)
            if rivals:
                self.last_ambiguous = self._ambiguous(best, rivals, belief.positions)
                for i in self.last_ambiguous:
                    del best[i]
        out = _decisions(best, d2, belief, self.new_gate_d2)
        for i in self.last_ambiguous:  # compatible with something: never NEW
            out[i] = Association(i, Decision.REJECTED, None, out[i].distance)
        return out

    def _ambiguous(
        self, best: dict[int, int], rivals: list[dict[int, int]], positions: FloatArray
    ) -> tuple[int, ...]:
        """The observations of ``best`` some rival pairs with a landmark farther than
        ``ambiguity_radius_m`` from best's."""
        out = []
        for i, j in best.items():
            for rival in rivals:
                k = rival.get(i)
                if k is None or k == j:
                    continue
                if float(np.hypot(*(positions[k] - positions[j]))) > self.ambiguity_radius_m:
                    out.append(i)
                    break
        return tuple(sorted(out))

    def _search(
        self,
        observations: Observations,
        belief: LandmarkBelief,
        inn: Innovations,
        cands: list[IntArray],
        pairable: list[int],
    ) -> tuple[dict[int, int], list[dict[int, int]]]:
        """The best hypothesis and its close rivals (class docstring; none when the
        ambiguity margin is 0)."""
        assert belief.joint_hph is not None
        union = sorted({int(j) for i in pairable for j in cands[i]})
        joint = np.asarray(belief.joint_hph(union), dtype=np.float64)
        if joint.shape != (2 * len(union), 2 * len(union)) or not np.isfinite(joint).all():
            raise InputError(
                f"landmark belief: joint_hph of {len(union)} landmarks must be a finite "
                f"({2 * len(union)}, {2 * len(union)}) matrix, got shape {joint.shape}"
            )
        slot = {j: t for t, j in enumerate(union)}
        gates = _joint_gates(self.confidence, len(pairable))
        n_levels = len(pairable)
        deadline = time.monotonic() + self.max_time_s
        state = {"nodes": 0, "stopped": False}
        best_pairs: list[tuple[int, int]] = []
        best_d2 = math.inf
        keep_rivals = self.ambiguity_margin_d2 > 0
        cost = self.unpaired_cost_d2
        priced = math.isfinite(cost)  # else the classic ranking: most pairings, then least D2
        slack = self.ambiguity_margin_d2 if keep_rivals else 0.0
        best_score = math.inf  # priced: D2 + cost * unpaired of the best leaf
        leaves: list[tuple[float, list[tuple[int, int]]]] = []  # with the most pairings so far
        empty = np.zeros((0, 0))

        def extend(
            pairs: list[tuple[int, int]], chol: FloatArray, white: FloatArray, i: int, j: int
        ) -> tuple[FloatArray, FloatArray, float] | None:
            """The joint test of ``pairs + (i, j)`` from that of ``pairs``: with ``C = L L^T``
            and ``w = L^-1 nu`` of the hypothesis so far, the new block row of the Cholesky
            factor is ``[X^T, L_D]`` with ``X = L^-1 B`` and ``L_D L_D^T = D - X^T X``, and the
            joint ``d2`` grows by ``|L_D^-1 (nu_ij - X^T w)|^2``: O(t^2) per node, not O(t^3)."""
            new = 2 * slot[j]
            d = joint[new : new + 2, new : new + 2] + observations.cov[i]
            nu = inn.y[i, j]
            if pairs:
                rows = [2 * slot[jj] + e for _, jj in pairs for e in (0, 1)]
                x, info = dtrtrs(chol, joint[rows, new : new + 2], lower=1)  # LAPACK: L^-1 B
                if info != 0:
                    return None
                d = d - x.T @ x
                nu = nu - x.T @ white
            a, b, c = float(d[0, 0]), float(d[1, 0]), float(d[1, 1])
            if a <= 0.0:
                return None
            l00 = math.sqrt(a)
            l10 = b / l00
            rest = c - l10 * l10
            if rest <= 0.0:
                return None
            l11 = math.sqrt(rest)
            w0 = float(nu[0]) / l00
            w1 = (float(nu[1]) - l10 * w0) / l11
            t = len(white)
            grown = np.zeros((t + 2, t + 2))
            grown[:t, :t] = chol
            if pairs:
                grown[t:, :t] = x.T
            grown[t, t], grown[t + 1, t], grown[t + 1, t + 1] = l00, l10, l11
            return grown, np.concatenate([white, [w0, w1]]), w0 * w0 + w1 * w1

        def visit(
            level: int,
            pairs: list[tuple[int, int]],
            used: frozenset[int],
            d2: float,
            chol: FloatArray,
            white: FloatArray,
        ) -> None:
            nonlocal best_pairs, best_d2, best_score
            if state["stopped"]:
                return
            if level == n_levels and priced:
                score = d2 + cost * (n_levels - len(pairs))
                if keep_rivals and score < best_score + self.ambiguity_margin_d2:
                    leaves.append((score, list(pairs)))
                if score < best_score:
                    best_pairs, best_d2, best_score = list(pairs), d2, score
                return
            if level == n_levels:
                # a rival must come within the margin of the best; at one size the best D2 only
                # falls, so a leaf beyond the margin now stays beyond it
                if keep_rivals and len(pairs) >= len(best_pairs):
                    if len(pairs) > len(best_pairs):
                        leaves.clear()
                    if len(pairs) > len(best_pairs) or d2 < best_d2 + self.ambiguity_margin_d2:
                        leaves.append((d2, list(pairs)))
                if len(pairs) > len(best_pairs) or (len(pairs) == len(best_pairs) and d2 < best_d2):
                    best_pairs, best_d2 = list(pairs), d2
                return
            i = pairable[level]
            remaining = n_levels - level
            for j in cands[i]:
                if state["stopped"]:
                    return
                jj = int(j)
                if jj in used or (not priced and len(pairs) + remaining < len(best_pairs)):
                    continue
                if state["nodes"] >= self.max_nodes or time.monotonic() > deadline:
                    state["stopped"] = True
                    return
                state["nodes"] += 1
                grown = extend(pairs, chol, white, i, jj)
                if grown is None:
                    continue
                trial_d2 = d2 + grown[2]
                # priced: D2 only grows and the unpaired so far stay unpaired
                if priced and trial_d2 + cost * (level - len(pairs)) >= best_score + slack:
                    continue
                if trial_d2 < gates[len(pairs)]:
                    visit(level + 1, [*pairs, (i, jj)], used | {jj}, trial_d2, grown[0], grown[1])
            if priced:
                if d2 + cost * (level + 1 - len(pairs)) < best_score + slack:
                    visit(level + 1, pairs, used, d2, chol, white)
            elif len(pairs) + remaining - 1 >= len(best_pairs):
                visit(level + 1, pairs, used, d2, chol, white)

        visit(0, [], frozenset(), 0.0, empty, np.zeros(0))
        self.last_nodes = int(state["nodes"])
        if state["stopped"]:
            log.debug(
                "jcbb stopped after %d nodes; best hypothesis so far has %d pairings",
                state["nodes"],
                len(best_pairs),
            )
        top = best_score if priced else best_d2  # leaves carry the score or the D2
        near = top + self.ambiguity_margin_d2
        rivals = [dict(p) for d, p in leaves if p and p != best_pairs and d < near]
        return dict(best_pairs), rivals


# --------------------------------------------------------------------------------------------
# a belief from an EKF-ordered state covariance
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# a careful wrapper for real data: ambiguity, landmarks seen side by side, tentative landmarks
# --------------------------------------------------------------------------------------------


@dataclass
class _Candidate:
    """A landmark seen but not yet in the map: mean map-frame point, sightings, last stamp."""

    point: FloatArray
    sightings: int
    last_ns: int


class TentativePolicy:
    """An association policy wrapped with four rules for real data (unknown association).

    The inner policy (``mahalanobis`` or ``jcbb``) decides first; then, per observation ``i``:

    1. **Ambiguity** (a one-to-one variant of Lowe's ratio test): a ``MATCHED`` ``i -> j`` is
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
       ``R`` (``frame_noise``; the pose error, common to both, cancels), and when it is beyond
       ``new_gate_d2`` of every landmark no observation of the batch claimed (else it may be
       one of those, seen with a pose error).  It becomes a candidate as in rule 3.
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

    def __init__(
        self,
        inner: AssociationPolicy,
        *,
        match_gate_d2: float,
        new_gate_d2: float,
        frame_noise_range_std_per_m: float,
        frame_noise_bearing_std_rad: float,
        ambiguity_margin_d2: float = 4.0,
        ambiguity_radius_m: float = 0.5,
        distinct_d2: float = 16.0,
        confirmations: int = 3,
        window_s: float = 2.0,
        candidate_radius_m: float = 0.15,
        rigid_tolerance_m: float = 0.3,
        rigid_tolerance_per_m: float = 0.05,
        new_min_distance_m: float = 0.0,
    ) -> None:
        for name, value in (
            ("match_gate_d2", match_gate_d2),
            ("new_gate_d2", new_gate_d2),
            ("frame_noise_range_std_per_m", frame_noise_range_std_per_m),
            ("frame_noise_bearing_std_rad", frame_noise_bearing_std_rad),
            ("ambiguity_radius_m", ambiguity_radius_m),
            ("distinct_d2", distinct_d2),
            ("window_s", window_s),
            ("candidate_radius_m", candidate_radius_m),
            ("rigid_tolerance_m", rigid_tolerance_m),
            ("rigid_tolerance_per_m", rigid_tolerance_per_m),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"TentativePolicy.{name} must be positive, got {value!r}")
        if not (math.isfinite(ambiguity_margin_d2) and ambiguity_margin_d2 >= 0):
            raise ConfigError(
                f"TentativePolicy.ambiguity_margin_d2 must be >= 0, got {ambiguity_margin_d2!r}"
            )
        if not (isinstance(confirmations, int) and confirmations >= 1):
            raise ConfigError(
                f"TentativePolicy.confirmations must be an integer >= 1, got {confirmations!r}"
            )
        self.inner = inner
        self.name = inner.name
        self.match_gate_d2 = match_gate_d2
        self.new_gate_d2 = new_gate_d2
        self.frame_range_std_per_m = frame_noise_range_std_per_m
        self.frame_bearing_std_rad = frame_noise_bearing_std_rad
        self.ambiguity_margin_d2 = ambiguity_margin_d2
        self.ambiguity_radius_m = ambiguity_radius_m
        self.distinct_d2 = distinct_d2
        self.confirmations = confirmations
        self.window_ns = int(window_s * 1e9)
        self.candidate_radius_m = candidate_radius_m
        self.rigid_tolerance_m = rigid_tolerance_m
        self.rigid_tolerance_per_m = rigid_tolerance_per_m
        if not (math.isfinite(new_min_distance_m) and new_min_distance_m >= 0):
            raise ConfigError(
                f"TentativePolicy.new_min_distance_m must be >= 0, got {new_min_distance_m!r}"
            )
        self.new_min_distance_m = new_min_distance_m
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
        return bool(dr * dr / vr + db * db / vb > self.distinct_d2)

    def _near_mapped(self, obs: Observations, belief: LandmarkBelief, i: int) -> bool:
        """Whether observation ``i``, placed with the belief's pose, lands within
        ``new_min_distance_m`` of a mapped landmark."""
        if self.new_min_distance_m <= 0.0 or len(belief) == 0:
            return False
        p = belief.pose.apply(obs.points()[i])
        return bool(np.min(np.hypot(*(belief.positions - p).T)) < self.new_min_distance_m)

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
        tol = self.rigid_tolerance_m + self.rigid_tolerance_per_m * (r[:, None] + r[None, :])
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
                    for jj in np.flatnonzero(row < self.match_gate_d2).tolist()
                    if jj != j and jj not in owner and gap[jj] <= self.ambiguity_radius_m
                ]
                if any(row[jj] - row[j] < self.ambiguity_margin_d2 for jj in rivals):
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
                alone = not free or float(np.min(row[free])) > self.new_gate_d2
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
                best, best_d = -1, self.candidate_radius_m + 3.0 * spread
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
                if self._candidates[best].sightings >= self.confirmations:
                    out.append(Association(a.index, Decision.NEW, None, a.distance))
                else:
                    out.append(Association(a.index, Decision.REJECTED, None, a.distance))
            self._candidates = [
                c
                for t, c in enumerate(self._candidates)
                if not (t in used and c.sightings >= self.confirmations)
            ]
        out.sort(key=lambda a: a.index)
        return out

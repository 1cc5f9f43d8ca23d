"""Association policies: known ids, nearest neighbour, Mahalanobis gates with one-to-one
assignment, JCBB; the ambiguous cases (two landmarks in the gate, a spurious detection, a new
landmark next to an old one) and a cluttered case where joint compatibility wins."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np
import pytest
from numpy.typing import ArrayLike
from scipy.stats import chi2

from tests.beliefs import belief_from_state
from twinslam.frontend.association import (
    AssociationConfig,
    GatedKnownPolicy,
    JcbbPolicy,
    KnownPolicy,
    LandmarkBelief,
    MahalanobisPolicy,
    NearestPolicy,
    innovations,
    make_policy,
)
from twinslam.frontend.config import build
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import Decision, FloatArray, Observations

SIGMA_R = 0.02
SIGMA_B = 0.01
R_OBS = np.diag([SIGMA_R**2, SIGMA_B**2])
#: the shipped association settings
DEFAULTS = AssociationConfig()


def observe(pose: Pose2, points: ArrayLike, *, ids: list[int] | None = None) -> Observations:
    """Exact range-bearing observations of world ``points`` from ``pose``."""
    rel = pose.inverse().apply(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    r = np.hypot(rel[:, 0], rel[:, 1])
    b = np.arctan2(rel[:, 1], rel[:, 0])
    k = len(r)
    return Observations(
        0, r, b, np.repeat(R_OBS[None], k, axis=0), None if ids is None else np.array(ids)
    )


def belief(
    pose: Pose2,
    positions: ArrayLike,
    *,
    pose_std: tuple[float, float, float] = (0.02, 0.02, 0.01),
    landmark_std: float = 0.02,
    ids: list[int] | None = None,
) -> LandmarkBelief:
    lm = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    m = len(lm)
    cov = np.diag([s**2 for s in pose_std] + [landmark_std**2] * (2 * m))
    return belief_from_state(
        pose, np.array(ids if ids is not None else list(range(10, 10 + m))), lm, cov
    )


def decisions(assocs: list) -> list[tuple[Decision, int | None]]:  # type: ignore[type-arg]
    return [(a.decision, a.landmark_id) for a in assocs]


# --------------------------------------------------------------------------------------------
# belief and innovations
# --------------------------------------------------------------------------------------------


def test_belief_jacobians_match_finite_differences() -> None:
    pose = Pose2(0.3, -0.2, 0.4)
    lm = np.array([[1.5, 0.7], [-0.4, 1.1]])
    rng = np.random.default_rng(0)
    a = rng.normal(size=(7, 7))
    cov = a @ a.T * 1e-3 + 1e-4 * np.eye(7)
    bel = belief_from_state(pose, np.array([1, 2]), lm, cov)

    def h(state: FloatArray) -> FloatArray:
        p = Pose2(*state[:3])
        out = []
        for j in range(2):
            d = state[3 + 2 * j : 5 + 2 * j] - state[:2]
            out += [math.hypot(*d), wrap_angle(math.atan2(d[1], d[0]) - p.theta)]
        return np.array(out)

    x0 = np.concatenate([pose.as_array(), lm.ravel()])
    jac = np.zeros((4, 7))
    for c in range(7):
        e = np.zeros(7)
        e[c] = 1e-6
        jac[:, c] = (h(x0 + e) - h(x0 - e)) / 2e-6
    assert bel.predicted.ravel() == pytest.approx(h(x0), abs=1e-12)
    expected = jac @ cov @ jac.T
    assert bel.joint_hph is not None
    assert bel.joint_hph([0, 1]) == pytest.approx(expected, rel=1e-6, abs=1e-12)
    assert bel.hph[1] == pytest.approx(expected[2:, 2:], rel=1e-6, abs=1e-12)


def test_innovation_wraps_the_bearing_and_d2_matches_the_formula() -> None:
    bel = LandmarkBelief(
        Pose2.identity(),
        np.array([3]),
        np.array([[-2.0, 0.0]]),
        np.array([[2.0, -math.pi + 0.01]]),
        np.array([[[1e-4, 2e-5], [2e-5, 4e-4]]]),
    )
    obs = Observations(0, np.array([2.03]), np.array([math.pi - 0.01]), R_OBS[None])
    inn = innovations(obs, bel)
    y = np.array([0.03, -0.02])
    assert inn.y[0, 0] == pytest.approx(y, abs=1e-12)
    s = bel.hph[0] + R_OBS
    assert inn.d2[0, 0] == pytest.approx(float(y @ np.linalg.solve(s, y)), rel=1e-12)


# --------------------------------------------------------------------------------------------
# known
# --------------------------------------------------------------------------------------------


def test_known_matches_mapped_ids_and_creates_the_rest() -> None:
    pose = Pose2.identity()
    bel = belief(pose, [[1.0, 0.0], [2.0, 1.0]], ids=[4, 7])
    obs = observe(pose, [[1.0, 0.0], [0.5, 1.5], [2.0, 1.0]], ids=[4, 9, 7])
    out = KnownPolicy().associate(obs, bel)
    assert decisions(out) == [(Decision.MATCHED, 4), (Decision.NEW, 9), (Decision.MATCHED, 7)]
    assert all(a.distance is None for a in out)


def test_known_without_ids_or_with_repeated_ids_is_an_input_error() -> None:
    pose = Pose2.identity()
    bel = belief(pose, [[1.0, 0.0]])
    with pytest.raises(InputError, match="no landmark ids"):
        KnownPolicy().associate(observe(pose, [[1.0, 0.0]]), bel)
    with pytest.raises(InputError, match="twice"):
        KnownPolicy().associate(observe(pose, [[1.0, 0.0], [1.0, 0.1]], ids=[3, 3]), bel)


# --------------------------------------------------------------------------------------------
# nearest
# --------------------------------------------------------------------------------------------


def test_nearest_picks_the_nearer_of_two_landmarks_in_the_threshold() -> None:
    pose = Pose2(0.5, 0.2, 0.3)
    bel = belief(pose, [[2.0, 1.0], [2.2, 1.0]])
    obs = observe(pose, [[2.14, 1.02]])
    (a,) = NearestPolicy(AssociationConfig(nearest_max_distance_m=0.3)).associate(obs, bel)
    assert (a.decision, a.landmark_id) == (Decision.MATCHED, 11)
    assert a.distance == pytest.approx(math.hypot(0.06, 0.02), abs=1e-9)


def test_nearest_spurious_far_detection_is_new_and_a_close_new_landmark_is_merged() -> None:
    pose = Pose2.identity()
    bel = belief(pose, [[2.0, 0.0]])
    obs = observe(pose, [[0.0, 1.5], [2.2, 0.0], [2.5, 0.0]])
    out = NearestPolicy(AssociationConfig(nearest_max_distance_m=0.3)).associate(obs, bel)
    # far spurious detection -> new; a real new cylinder 0.2 m from a mapped one is merged
    # into it (the known limitation of a Euclidean threshold); 0.5 m away -> new
    assert decisions(out) == [(Decision.NEW, None), (Decision.MATCHED, 10), (Decision.NEW, None)]
    assert out[2].distance == pytest.approx(0.5, abs=1e-9)


def test_nearest_with_an_empty_map_makes_everything_new() -> None:
    bel = belief(Pose2.identity(), np.zeros((0, 2)))
    obs = observe(Pose2.identity(), [[1.0, 0.0], [0.0, 1.0]])
    out = NearestPolicy(DEFAULTS).associate(obs, bel)
    assert decisions(out) == [(Decision.NEW, None), (Decision.NEW, None)]


# --------------------------------------------------------------------------------------------
# mahalanobis
# --------------------------------------------------------------------------------------------


def test_mahalanobis_two_landmarks_in_the_gate_takes_the_smaller_d2() -> None:
    pose = Pose2.identity()
    bel = belief(pose, [[2.0, 0.0], [2.0, 0.08]], landmark_std=0.05)
    obs = observe(pose, [[2.0, 0.05]])
    d2 = innovations(obs, bel).d2[0]
    assert (d2 < 16).all()  # both are in the gate
    (a,) = MahalanobisPolicy(DEFAULTS).associate(obs, bel)
    assert (a.decision, a.landmark_id) == (Decision.MATCHED, 11)
    assert a.distance == pytest.approx(float(d2.min()))


def test_mahalanobis_is_one_to_one_where_greedy_would_double_assign() -> None:
    """Both observations are nearest to landmark 10; the assignment gives each its own."""
    pose = Pose2.identity()
    bel = belief(pose, [[2.0, 0.0], [2.0, 0.16]], landmark_std=0.05)
    obs = observe(pose, [[2.0, 0.02], [2.0, 0.07]])
    d2 = innovations(obs, bel).d2
    assert np.argmin(d2, axis=1).tolist() == [0, 0]
    out = MahalanobisPolicy(DEFAULTS).associate(obs, bel)
    assert decisions(out) == [(Decision.MATCHED, 10), (Decision.MATCHED, 11)]


def test_mahalanobis_gates_spurious_and_new_next_to_old() -> None:
    pose = Pose2.identity()
    bel = belief(pose, [[2.0, 0.0]])
    policy = MahalanobisPolicy(DEFAULTS)
    # a detection 8 sigma-ish off: between the gates -> rejected (no update, no new landmark)
    obs = observe(pose, [[2.0, 0.17], [2.0, 0.6], [2.0, 0.01]])
    d2 = innovations(obs, bel).d2[:, 0]
    assert 16 < d2[0] < 100 < d2[1]
    assert d2[2] < 16
    out = policy.associate(obs, bel)
    assert decisions(out) == [
        (Decision.REJECTED, None),
        (Decision.NEW, None),
        (Decision.MATCHED, 10),
    ]
    assert out[0].distance == pytest.approx(d2[0])


def test_mahalanobis_rejects_the_loser_of_a_contested_landmark() -> None:
    """Two detections compete for one landmark: the nearer matches, the other is rejected
    (it is inside the match gate, so it is no new landmark either)."""
    pose = Pose2.identity()
    bel = belief(pose, [[2.0, 0.0]], landmark_std=0.05)
    out = MahalanobisPolicy(DEFAULTS).associate(observe(pose, [[2.0, 0.03], [2.0, -0.01]]), bel)
    assert decisions(out) == [(Decision.REJECTED, None), (Decision.MATCHED, 10)]


def test_mahalanobis_matches_are_chi_square_distributed() -> None:
    """Seeded: d2 of correct matches with noise drawn from S follows chi-square(2)."""
    rng = np.random.default_rng(42)
    pose = Pose2(0.2, -0.1, 0.5)
    lm = np.array([[1.0, 0.5], [2.0, -1.0], [0.0, 2.0], [-1.5, -0.5]])
    bel = belief(pose, lm)
    d2s = []
    for _ in range(300):
        obs = observe(pose, lm)
        s = bel.hph + obs.cov
        noise = np.array([rng.multivariate_normal(np.zeros(2), s_j) for s_j in s])
        noisy = Observations(0, obs.range_m + noise[:, 0], obs.bearing_rad + noise[:, 1], obs.cov)
        out = MahalanobisPolicy(DEFAULTS).associate(noisy, bel)
        assert all(a.decision is Decision.MATCHED for a in out)
        assert [a.landmark_id for a in out] == [10, 11, 12, 13]
        d2s += [a.distance for a in out]
    total = float(np.sum(np.asarray(d2s, dtype=np.float64)))
    dof = 2 * len(d2s)
    assert chi2.ppf(0.001, dof) < total < chi2.ppf(0.999, dof)


# --------------------------------------------------------------------------------------------
# jcbb
# --------------------------------------------------------------------------------------------


#: the searches below are bounded by their node counts; a wall-clock bound out of reach keeps
#: their outcome independent of how loaded the machine running the tests is
UNTIMED = 60.0


def jcbb(**fields: Any) -> JcbbPolicy:
    """JCBB with these :class:`AssociationConfig` fields, bounded by its node count only."""
    return JcbbPolicy(AssociationConfig(policy="jcbb", jcbb_max_time_s=UNTIMED, **fields))


def _shifted_row() -> tuple[Pose2, Pose2, FloatArray]:
    """Landmarks in an irregular row; the belief's pose is 0.3 m off along the row."""
    truth = Pose2(0.0, 0.0, 0.0)
    believed = Pose2(0.0, -0.3, 0.0)
    lm = np.array([[2.0, -0.6], [2.0, 0.0], [2.0, 0.5], [2.0, 1.1], [2.0, 1.6]])
    return truth, believed, lm


def test_jcbb_beats_nearest_when_a_pose_error_shifts_every_observation() -> None:
    truth, believed, lm = _shifted_row()
    bel = belief(believed, lm, pose_std=(0.3, 0.3, 0.02))
    obs = observe(truth, lm[1:4])  # the three middle cylinders are seen
    correct = [(Decision.MATCHED, 11), (Decision.MATCHED, 12), (Decision.MATCHED, 13)]
    near = NearestPolicy(AssociationConfig(nearest_max_distance_m=0.35)).associate(obs, bel)
    assert decisions(near) != correct
    wrong = sum(a.landmark_id != c[1] for a, c in zip(near, correct, strict=True))
    assert wrong >= 2
    # individually, each observation is compatible with two landmarks
    d2 = innovations(obs, bel).d2
    assert ((d2 < 16).sum(axis=1) >= 2).all()
    policy = jcbb()
    assert decisions(policy.associate(obs, bel)) == correct
    assert 0 < policy.last_nodes <= 200


def test_jcbb_leaves_a_spurious_detection_out_of_the_joint_hypothesis() -> None:
    truth, believed, lm = _shifted_row()
    bel = belief(believed, lm, pose_std=(0.3, 0.3, 0.02))
    obs = observe(truth, np.vstack([lm[1:4], [[2.0, 0.25]]]))  # a ghost between two cylinders
    out = jcbb().associate(obs, bel)
    assert decisions(out)[:3] == [
        (Decision.MATCHED, 11),
        (Decision.MATCHED, 12),
        (Decision.MATCHED, 13),
    ]
    assert out[3].decision is Decision.REJECTED  # within the gates of a landmark, not new


def test_jcbb_new_landmark_next_to_an_old_one() -> None:
    pose = Pose2.identity()
    bel = belief(pose, [[2.0, 0.0], [1.0, 1.0]])
    seen = observe(pose, [[2.0, 0.0], [2.0, 0.5], [1.0, 1.0]])
    out = jcbb().associate(seen, bel)
    assert decisions(out) == [(Decision.MATCHED, 10), (Decision.NEW, None), (Decision.MATCHED, 11)]


def test_jcbb_node_limit_bounds_the_search_and_still_answers() -> None:
    rng = np.random.default_rng(1)
    lm = np.column_stack([np.full(12, 2.0), np.linspace(-1.0, 1.0, 12)])
    bel = belief(Pose2.identity(), lm, pose_std=(0.2, 0.2, 0.05), landmark_std=0.1)
    obs = observe(Pose2.identity(), lm + rng.normal(0, 0.01, lm.shape))
    policy = jcbb(jcbb_max_nodes=25)
    out = policy.associate(obs, bel)
    assert policy.last_nodes <= 25
    assert len(out) == len(lm)
    matched = [a.landmark_id for a in out if a.decision is Decision.MATCHED]
    assert len(matched) == len(set(matched))  # still one-to-one


def _look_alike_pairs(heading_std: float) -> tuple[Observations, LandmarkBelief]:
    """Two pairs of landmarks 2 m apart, one the other rotated by 0.64 rad about the robot;
    the robot sees the first pair with heading uncertainty ``heading_std``."""
    pair = np.array([[3.0, 1.0], [3.0, 1.2]])
    c, s = math.cos(-0.64), math.sin(-0.64)
    image = pair @ np.array([[c, s], [-s, c]])  # rows rotated by -0.64 rad
    pose = Pose2.identity()
    bel = belief(pose, np.vstack([pair, image]), pose_std=(0.02, 0.02, heading_std))
    return observe(pose, pair), bel


def test_jcbb_commits_to_the_best_of_two_look_alike_constellations_by_default() -> None:
    obs, bel = _look_alike_pairs(0.4)
    out = jcbb().associate(obs, bel)
    assert decisions(out) == [(Decision.MATCHED, 10), (Decision.MATCHED, 11)]


def test_jcbb_drops_pairings_a_distant_look_alike_constellation_explains_as_well() -> None:
    obs, bel = _look_alike_pairs(0.4)
    rival = innovations(obs, bel)
    assert (rival.d2[:, 2:] < 16).all()  # each observation also fits the image pair
    policy = jcbb(jcbb_ambiguity_margin_d2=4.0, jcbb_ambiguity_radius_m=0.5)
    out = policy.associate(obs, bel)
    assert decisions(out) == [(Decision.REJECTED, None), (Decision.REJECTED, None)]
    assert policy.last_ambiguous == (0, 1)
    # with the heading known the image pair is out of the gates: nothing to drop
    obs, bel = _look_alike_pairs(0.1)
    out = policy.associate(obs, bel)
    assert decisions(out) == [(Decision.MATCHED, 10), (Decision.MATCHED, 11)]
    assert len(policy.last_ambiguous) == 0


def test_jcbb_ambiguity_radius_leaves_a_neighbour_swap_to_the_best_hypothesis() -> None:
    pose = Pose2.identity()
    bel = belief(pose, [[4.0, 0.0], [4.0, 0.15]], pose_std=(0.05, 0.05, 0.03))
    obs = observe(pose, [[4.0, 0.0]])
    d2 = innovations(obs, bel).d2
    assert d2[0, 1] - d2[0, 0] < 4.0  # the neighbour is a close rival
    careful = jcbb(jcbb_ambiguity_margin_d2=4.0, jcbb_ambiguity_radius_m=0.5)
    near = careful.associate(obs, bel)
    assert decisions(near) == [(Decision.MATCHED, 10)]
    strict = jcbb(jcbb_ambiguity_margin_d2=4.0).associate(obs, bel)
    assert decisions(strict) == [(Decision.REJECTED, None)]


#: a landmark 6 m ahead and one at the same range 0.32 rad (1.9 m) to its left
LOOK_ALIKE = [[6.0, 0.0], [6.0 * math.cos(0.32), 6.0 * math.sin(0.32)]]


def _after_a_blind_turn(stamp_s: float) -> tuple[Observations, LandmarkBelief]:
    """One landmark seen at 6 m straight ahead while the belief's heading is 0.32 rad off: the
    drifted heading predicts a landmark 1.9 m to the side of the seen one where the seen one is,
    and the seen one still inside its gate (``d2`` about 12)."""
    truth = Pose2.identity()
    bel = belief(Pose2(0.0, 0.0, 0.32), LOOK_ALIKE, pose_std=(0.05, 0.05, 0.09))
    obs = observe(truth, [[6.0, 0.0]])
    return dataclasses.replace(obs, stamp_ns=int(stamp_s * 1e9)), bel


def test_jcbb_after_a_blind_stretch_rejects_a_sighting_two_parts_of_the_map_explain() -> None:
    obs, bel = _after_a_blind_turn(0.0)
    d2 = innovations(obs, bel).d2[0]
    assert d2[1] < 1.0 < 4.0 < d2[0] < 16.0  # the wrong one fits best, the right one gates
    seen = observe(Pose2.identity(), LOOK_ALIKE)  # both seen at t = 0 s
    fields = {"jcbb_ambiguity_margin_d2": 4.0, "jcbb_ambiguity_radius_m": 0.5}
    for after, expected in ((None, (Decision.MATCHED, 11)), (20.0, (Decision.REJECTED, None))):
        policy = jcbb(jcbb_reacquire_after_s=after, **fields)
        first = policy.associate(seen, belief(Pose2.identity(), LOOK_ALIKE))
        assert decisions(first) == [(Decision.MATCHED, 10), (Decision.MATCHED, 11)]
        soon = policy.associate(_after_a_blind_turn(5.0)[0], bel)  # not blind: margin 4
        assert decisions(soon) == [(Decision.MATCHED, 11)]
        late = policy.associate(_after_a_blind_turn(30.0)[0], bel)  # 25 s without a pairing
        assert decisions(late) == [expected]
    assert policy.diagnostics()["jcbb_reacquire_searches"] == 1
    assert policy.diagnostics()["jcbb_reacquire_dropped"] == 1
    # a batch of two is left to the joint test and the usual margin, and a pairing kept ends
    # the re-acquisition: the next lone sighting is judged with the usual margin again
    right = policy.associate(
        dataclasses.replace(seen, stamp_ns=31 * 10**9), belief(Pose2.identity(), LOOK_ALIKE)
    )
    assert decisions(right) == [(Decision.MATCHED, 10), (Decision.MATCHED, 11)]
    again = policy.associate(_after_a_blind_turn(32.0)[0], bel)
    assert decisions(again) == [(Decision.MATCHED, 11)]
    assert policy.diagnostics()["jcbb_reacquire_searches"] == 1


def _joint_d2(obs: Observations, bel: LandmarkBelief, pairs: list[tuple[int, int]]) -> float:
    """Joint D2 of ``pairs`` (observation, landmark index) straight from its definition."""
    assert bel.joint_hph is not None
    inn = innovations(obs, bel)
    c = np.array(bel.joint_hph([j for _, j in pairs]), dtype=np.float64)
    for t, (i, _) in enumerate(pairs):
        c[2 * t : 2 * t + 2, 2 * t : 2 * t + 2] += obs.cov[i]
    nu = np.concatenate([inn.y[i, j] for i, j in pairs])
    return float(nu @ np.linalg.solve(c, nu))


def test_jcbb_priced_unpaired_observation_stops_a_shifted_pattern() -> None:
    """Two landmarks 0.2 m apart in a row are mapped; the robot sees the second and an unmapped
    third one 0.2 m further on.  Shifting the row by one place pairs both observations, which
    the classic JCBB prefers (most pairings); its joint D2 is ~9.6 against ~0 for pairing the
    one that is really there.  Priced at 8, leaving the new one unpaired is the better
    hypothesis; at 16 the shift still pays."""
    pose = Pose2.identity()
    bel = belief(pose, [[2.0, 0.0], [2.0, 0.2]], pose_std=(0.02, 0.02, 0.03), landmark_std=0.02)
    obs = observe(pose, [[2.0, 0.2], [2.0, 0.4]])
    shifted = _joint_d2(obs, bel, [(0, 0), (1, 1)])
    right = _joint_d2(obs, bel, [(0, 1)])
    assert 8.0 < shifted - right < 16.0
    assert shifted < chi2.ppf(0.999, 4)
    classic = jcbb().associate(obs, bel)
    assert decisions(classic) == [(Decision.MATCHED, 10), (Decision.MATCHED, 11)]
    priced = jcbb(jcbb_unpaired_cost_d2=8.0).associate(obs, bel)
    assert decisions(priced) == [(Decision.MATCHED, 11), (Decision.REJECTED, None)]
    dear = jcbb(jcbb_unpaired_cost_d2=16.0).associate(obs, bel)
    assert decisions(dear) == [(Decision.MATCHED, 10), (Decision.MATCHED, 11)]


@pytest.mark.parametrize("seed", range(12))
def test_jcbb_priced_search_finds_the_least_cost_hypothesis(seed: int) -> None:
    """Branch and bound against brute force: of every one-to-one hypothesis whose pairings are
    individually compatible and whose prefixes (in the search's order) pass the joint gates,
    the policy returns the one of least ``D2 + cost * unpaired``."""
    rng = np.random.default_rng(seed)
    pose = Pose2.identity()
    lm = rng.uniform([1.5, -1.0], [4.0, 1.0], size=(5, 2))
    bel = belief(pose, lm, pose_std=(0.1, 0.1, 0.08), landmark_std=0.05)
    seen = lm[rng.choice(5, size=3, replace=False)] + rng.normal(0.0, 0.15, (3, 2))
    obs = observe(pose, seen)
    cost = 6.0
    policy = jcbb(jcbb_unpaired_cost_d2=cost)
    d2 = innovations(obs, bel).d2
    gate = policy.config.match_gate_d2
    cands = [[None, *np.flatnonzero(d2[i] < gate).tolist()] for i in range(3)]
    pairable = sorted((i for i in range(3) if len(cands[i]) > 1), key=lambda i: len(cands[i]))
    gates = chi2.ppf(0.999, 2 * np.arange(1, 4))
    best: tuple[float, list[tuple[int, int]]] = (math.inf, [])
    for choice in itertools.product(*(cands[i] for i in pairable)):
        pairs = [(i, j) for i, j in zip(pairable, choice, strict=True) if j is not None]
        if len({j for _, j in pairs}) < len(pairs):
            continue
        prefix = [_joint_d2(obs, bel, pairs[: t + 1]) for t in range(len(pairs))]
        if any(p >= g for p, g in zip(prefix, gates, strict=False)):
            continue
        score = (prefix[-1] if pairs else 0.0) + cost * (len(pairable) - len(pairs))
        if score < best[0]:
            best = (score, pairs)
    out = policy.associate(obs, bel)
    got = sorted(
        (a.index, int(a.landmark_id) - 10)
        for a in out
        if a.decision is Decision.MATCHED and a.landmark_id is not None
    )
    assert got == sorted(best[1]), (got, best)


def test_jcbb_needs_the_joint_covariance() -> None:
    full = belief(Pose2.identity(), [[2.0, 0.0]])
    bare = LandmarkBelief(full.pose, full.landmark_ids, full.positions, full.predicted, full.hph)
    with pytest.raises(InputError, match="joint_hph"):
        jcbb().associate(observe(Pose2.identity(), [[2.0, 0.0]]), bare)


# --------------------------------------------------------------------------------------------
# config and bad input
# --------------------------------------------------------------------------------------------


def test_make_policy_builds_each_policy_from_config() -> None:
    for name, cls in (
        ("known", GatedKnownPolicy),  # gated by default (known_gate_d2)
        ("nearest", NearestPolicy),
        ("mahalanobis", MahalanobisPolicy),
        ("jcbb", JcbbPolicy),
    ):
        policy = make_policy(build(AssociationConfig, {"policy": name}))
        assert isinstance(policy, cls)
        assert policy.name == name
    jc = make_policy(
        AssociationConfig(
            policy="jcbb",
            match_gate_d2=9.0,
            jcbb_max_nodes=7,
            jcbb_ambiguity_margin_d2=4.0,
            jcbb_ambiguity_radius_m=0.5,
            jcbb_unpaired_cost_d2=16.0,
        )
    )
    assert isinstance(jc, JcbbPolicy)
    assert (jc.config.match_gate_d2, jc.config.jcbb_max_nodes) == (9.0, 7)
    assert (jc.config.jcbb_ambiguity_margin_d2, jc.config.jcbb_ambiguity_radius_m) == (4.0, 0.5)
    assert jc.config.jcbb_unpaired_cost_d2 == 16.0


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match="policy"):
        build(AssociationConfig, {"policy": "closest"})
    with pytest.raises(ConfigError, match="new_gate_d2"):
        AssociationConfig(match_gate_d2=50.0, new_gate_d2=10.0)
    with pytest.raises(ConfigError, match="jcbb_confidence"):
        AssociationConfig(jcbb_confidence=1.0)
    with pytest.raises(ConfigError, match="jcbb_ambiguity_margin_d2"):
        AssociationConfig(jcbb_ambiguity_margin_d2=-1.0)
    with pytest.raises(ConfigError, match="jcbb_ambiguity_radius_m"):
        build(AssociationConfig, {"jcbb_ambiguity_radius_m": float("nan")})
    with pytest.raises(ConfigError, match="jcbb_unpaired_cost_d2"):
        AssociationConfig(jcbb_unpaired_cost_d2=0.0)
    with pytest.raises(ConfigError, match="jcbb_unpaired_cost_d2"):
        build(AssociationConfig, {"jcbb_unpaired_cost_d2": float("nan")})


def test_malformed_observations_and_beliefs_are_input_errors() -> None:
    bel = belief(Pose2.identity(), [[2.0, 0.0]])
    bad_cov = Observations(0, np.array([1.0]), np.array([0.0]), np.eye(2))
    with pytest.raises(InputError, match="cov"):
        MahalanobisPolicy(DEFAULTS).associate(bad_cov, bel)
    nan_obs = Observations(0, np.array([np.nan]), np.array([0.0]), R_OBS[None])
    with pytest.raises(InputError, match="finite"):
        NearestPolicy(DEFAULTS).associate(nan_obs, bel)
    broken = LandmarkBelief(
        bel.pose, bel.landmark_ids, bel.positions, bel.predicted, np.zeros((2, 2, 2))
    )
    with pytest.raises(InputError, match="hph"):
        MahalanobisPolicy(DEFAULTS).associate(observe(Pose2.identity(), [[2.0, 0.0]]), broken)


def test_association_config_round_trips_through_the_parameter_loader() -> None:
    from twinslam.frontend.config import to_dict

    cfg = AssociationConfig(policy="jcbb", new_gate_d2=64.0, jcbb_max_nodes=500)
    assert build(AssociationConfig, to_dict(cfg)) == cfg

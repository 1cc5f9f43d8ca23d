"""The batch smoother's re-association of rejected observations (graph/reassociation.py)."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from twinslam.compare.runner import run
from twinslam.frontend.association import Association, KnownPolicy, LandmarkBelief
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.pipeline import FrontEnd
from twinslam.frontend.types import Decision, ObservationOutcome, Observations
from twinslam.graph.batch import HeldRecord
from twinslam.graph.reassociation import FitCriteria, HeldObservation, place, unmatch
from twinslam.graph.slam import GraphConfig, GraphSlam
from twinslam.sim.run import simulate

R = np.diag([0.01**2, 0.005**2])  # (range, bearing)
POSES = [gtsam.Pose2(0.0, 0.0, 0.0), gtsam.Pose2(0.5, 0.0, 0.1)]
MARKS = [np.array([3.0, 0.0]), np.array([3.0, 0.15]), np.array([0.0, 3.0])]


def _measure(pose: gtsam.Pose2, point: np.ndarray) -> tuple[float, float]:
    local = pose.transformTo(point)
    return float(np.hypot(*local)), float(math.atan2(local[1], local[0]))


def _solved() -> tuple[gtsam.Values, gtsam.Marginals]:
    """Two poses seeing three landmarks (two of them 0.15 m apart) without noise."""
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose2(X(0), POSES[0], gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)))
    graph.add(
        gtsam.BetweenFactorPose2(
            X(0), X(1), POSES[0].between(POSES[1]), gtsam.noiseModel.Isotropic.Sigma(3, 0.01)
        )
    )
    noise = gtsam.noiseModel.Gaussian.Covariance(R[::-1, ::-1].copy())
    values = gtsam.Values()
    for k, pose in enumerate(POSES):
        values.insert(X(k), pose)
        for j, point in enumerate(MARKS):
            r, b = _measure(pose, point)
            graph.add(gtsam.BearingRangeFactor2D(X(k), L(j), gtsam.Rot2(b), r, noise))
    for j, point in enumerate(MARKS):
        values.insert(L(j), point)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    return result, gtsam.Marginals(graph, result)


def _held(frame: int, k: int, point: np.ndarray, index: int = 0) -> HeldObservation:
    r, b = _measure(POSES[k], point)
    return HeldObservation(1000 * frame, index, frame, X(k), r, b, R.copy(), R.copy())


def test_a_held_observation_goes_to_the_one_landmark_it_fits() -> None:
    values, marginals = _solved()
    held = [
        _held(0, 1, MARKS[2]),  # fits landmark 2 alone: placed
        _held(1, 0, np.array([3.0, 0.075])),  # halfway between 0 and 1: ambiguous
        _held(2, 0, np.array([6.0, 6.0])),  # next to nothing: left out
        _held(3, 0, MARKS[2]),  # its frame already observed landmark 2: left out
        _held(4, 1, MARKS[0], 0),  # two of one frame want landmark 0: the closer gets it
        _held(4, 1, MARKS[0] + np.array([0.0, -0.02]), 1),
    ]
    claimed = {3: {2}}
    placed = place(held, values, marginals, [0, 1, 2], claimed, FitCriteria(16.0, 4.0, 2.0))
    assert placed == {0: 2, 4: 0}
    # a margin no rival can clear leaves every observation with a rival in the pre-gate; the
    # one whose landmark stands alone within it has none
    strict = place(held, values, marginals, [0, 1, 2], claimed, FitCriteria(16.0, 1e6, 2.0))
    assert strict == {0: 2}


def test_the_test_takes_one_measurement_s_spread() -> None:
    """A held observation 0.01 rad from landmark 0 and 0.04 rad from its neighbour, its
    factor's covariance inflated 25 times: judged at that covariance the neighbour is within
    the margin; at one measurement's own spread (1/25 of it) landmark 0 is the clear best."""
    values, marginals = _solved()
    r, b = _measure(POSES[0], np.array([3.0, 0.03]))
    criteria = FitCriteria(16.0, 4.0, 2.0)
    inflated = [HeldObservation(0, 0, 0, X(0), r, b, 25.0 * R, 25.0 * R)]
    own = [HeldObservation(0, 0, 0, X(0), r, b, 25.0 * R, R.copy())]
    assert place(inflated, values, marginals, [0, 1, 2], {}, criteria) == {}
    assert place(own, values, marginals, [0, 1, 2], {}, criteria) == {0: 0}
    assert unmatch([(own[0], 0)], values, marginals, [0, 1, 2], criteria) == []
    assert unmatch([(inflated[0], 0)], values, marginals, [0, 1, 2], criteria) == [0]


def test_the_record_keeps_the_factor_s_and_one_measurement_s_covariance() -> None:
    """What the graph keeps for the batch: the factor takes ``cov``, the test
    ``Observations.one_measurement_cov`` (``single_cov`` where the noise model gives it)."""
    cov = np.repeat((25.0 * R)[None], 2, axis=0)
    single = np.repeat(R[None], 2, axis=0)
    outcomes = [ObservationOutcome(0, Decision.REJECTED, None),
                ObservationOutcome(1, Decision.MATCHED, 7)]
    for given, expected in ((single, R), (None, 25.0 * R)):
        obs = Observations(5, np.array([1.0, 2.0]), np.array([0.1, -0.2]), cov,
                           single_cov=given)
        record = HeldRecord()
        record.add_frame(obs, outcomes, X(3), {7: 0}, [(1, 0, 12)])
        (held,) = record.held
        ((match, j, factor),) = record.matches
        assert (held.index, held.pose_key, match.index, j, factor) == (0, X(3), 1, 0, 12)
        assert record.claimed == {0: {0}}
        for o in (held, match):
            np.testing.assert_array_equal(o.cov, 25.0 * R)
            np.testing.assert_array_equal(o.single_cov, expected)


def test_a_match_is_taken_out_unless_its_own_landmark_fits_best_by_the_margin() -> None:
    values, marginals = _solved()
    matches = [
        (_held(0, 1, MARKS[2]), 2),  # its own landmark, alone: kept
        (_held(1, 0, MARKS[0]), 0),  # its own landmark, the neighbour 10 sigma off: kept
        (_held(2, 0, MARKS[0]), 1),  # the neighbour fits better: out
        (_held(3, 0, np.array([3.0, 0.075])), 0),  # halfway between the two: out
        (_held(4, 0, np.array([6.0, 6.0])), 2),  # its landmark far beyond the gate: out
    ]
    out = unmatch(matches, values, marginals, [0, 1, 2], FitCriteria(16.0, 4.0, 2.0))
    assert out == [2, 3, 4]


class EveryTenthFrameWrong:
    """Association by the simulator's ids, except that in every tenth frame the first
    observation of a mapped landmark is matched to the next mapped landmark not seen in that
    frame: wrong matches the policy made online."""

    name = "scripted"

    def __init__(self) -> None:
        self.frames = 0
        self.wrong: set[tuple[int, int]] = set()

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        assert observations.ids is not None
        self.frames += 1
        mapped = sorted(set(belief.landmark_ids.tolist()))
        ids = observations.ids.tolist()
        out = []
        for i, k in enumerate(ids):
            if k not in mapped:
                out.append(Association(i, Decision.NEW, k))
                continue
            lid = k
            if self.frames % 10 == 0 and i == 0:
                other = mapped[(mapped.index(k) + 1) % len(mapped)]
                if other not in ids:
                    lid = other
                    self.wrong.add((observations.stamp_ns, i))
            out.append(Association(i, Decision.MATCHED, lid))
        return out


def test_the_smoother_takes_out_the_wrong_matches() -> None:
    rec = simulate("landmark_field", seed=3, duration_s=60.0)
    assert rec.true_landmarks is not None
    truth = {
        int(i): p for i, p in zip(rec.true_landmarks.ids, rec.true_landmarks.positions, strict=True)
    }

    def graph(recheck: bool) -> tuple[GraphSlam, EveryTenthFrameWrong]:
        policy = EveryTenthFrameWrong()
        slam = GraphSlam(
            GraphConfig(batch_reassociation_gate_d2=16.0, batch_recheck_matches=recheck),
            initial_pose=rec.initial_pose,
            initial_cov=np.eye(3) * 1e-8,
            policy=policy,
        )
        return slam, policy

    on, policy = graph(True)
    result = run(rec, FrontEnd(rec, sensor="fake"), [on], progress=False)
    smoothed = result.estimators["graph_batch"]
    out = {(stamp, index) for stamp, index, _ in smoothed.unmatched}
    assert len(policy.wrong) >= 5
    assert policy.wrong <= out  # every wrong match is taken out
    assert smoothed.extra["unmatched"] == len(out)
    # right matches the distorted first solution made doubtful are placed again, each with
    # its own landmark: what the smoother scores holds no wrong assignment
    online = result.estimators["graph"].associations
    assert len(smoothed.associations) == len(online) - len(out) + len(smoothed.reassociated)
    assert all(t == lid for t, lid in smoothed.associations)
    # and the map is better for it; off by default
    off, _ = graph(False)
    run(rec, FrontEnd(rec, sensor="fake"), [off], progress=False, batch=False)
    assert off.batch().unmatched == ()
    assert _map_error(on, truth) < _map_error(off, truth)


class EveryThirdFrameRejected:
    """Association by the simulator's ids, but every third frame is rejected whole: a policy
    that could not decide there (the batch smoother can)."""

    name = "scripted"

    def __init__(self) -> None:
        self.frames = 0

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        assert observations.ids is not None
        self.frames += 1
        mapped = set(belief.landmark_ids.tolist())
        out = []
        for i, k in enumerate(observations.ids.tolist()):
            if self.frames % 3 == 0:
                out.append(Association(i, Decision.REJECTED, None))
            else:
                out.append(Association(i, Decision.MATCHED if k in mapped else Decision.NEW, k))
        return out


def _map_error(slam: GraphSlam, truth: dict[int, np.ndarray]) -> float:
    est = slam.batch().estimate
    err = [est.landmarks[t] - truth[int(i)] for t, i in enumerate(est.landmark_ids)]
    return float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))


def test_the_smoother_places_the_rejected_observations_and_scores_them() -> None:
    rec = simulate("landmark_field", seed=3, duration_s=60.0)
    assert rec.true_landmarks is not None
    truth = {
        int(i): p for i, p in zip(rec.true_landmarks.ids, rec.true_landmarks.positions, strict=True)
    }
    cov0 = np.eye(3) * 1e-8

    def graph(gate: float, policy: object) -> GraphSlam:
        return GraphSlam(
            GraphConfig(batch_reassociation_gate_d2=gate),
            initial_pose=rec.initial_pose,
            initial_cov=cov0,
            policy=policy,  # type: ignore[arg-type]
        )

    on = graph(16.0, EveryThirdFrameRejected())
    result = run(rec, FrontEnd(rec, sensor="fake"), [on], progress=False)
    online = result.estimators["graph"].associations
    smoothed = result.estimators["graph_batch"]
    rejected = sum(
        o.decision is Decision.REJECTED
        for r in result.estimators["graph"].reports
        for o in r.outcomes
    )
    placed = smoothed.extra["reassociated"]
    assert rejected > 100
    assert placed >= 0.9 * rejected, (placed, rejected)
    # every placed observation is scored, and each went to its own landmark
    assert len(smoothed.associations) == len(online) + placed
    assert all(t == lid for t, lid in smoothed.associations)
    # the run names them: each one a rejected observation of its update
    rejected_keys = {
        (r.stamp_ns, o.index)
        for r in result.estimators["graph"].reports
        for o in r.outcomes
        if o.decision is Decision.REJECTED
    }
    assert len(smoothed.reassociated) == placed
    assert {(stamp, index) for stamp, index, _ in smoothed.reassociated} <= rejected_keys
    # the extra observations sharpen the map
    off = graph(0.0, EveryThirdFrameRejected())
    run(rec, FrontEnd(rec, sensor="fake"), [off], progress=False, batch=False)
    assert off.batch().reassociated == ()
    assert _map_error(on, truth) < _map_error(off, truth)


def test_known_association_and_the_default_keep_nothing_back() -> None:
    rec = simulate("landmark_field", seed=3, duration_s=20.0)
    for config, policy in (
        (GraphConfig(batch_reassociation_gate_d2=16.0), KnownPolicy()),
        (GraphConfig(), EveryThirdFrameRejected()),
    ):
        slam = GraphSlam(
            config,
            initial_pose=rec.initial_pose,
            initial_cov=np.eye(3) * 1e-8,
            policy=policy,
        )
        run(rec, FrontEnd(rec, sensor="fake"), [slam], progress=False, batch=False)
        assert slam.batch().reassociated == ()


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match="batch_reassociation_gate_d2"):
        GraphConfig(batch_reassociation_gate_d2=-1.0)
    with pytest.raises(ConfigError, match="batch_reassociation_margin_d2"):
        GraphConfig(batch_reassociation_margin_d2=float("nan"))
    with pytest.raises(ConfigError, match="batch_reassociation_rounds"):
        GraphConfig(batch_reassociation_rounds=0)
    with pytest.raises(ConfigError, match="batch_recheck_matches"):
        GraphConfig(batch_recheck_matches="yes")  # type: ignore[arg-type]

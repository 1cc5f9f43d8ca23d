"""The GTSAM back end: noise conversions, keyframes, iSAM2 bookkeeping, failures, batch."""

from __future__ import annotations

import math
from collections.abc import Sequence

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X
from hypothesis import given, settings
from hypothesis import strategies as st

from twinslam.frontend.association import Association, LandmarkBelief
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import (
    Decision,
    FloatArray,
    Observations,
    OdometryStep,
)
from twinslam.graph.errors import GraphError, GraphInputError, GraphSolveError
from twinslam.graph.keyframes import PendingOdometry
from twinslam.graph.noise import (
    adjoint,
    floor_covariance,
    from_gtsam,
    increment_tangent_cov,
    range_bearing_jacobians,
    range_bearing_noise,
    tangent_to_world_cov,
    to_gtsam,
    world_to_tangent_cov,
)
from twinslam.graph.slam import GraphConfig, GraphSlam

RNG_SEED = 7
P0 = np.diag([1e-4, 2e-4, 3e-4])
STEP_COV = np.array([[4e-6, 1e-7, 2e-7], [1e-7, 1e-6, 3e-7], [2e-7, 3e-7, 9e-6]])
RB_COV = np.diag([0.02**2, 0.01**2])  # (range, bearing)
LANDMARKS = {3: (1.5, 0.5), 8: (0.2, 1.8), 11: (-1.0, 0.4), 20: (0.8, -1.2)}


class KnownIds:
    """Known association from the sensor's ids (the front end's ``known`` policy's rule)."""

    name = "known"

    def __init__(self) -> None:
        self.beliefs: list[LandmarkBelief] = []

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        self.beliefs.append(belief)
        assert observations.ids is not None
        mapped = set(belief.landmark_ids.tolist())
        return [
            Association(i, Decision.MATCHED if int(k) in mapped else Decision.NEW, int(k))
            for i, k in enumerate(observations.ids)
        ]


def tangent_error(a: Pose2, b: Pose2) -> FloatArray:
    """GTSAM's ``Log(a^-1 b)``."""
    return np.asarray(gtsam.Pose2.Logmap(to_gtsam(a).between(to_gtsam(b))))


def step(k: int, delta: Pose2, odom: Pose2, cov: FloatArray = STEP_COV) -> OdometryStep:
    return OdometryStep((k + 1) * 20_000_000, k * 20_000_000, delta, cov, odom)


def observe(
    pose: Pose2, stamp_ns: int, ids: Sequence[int], cov: FloatArray = RB_COV
) -> Observations:
    pts = np.array([LANDMARKS[i] for i in ids], dtype=np.float64)
    local = pose.inverse().apply(pts)
    return Observations(
        stamp_ns,
        np.hypot(local[:, 0], local[:, 1]),
        np.arctan2(local[:, 1], local[:, 0]),
        np.repeat(cov[None], len(ids), axis=0),
        np.array(ids, dtype=np.int64),
    )


def drive(
    slam: GraphSlam, n_steps: int, *, obs_every: int = 5, start: Pose2 | None = None
) -> Pose2:
    """A noise-free arc with every landmark observed every ``obs_every`` steps."""
    delta = Pose2(0.04, 0.0, 0.03)
    pose = start or Pose2(0.0, 0.0, 0.0)
    for k in range(n_steps):
        pose = pose @ delta
        slam.predict(step(k, delta, pose))
        if (k + 1) % obs_every == 0:
            slam.update(observe(pose, (k + 1) * 20_000_000, sorted(LANDMARKS)))
    return pose


def new_slam(config: GraphConfig | None = None, pose: Pose2 | None = None) -> GraphSlam:
    return GraphSlam(
        config or GraphConfig(),
        initial_pose=pose or Pose2(0.0, 0.0, 0.0),
        initial_cov=P0,
        policy=KnownIds(),
    )


def numeric_jacobian(f, x0: FloatArray, h: float = 1e-6) -> FloatArray:
    cols = []
    for i in range(len(x0)):
        e = np.zeros(len(x0))
        e[i] = h
        cols.append((np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * h))
    return np.column_stack(cols)


# ------------------------------------------------------------------------------------------
# conversions
# ------------------------------------------------------------------------------------------


def test_increment_cov_is_the_logmap_jacobian_of_additive_noise() -> None:
    delta = Pose2(0.3, -0.1, 0.7)

    def err(e: FloatArray) -> FloatArray:
        return tangent_error(delta, Pose2(delta.x + e[0], delta.y + e[1], delta.theta + e[2]))

    jac = numeric_jacobian(err, np.zeros(3))
    c, s = math.cos(delta.theta), math.sin(delta.theta)
    np.testing.assert_allclose(jac, [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]], atol=1e-8)
    np.testing.assert_allclose(increment_tangent_cov(delta, STEP_COV), jac @ STEP_COV @ jac.T,
                               rtol=1e-7, atol=1e-15)


def test_composed_steps_give_the_between_factor_cov_of_finite_differences() -> None:
    """The front end's composer followed by the one conversion to GTSAM's tangent space is
    the first-order covariance of ``Log((d1 d2)^-1 (d1 + e1)(d2 + e2))``."""
    d1, d2 = Pose2(0.2, 0.05, 0.4), Pose2(0.1, -0.02, -0.3)
    q1, q2 = STEP_COV, 2.0 * STEP_COV.T

    def err(e: FloatArray) -> FloatArray:
        a = Pose2(d1.x + e[0], d1.y + e[1], d1.theta + e[2])
        b = Pose2(d2.x + e[3], d2.y + e[4], d2.theta + e[5])
        return tangent_error(d1 @ d2, a @ b)

    jac = numeric_jacobian(err, np.zeros(6))
    q = np.zeros((6, 6))
    q[:3, :3], q[3:, 3:] = q1, q2
    pending = PendingOdometry().add(step(0, d1, d1, q1)).add(step(1, d2, d1 @ d2, q2))
    assert pending.delta.distance_to(d1 @ d2) < 1e-15
    np.testing.assert_allclose(pending.cov, jac @ q @ jac.T, rtol=1e-6, atol=1e-14)


def test_composing_then_converting_equals_converting_then_composing() -> None:
    """``A_{D d} (F Q_D F^T + G Q_d G^T) A_{D d}^T = Ad(d^-1) A_D Q_D A_D^T Ad(d^-1)^T +
    A_d Q_d A_d^T``: the two first-order propagations are the same linear map (graph/noise.py)."""
    rng = np.random.default_rng(RNG_SEED)
    pending = PendingOdometry()
    tangent = np.zeros((3, 3))
    for k in range(20):
        d = Pose2(*rng.uniform([-0.1, -0.05, -0.5], [0.2, 0.05, 0.5]))
        m = rng.normal(size=(3, 3))
        q = 1e-4 * (m @ m.T)
        ad = adjoint(d.inverse())
        tangent = ad @ tangent @ ad.T + increment_tangent_cov(d, q)
        pending = pending.add(step(k, d, d, q))
        np.testing.assert_allclose(pending.cov, tangent, rtol=1e-12, atol=1e-18)


def test_adjoint_equals_gtsam() -> None:
    p = Pose2(1.2, -0.7, 2.1)
    np.testing.assert_allclose(adjoint(p), to_gtsam(p).AdjointMap(), atol=1e-15)


def test_world_and_tangent_covariances_are_related_by_the_retract_jacobian() -> None:
    pose = Pose2(0.4, -1.0, 2.5)

    def world(xi: FloatArray) -> FloatArray:
        q = from_gtsam(to_gtsam(pose).retract(xi))
        return np.array([q.x, q.y, wrap_angle(q.theta - pose.theta)])

    m = numeric_jacobian(world, np.zeros(3))
    tan = np.array([[2e-4, 5e-5, 1e-5], [5e-5, 3e-4, -2e-5], [1e-5, -2e-5, 1e-4]])
    np.testing.assert_allclose(tangent_to_world_cov(pose, tan), m @ tan @ m.T, atol=1e-12)
    np.testing.assert_allclose(world_to_tangent_cov(pose, tangent_to_world_cov(pose, tan)), tan,
                               atol=1e-18)


def test_range_bearing_jacobians_match_gtsam_factor_linearisation() -> None:
    pose, lm = Pose2(0.3, 0.2, 0.9), np.array([1.4, 1.9])
    z_hat, h_pose, h_l = range_bearing_jacobians(pose, lm)
    d = pose.inverse().apply(lm)
    assert z_hat[0] == pytest.approx(math.hypot(*d))
    assert z_hat[1] == pytest.approx(math.atan2(d[1], d[0]))
    factor = gtsam.BearingRangeFactor2D(
        X(0), L(0), gtsam.Rot2(0.0), 1.0, gtsam.noiseModel.Unit.Create(2)
    )
    values = gtsam.Values()
    values.insert(X(0), to_gtsam(pose))
    values.insert(L(0), lm)
    lin = factor.linearize(values)
    a = np.asarray(lin.jacobian()[0])  # rows (bearing, range), columns [X(0) | L(0)]
    np.testing.assert_allclose(a[::-1, :3], h_pose, atol=1e-9)
    np.testing.assert_allclose(a[::-1, 3:], h_l, atol=1e-9)

    def h_of_xi(xi: FloatArray) -> FloatArray:
        return range_bearing_jacobians(from_gtsam(to_gtsam(pose).retract(xi)), lm)[0]

    np.testing.assert_allclose(numeric_jacobian(h_of_xi, np.zeros(3)), h_pose, atol=1e-8)


def test_range_bearing_noise_is_in_gtsam_bearing_range_order() -> None:
    diag = range_bearing_noise(np.diag([0.05**2, 0.01**2]))
    np.testing.assert_allclose(diag.sigmas(), [0.01, 0.05])
    full = np.array([[4e-4, 1e-5], [1e-5, 1e-4]])
    model = range_bearing_noise(full)
    assert isinstance(model, gtsam.noiseModel.Gaussian)
    np.testing.assert_allclose(np.asarray(model.covariance()), full[::-1, ::-1], rtol=1e-12)


angles = st.floats(-math.pi, math.pi)
small = st.floats(-0.5, 0.5)


@settings(max_examples=60, deadline=None)
@given(angles, small, small, angles, small, small, angles)
def test_tangent_world_round_trip_and_step_conversion_property(
    theta: float, ax: float, ay: float, dth: float, dx: float, dy: float, th2: float
) -> None:
    pose = Pose2(ax, ay, theta)
    a = np.array([[1.0, 0.2, -0.1], [0.0, 0.7, 0.3], [0.1, 0.0, 0.5]])
    cov = a @ a.T * 1e-4
    back = tangent_to_world_cov(pose, world_to_tangent_cov(pose, cov))
    np.testing.assert_allclose(back, cov, atol=1e-18)
    # a step's tangent covariance is its start-frame covariance seen from its end frame:
    # rotating the start frame to the world first and back from the end frame gives the same
    start = Pose2(dx, dy, th2)
    delta = Pose2(dx, dy, dth)
    world = tangent_to_world_cov(start, cov)  # additive noise in the start frame, to world
    via_world = world_to_tangent_cov(start @ delta, world)
    np.testing.assert_allclose(via_world, increment_tangent_cov(delta, cov), atol=1e-18)


def test_config_errors_name_the_field() -> None:
    from twinslam.frontend.config import build, to_dict

    config = build(GraphConfig, {"robust_kernel": "cauchy", "keyframe_distance_m": 0.3}, "graph")
    assert build(GraphConfig, to_dict(config)) == config
    with pytest.raises(ConfigError, match=r"graph\.robust_kernel"):
        build(GraphConfig, {"robust_kernel": "tukey"}, "graph")
    with pytest.raises(ConfigError, match="keyframe_distance_m"):
        GraphConfig(keyframe_distance_m=0.0)
    with pytest.raises(ConfigError, match="relinearize_skip"):
        GraphConfig(relinearize_skip=0)
    with pytest.raises(ConfigError, match="robust_kernel"):
        GraphConfig(robust_kernel="tukey")  # type: ignore[arg-type]
    with pytest.raises(GraphInputError, match="initial_cov"):
        GraphSlam(GraphConfig(), initial_pose=Pose2.identity(), initial_cov=-np.eye(3),
                  policy=KnownIds())
    exact = GraphSlam(GraphConfig(), initial_pose=Pose2.identity(), initial_cov=np.zeros((3, 3)),
                      policy=KnownIds())
    np.testing.assert_allclose(exact.estimate().pose_cov, 1e-12 * np.eye(3), rtol=1e-6)


def test_floor_covariance_changes_only_null_directions() -> None:
    pd = STEP_COV
    assert floor_covariance(pd, 1e-12) is pd
    singular = np.diag([1e-4, 0.0, 1e-6])
    out = floor_covariance(singular, 1e-12)
    np.testing.assert_allclose(out, np.diag([1e-4, 1e-12, 1e-6]), atol=1e-20)


# ------------------------------------------------------------------------------------------
# prior, keyframes, bookkeeping
# ------------------------------------------------------------------------------------------


def test_prior_is_the_world_frame_initial_covariance() -> None:
    pose = Pose2(1.0, 2.0, 2.2)
    cov = np.array([[1e-4, 2e-5, 1e-5], [2e-5, 3e-4, -1e-5], [1e-5, -1e-5, 2e-4]])
    slam = GraphSlam(GraphConfig(), initial_pose=pose, initial_cov=cov, policy=KnownIds())
    est = slam.estimate()
    np.testing.assert_allclose(est.pose_cov, cov, rtol=1e-9, atol=1e-15)
    assert est.pose == pose


def test_keyframes_by_distance_angle_and_observation_time() -> None:
    slam = new_slam(GraphConfig(keyframe_distance_m=0.2, keyframe_angle_rad=1.0))
    pose = Pose2.identity()
    straight = Pose2(0.05, 0.0, 0.0)
    for k in range(8):  # 0.4 m: a keyframe after 4 and after 8 steps
        pose = pose @ straight
        slam.predict(step(k, straight, pose))
    assert slam.keyframe_count == 3
    slam2 = new_slam(GraphConfig(keyframe_distance_m=10.0, keyframe_angle_rad=0.3))
    turn = Pose2(0.0, 0.0, 0.1)
    pose = Pose2.identity()
    for k in range(6):  # 0.6 rad: a keyframe after 3 and after 6 steps
        pose = pose @ turn
        slam2.predict(step(k, turn, pose))
    assert slam2.keyframe_count == 3
    # an observation makes a pose at its time; a second one with no motion in between does not
    pose = pose @ turn
    slam2.predict(step(6, turn, pose))
    slam2.update(observe(pose, 140_000_000, [3]))
    assert slam2.keyframe_count == 4
    slam2.update(observe(pose, 150_000_000, [8]))
    assert slam2.keyframe_count == 4
    assert slam2.landmark_count == 2


def test_empty_observations_still_make_a_keyframe() -> None:
    slam = new_slam()
    d = Pose2(0.04, 0.0, 0.03)
    slam.predict(step(0, d, d))
    empty = Observations(20_000_000, np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)),
                         np.zeros(0, dtype=np.int64))
    report = slam.update(empty)
    assert report.outcomes == ()
    assert slam.keyframe_count == 2
    assert slam.factor_graph().size() == 2
    assert slam.estimate().pose.distance_to(d) < 1e-12


def test_keyframe_odometry_equals_the_composed_steps() -> None:
    slam = new_slam(GraphConfig(keyframe_distance_m=0.2, keyframe_angle_rad=5.0))
    deltas = [Pose2(0.05, 0.0, 0.1), Pose2(0.06, 0.01, -0.05), Pose2(0.05, 0.0, 0.2),
              Pose2(0.07, 0.0, 0.0)]
    pose = Pose2.identity()
    acc, cov = Pose2.identity(), np.zeros((3, 3))
    for k, d in enumerate(deltas):
        pose = pose @ d
        slam.predict(step(k, d, pose))
        ad = adjoint(d.inverse())
        acc, cov = acc @ d, ad @ cov @ ad.T + increment_tangent_cov(d, STEP_COV)
    assert slam.keyframe_count == 2
    graph = slam.factor_graph()
    factor = graph.at(1)
    assert isinstance(factor, gtsam.BetweenFactorPose2)
    assert from_gtsam(factor.measured()).distance_to(acc) < 1e-15
    noise = factor.noiseModel()
    assert isinstance(noise, gtsam.noiseModel.Gaussian)
    np.testing.assert_allclose(np.asarray(noise.covariance()), cov, rtol=1e-9)


def test_isam2_gets_each_factor_once_and_each_landmark_once() -> None:
    slam = new_slam()
    drive(slam, 60, obs_every=5)
    n_obs = 12 * len(LANDMARKS)
    graph = slam.factor_graph()
    # prior + one odometry factor per keyframe after the first + one factor per observation
    assert graph.size() == 1 + (slam.keyframe_count - 1) + n_obs
    assert slam.isam_factor_count() == graph.size()
    seeds = slam.seed_values()
    assert seeds.size() == slam.keyframe_count + len(LANDMARKS)
    assert slam.landmark_count == len(LANDMARKS)
    est = slam.estimate()
    assert sorted(est.landmark_ids.tolist()) == sorted(LANDMARKS)
    for lid, xy in LANDMARKS.items():  # noise-free data: the map is exact
        np.testing.assert_allclose(est.landmark(lid), xy, atol=1e-9)


def test_estimate_covariance_is_the_rotated_marginal() -> None:
    slam = new_slam()
    final = drive(slam, 30)
    est = slam.estimate()
    assert est.pose.distance_to(final) < 1e-9
    marg = gtsam.Marginals(slam.factor_graph(), slam._isam.calculateEstimate())
    body = np.asarray(marg.marginalCovariance(X(slam.keyframe_count - 1)))
    np.testing.assert_allclose(est.pose_cov, tangent_to_world_cov(est.pose, body), rtol=1e-6)
    traj = slam.trajectory()
    assert len(traj) == slam.keyframe_count
    np.testing.assert_allclose(traj[-1].cov, est.pose_cov, rtol=1e-9)
    assert est.map_to_odom.distance_to(Pose2.identity()) < 1e-9


def test_belief_hph_equals_joint_marginal_with_pending_odometry() -> None:
    slam = new_slam()
    pose = drive(slam, 20)
    d = Pose2(0.04, 0.0, 0.03)
    for k in range(20, 23):  # pending odometry, no keyframe yet
        pose = pose @ d
        slam.predict(step(k, d, pose))
    belief = slam.belief()
    # reference: the same graph with the pending odometry as an explicit factor, batch marginals
    graph = slam.factor_graph()
    values = slam._isam.calculateEstimate()
    k = slam.keyframe_count
    pending = slam._vars.pending
    graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), to_gtsam(pending.delta),
                                       gtsam.noiseModel.Gaussian.Covariance(pending.cov)))
    values.insert(X(k), values.atPose2(X(k - 1)).compose(to_gtsam(pending.delta)))
    marg = gtsam.Marginals(graph, values)
    cur = from_gtsam(values.atPose2(X(k)))
    assert belief.pose.distance_to(cur) < 1e-9
    rows = []
    for c, lid in enumerate(belief.landmark_ids):
        key = slam.landmark_key(int(lid))
        sigma = np.asarray(marg.jointMarginalCovariance([X(k), key]).fullMatrix())
        z, hp, hl = range_bearing_jacobians(cur, values.atPoint2(key))
        h = np.hstack([hp, hl])
        np.testing.assert_allclose(belief.predicted[c], z, atol=1e-9)
        np.testing.assert_allclose(belief.hph[c], h @ sigma @ h.T, rtol=1e-5)
        rows.append((hp, hl, key))
    assert belief.joint_hph is not None
    keys = [X(k)] + [r[2] for r in rows]
    full = np.asarray(marg.jointMarginalCovariance(keys).fullMatrix())
    h = np.zeros((2 * len(rows), 3 + 2 * len(rows)))
    for c, (hp, hl, _) in enumerate(rows):
        h[2 * c : 2 * c + 2, :3] = hp
        h[2 * c : 2 * c + 2, 3 + 2 * c : 5 + 2 * c] = hl
    np.testing.assert_allclose(belief.joint_hph(list(range(len(rows)))), h @ full @ h.T,
                               rtol=1e-5, atol=1e-14)


def test_candidate_pre_gate_leaves_out_far_landmarks() -> None:
    config = GraphConfig(candidate_gate_m=0.5, candidate_sigmas=3.0)
    slam = new_slam(config)
    drive(slam, 10)
    est = slam.estimate()
    lone = Observations(500_000_000, np.array([1.0]), np.array([0.0]), RB_COV[None], None)
    near = est.pose.apply(np.array([1.0, 0.0]))
    belief = slam.belief(lone)
    dist = np.linalg.norm(est.landmarks - near, axis=1)
    sigma_xy = math.sqrt(np.linalg.eigvalsh(est.pose_cov[:2, :2])[-1])
    gate = 0.5 + 3.0 * (sigma_xy + 1.0 * math.sqrt(est.pose_cov[2, 2]))
    assert 0.5 < gate < 1.5
    assert sorted(belief.landmark_ids.tolist()) == sorted(est.landmark_ids[dist <= gate].tolist())
    assert 0 < len(belief) < len(LANDMARKS)


def test_update_reports_innovation_and_mahalanobis_distance() -> None:
    slam = new_slam()
    pose = drive(slam, 10)
    d = Pose2(0.04, 0.0, 0.03)
    pose = pose @ d
    slam.predict(step(10, d, pose))
    obs = observe(pose, 220_000_000, [3])
    obs = Observations(obs.stamp_ns, obs.range_m + 0.01, obs.bearing_rad, obs.cov, obs.ids)
    belief = slam.belief(obs)
    report = slam.update(obs)
    (out,) = report.matched()
    c = int(np.flatnonzero(belief.landmark_ids == 3)[0])
    s = belief.hph[c] + RB_COV
    assert out.innovation is not None
    assert out.innovation_cov is not None
    np.testing.assert_allclose(out.innovation, [0.01, 0.0], atol=1e-9)
    np.testing.assert_allclose(out.innovation_cov, s, rtol=1e-12)
    assert out.mahalanobis_sq == pytest.approx(0.01**2 * np.linalg.inv(s)[0, 0], rel=1e-9)


def test_shared_association_mode_uses_the_given_decisions() -> None:
    slam = new_slam()
    pose = Pose2(0.04, 0.0, 0.03)
    slam.predict(step(0, pose, pose))
    obs = observe(pose, 20_000_000, [3, 8, 11])
    given = [
        Association(0, Decision.NEW, 100),
        Association(1, Decision.REJECTED, None),
        Association(2, Decision.NEW, None),
    ]
    report = slam.update(obs, given)
    assert [o.decision for o in report.outcomes] == [Decision.NEW, Decision.REJECTED, Decision.NEW]
    assert report.outcomes[0].landmark_id == 100
    assert report.outcomes[2].landmark_id == 101
    assert slam.landmark_count == 2
    assert slam.factor_graph().size() == 1 + 1 + 2
    with pytest.raises(GraphInputError, match="not in the map"):
        slam.update(obs, [Association(i, Decision.MATCHED, 8) for i in range(3)])


def test_a_match_to_a_landmark_new_in_the_same_batch_is_refused() -> None:
    """The one rule of ``Observations.check_associations`` (the EKF's too): no policy could
    have compared an observation with a landmark that did not exist before the batch."""
    slam = new_slam()
    pose = Pose2(0.04, 0.0, 0.03)
    slam.predict(step(0, pose, pose))
    obs = observe(pose, 20_000_000, [3, 8])
    before = snapshot(slam)
    given = [Association(0, Decision.NEW, 3), Association(1, Decision.MATCHED, 3)]
    with pytest.raises(GraphInputError, match="created NEW in this batch"):
        slam.update(obs, given)
    assert snapshot(slam) == before

    class MatchesItsOwnNew(KnownIds):
        def associate(
            self, observations: Observations, belief: LandmarkBelief
        ) -> list[Association]:
            return given

    own = GraphSlam(GraphConfig(), initial_pose=Pose2.identity(), initial_cov=P0,
                    policy=MatchesItsOwnNew())
    own.predict(step(0, pose, pose))
    with pytest.raises(GraphInputError, match=r"policy 'known'.*created NEW in this batch"):
        own.update(obs)
    assert own.landmark_count == 0


# ------------------------------------------------------------------------------------------
# failures leave the graph unchanged
# ------------------------------------------------------------------------------------------


def snapshot(slam: GraphSlam) -> tuple[int, int, int, Pose2]:
    est = slam.estimate()
    return slam.keyframe_count, slam.landmark_count, slam.factor_graph().size(), est.pose


@pytest.mark.parametrize(
    ("range_m", "cov", "message"),
    [
        (0.0, RB_COV, "must be > 0"),
        (float("nan"), RB_COV, "not finite"),
        (1.0, np.array([[1e-4, 2e-4], [2e-4, 1e-4]]), "not positive definite"),
        (1.0, np.array([[1e-4, 0.0], [1e-6, 1e-4]]), "not symmetric"),
    ],
)
def test_bad_observations_are_rejected_before_gtsam(
    range_m: float, cov: FloatArray, message: str
) -> None:
    slam = new_slam()
    drive(slam, 10)
    d = Pose2(0.04, 0.0, 0.03)
    slam.predict(step(10, d, d))
    before = snapshot(slam)
    bad = Observations(300_000_000, np.array([1.0, range_m]), np.array([0.1, 0.2]),
                       np.stack([RB_COV, cov]), np.array([3, 8]))
    with pytest.raises(GraphInputError, match=message):
        slam.update(bad)
    assert snapshot(slam) == before


def test_bad_odometry_is_rejected() -> None:
    slam = new_slam()
    drive(slam, 10)
    before = snapshot(slam)
    with pytest.raises(GraphInputError, match="delta is not finite"):
        slam.predict(step(10, Pose2(float("nan"), 0.0, 0.0), Pose2.identity()))
    with pytest.raises(GraphInputError, match="positive semi-definite"):
        slam.predict(step(10, Pose2(0.1, 0.0, 0.0), Pose2.identity(), -STEP_COV))
    with pytest.raises(GraphInputError, match="before the previous step"):
        slam.predict(step(3, Pose2(0.1, 0.0, 0.0), Pose2.identity()))
    assert snapshot(slam) == before
    assert isinstance(GraphInputError("x"), GraphError)


def test_gtsam_failure_is_translated_and_the_graph_rebuilt() -> None:
    # Cholesky detects the near-singular system below; QR (the default) solves through it
    slam = new_slam(GraphConfig(factorization="cholesky"))
    pose = drive(slam, 10)
    d = Pose2(0.04, 0.0, 0.03)
    pose = pose @ d
    slam.predict(step(10, d, pose))
    before = snapshot(slam)
    # a new landmark whose range is worthless: under-constrained, GTSAM raises RuntimeError
    useless = Observations(220_000_000, np.array([2.0]), np.array([0.3]),
                           np.diag([1e16, 1e-4])[None], np.array([42]))
    with pytest.raises(GraphSolveError, match="landmark id 42"):
        slam.update(useless)
    assert snapshot(slam)[:3] == before[:3]
    assert snapshot(slam)[3].distance_to(before[3]) < 1e-6
    assert slam.isam_factor_count() == slam.factor_graph().size()
    # the rebuilt graph goes on working, the pending odometry included
    slam.update(observe(pose, 220_000_000, [3, 8]))
    assert slam.keyframe_count == before[0] + 1
    assert slam.estimate().pose.distance_to(pose) < 1e-6


# ------------------------------------------------------------------------------------------
# robust kernel and batch
# ------------------------------------------------------------------------------------------


def test_robust_kernel_limits_an_outlier() -> None:
    results = {}
    for kernel in ("none", "huber"):
        slam = new_slam(GraphConfig(robust_kernel=kernel))
        pose = drive(slam, 20)
        d = Pose2(0.04, 0.0, 0.03)
        pose = pose @ d
        slam.predict(step(20, d, pose))
        obs = observe(pose, 420_000_000, sorted(LANDMARKS))
        bad_range = obs.range_m.copy()
        bad_range[0] += 0.5  # a 25-sigma outlier
        slam.update(Observations(obs.stamp_ns, bad_range, obs.bearing_rad, obs.cov, obs.ids))
        factor = slam.factor_graph().at(slam.factor_graph().size() - 1)
        assert isinstance(factor, gtsam.NoiseModelFactor)
        results[kernel] = (slam.estimate().pose.distance_to(pose), factor.noiseModel())
    assert isinstance(results["huber"][1], gtsam.noiseModel.Robust)
    assert not isinstance(results["none"][1], gtsam.noiseModel.Robust)
    assert results["huber"][0] < 0.5 * results["none"][0]


def test_batch_is_warm_started_and_reported_separately() -> None:
    rng = np.random.default_rng(RNG_SEED)
    slam = new_slam(GraphConfig(relinearize_threshold=0.5, relinearize_skip=10))
    delta = Pose2(0.04, 0.0, 0.03)
    truth = Pose2.identity()
    odom = Pose2.identity()
    for k in range(80):
        truth = truth @ delta
        noisy = Pose2.from_array(delta.as_array() + rng.multivariate_normal(np.zeros(3), STEP_COV))
        odom = odom @ noisy
        slam.predict(step(k, noisy, odom))
        if (k + 1) % 5 == 0:
            obs = observe(truth, (k + 1) * 20_000_000, sorted(LANDMARKS))
            z = rng.multivariate_normal(np.zeros(2), RB_COV, size=len(obs))
            slam.update(Observations(obs.stamp_ns, obs.range_m + z[:, 0],
                                     obs.bearing_rad + z[:, 1], obs.cov, obs.ids))
    before = slam.factor_graph().size()
    result = slam.batch()
    assert slam.factor_graph().size() == before  # iSAM2's graph is untouched
    assert result.iterations >= 1
    assert result.final_error <= result.initial_error
    # the batch optimum: the gradient is zero, so a fresh optimisation does not move it
    graph = slam.factor_graph()
    values = gtsam.Values()
    for i, p in enumerate(result.trajectory[: slam.keyframe_count]):
        values.insert(X(i), to_gtsam(p.pose))
    for lid, xy in zip(result.estimate.landmark_ids, result.estimate.landmarks, strict=True):
        values.insert(slam.landmark_key(int(lid)), xy)
    assert graph.error(values) == pytest.approx(result.final_error, rel=1e-9)
    gn = gtsam.GaussNewtonOptimizer(graph, values).optimize()
    assert graph.error(gn) == pytest.approx(result.final_error, rel=1e-6)
    marg = gtsam.Marginals(graph, values)
    last = result.trajectory[-1]
    body = np.asarray(marg.marginalCovariance(X(slam.keyframe_count - 1)))
    np.testing.assert_allclose(last.cov, tangent_to_world_cov(last.pose, body), rtol=1e-6)
    assert result.estimate.pose.distance_to(slam.estimate().pose) < 0.01


# ------------------------------------------------------------------------------------------
# unknown association through the front end's policies, fed by the graph's own belief
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("policy", ["mahalanobis", "jcbb"])
def test_unknown_association_with_the_graph_belief(policy: str) -> None:
    from twinslam.frontend.association import AssociationConfig, make_policy
    from twinslam.frontend.measurements import observations_from_landmarks
    from twinslam.frontend.noise import RangeBearingNoise, WheelNoise
    from twinslam.frontend.odometry import WheelOdometry
    from twinslam.frontend.types import LandmarkSample, WheelSample
    from twinslam.sim.run import simulate

    rec = simulate("basic", seed=2)
    slam = GraphSlam(
        GraphConfig(),
        initial_pose=rec.initial_pose,
        initial_cov=np.diag([1e-6, 1e-6, 1e-6]),
        policy=make_policy(AssociationConfig(policy=policy)),  # type: ignore[arg-type]
    )
    odometry = WheelOdometry(rec.robot, WheelNoise(**rec.metadata["wheel_noise"]),
                             rec.initial_pose)
    noise = RangeBearingNoise(**rec.metadata["landmark_noise"])
    matched = 0
    for s in rec.samples:
        if isinstance(s, WheelSample):
            st = odometry.step(s)
            if st is not None:
                slam.predict(st)
        elif isinstance(s, LandmarkSample):
            o = observations_from_landmarks(s, noise)
            report = slam.update(Observations(o.stamp_ns, o.range_m, o.bearing_rad, o.cov))
            matched += report.count(Decision.MATCHED)
            for out in report.matched():  # NIS of a match: inside the policy's match gate
                assert out.mahalanobis_sq is not None
                assert out.mahalanobis_sq < 16.0
    assert rec.true_landmarks is not None
    assert slam.landmark_count == len(rec.true_landmarks.ids)
    assert matched > 100
    end = rec.truth()[-1].pose
    assert slam.estimate().pose.distance_to(end) < 0.01
    assert odometry.pose.distance_to(end) > 0.03


def test_estimate_between_keyframes_carries_the_pending_odometry() -> None:
    slam = new_slam()
    pose = drive(slam, 10)
    before = slam.estimate()
    d = Pose2(0.04, 0.0, 0.03)
    pose = pose @ d
    slam.predict(step(10, d, pose))
    after = slam.estimate()
    assert slam.keyframe_count == 3  # no new keyframe for one short step
    assert after.pose.distance_to(pose) < 1e-9
    expected = tangent_to_world_cov(
        after.pose,
        adjoint(d.inverse()) @ world_to_tangent_cov(before.pose, before.pose_cov)
        @ adjoint(d.inverse()).T + increment_tangent_cov(d, STEP_COV),
    )
    np.testing.assert_allclose(after.pose_cov, expected, rtol=1e-9, atol=1e-18)
    np.testing.assert_array_equal(after.landmarks, before.landmarks)
    assert after.stamp_ns == 220_000_000


def test_the_graph_declares_its_capabilities_and_returns_a_batch_solution() -> None:
    """What the runner asks by type: heading updates and a smoother whose ``batch()`` is a
    ``BatchSolution`` (its diagnostics also readable as attributes)."""
    from twinslam.frontend.backend import BatchSolution, HeadingUpdates, Smoother

    slam = new_slam()
    drive(slam, 30)
    assert isinstance(slam, Smoother)
    assert isinstance(slam, HeadingUpdates)
    result = slam.batch()
    assert isinstance(result, BatchSolution)
    assert set(result.diagnostics) == {"iterations", "initial_error", "final_error"}
    assert result.iterations == result.diagnostics["iterations"] >= 1
    assert result.final_error == result.diagnostics["final_error"] <= result.initial_error
    assert result.range_scale is None
    assert result.range_scale_std is None
    assert len(result.trajectory) == slam.keyframe_count

"""Landmarks mapped twice, merged (frontend/association/duplicates.py, ekf/merging.py,
graph/merging.py): the joint test and its pre-filter bound, the EKF's constraint update against
the dense Kalman update, a copy of one cylinder merged by each back end (the state shrinks, the
covariance stays symmetric positive definite, one landmark is left), two distinct neighbours
and two landmarks of one frame left apart, and a simulated run whose duplicates the merging
removes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from twinslam.compare.config import config_from_mapping
from twinslam.compare.evaluation import evaluate
from twinslam.compare.runner import run_config
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.merging import constrain_equal
from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import Association, LandmarkBelief
from twinslam.frontend.association.duplicates import CoObservations, duplicate_pairs, pair_d2
from twinslam.frontend.backend import Backend
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import Decision, FloatArray, Observations, OdometryStep
from twinslam.graph.slam import GraphConfig, GraphSlam

STEP_NS = 100_000_000
NOISE = np.diag([0.03**2, 0.01**2])  # range [m], bearing [rad]


class AllNew:
    """Every observation is a new landmark: the worst unknown association, making copies."""

    name = "all-new"

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        return [Association(k, Decision.NEW, None) for k in range(len(observations))]


def _observe(pose: Pose2, points: Sequence[Sequence[float]], stamp_ns: int) -> Observations:
    """Exact range-bearing observations of ``points`` from the true ``pose``."""
    local = pose.inverse().apply(np.asarray(points, dtype=np.float64))
    r = np.hypot(local[:, 0], local[:, 1])
    b = np.arctan2(local[:, 1], local[:, 0])
    return Observations(stamp_ns, r, b, np.repeat(NOISE[None], len(r), axis=0))


def _make(kind: str, merge_gate_d2: float | None) -> Backend:
    pose0, cov0 = Pose2(0.0, 0.0, 0.0), 1e-6 * np.eye(3)
    if kind == "ekf":
        return EkfSlam(EkfConfig(merge_gate_d2=merge_gate_d2), initial_pose=pose0,
                       initial_cov=cov0, policy=AllNew())
    return GraphSlam(GraphConfig(merge_gate_d2=merge_gate_d2), initial_pose=pose0,
                     initial_cov=cov0, policy=AllNew())


def _drive(backend: Backend, first: Sequence[Sequence[float]],
           second: Sequence[Sequence[float]]) -> Backend:
    """See ``first`` from the start, drive 1 m on odometry that reads 3 % long and turns
    0.02 rad that the robot does not, then see ``second`` (each point a new landmark)."""
    backend.update(_observe(Pose2(0.0, 0.0, 0.0), first, 0))
    odom = Pose2.identity()
    for k in range(1, 11):
        delta = Pose2(0.103, 0.0, 0.002)
        odom = odom @ delta
        cov = np.diag([0.01**2, 0.01**2, 0.005**2])
        backend.predict(OdometryStep(k * STEP_NS, (k - 1) * STEP_NS, delta, cov, odom))
    backend.update(_observe(Pose2(1.0, 0.0, 0.0), second, 10 * STEP_NS))
    return backend


@pytest.mark.parametrize("kind", ["ekf", "graph"])
def test_a_copy_of_one_cylinder_is_merged(kind: str) -> None:
    cylinder = [[2.0, 1.0]]
    apart = _drive(_make(kind, None), cylinder, cylinder)
    assert len(apart.estimate().landmark_ids) == 2  # the copy, without merging
    merged = _drive(_make(kind, 13.8), cylinder, cylinder)
    est = merged.estimate()
    assert est.landmark_ids.tolist() == [0]
    assert np.linalg.norm(est.landmarks[0] - cylinder[0]) < 0.05
    diag = dict(merged.diagnostics())  # type: ignore[attr-defined]
    assert diag["merges"] == 1
    assert (diag["merge_1_kept_id"], diag["merge_1_removed_id"]) == (0, 1)
    assert diag["merge_1_stamp_ns"] == 10 * STEP_NS
    assert 0.0 <= diag["merge_1_d2"] < 13.8
    np.testing.assert_allclose(est.landmark_covs[0], est.landmark_covs[0].T)
    assert np.all(np.linalg.eigvalsh(est.landmark_covs[0]) > 0)
    if isinstance(merged, EkfSlam):
        assert isinstance(apart, EkfSlam)
        assert (apart.dim, merged.dim) == (7, 5)
        cov = merged.covariance
        np.testing.assert_array_equal(cov, cov.T)
        assert np.all(np.linalg.eigvalsh(cov) > 0)
        # the constraint also moved the pose: the copy said where the robot is
        assert merged.pose().x < 1.03
    # later sightings match nothing twice: the merged copy is gone from the belief
    assert isinstance(merged, EkfSlam | GraphSlam)
    assert merged.belief().landmark_ids.tolist() == [0]


@pytest.mark.parametrize("kind", ["ekf", "graph"])
def test_two_distinct_neighbours_are_not_merged(kind: str) -> None:
    backend = _drive(_make(kind, 13.8), [[2.0, 1.0]], [[2.25, 1.0]])
    assert len(backend.estimate().landmark_ids) == 2
    assert dict(backend.diagnostics())["merges"] == 0  # type: ignore[attr-defined]


@pytest.mark.parametrize("kind", ["ekf", "graph"])
def test_landmarks_of_one_frame_are_never_merged(kind: str) -> None:
    backend = _make(kind, 13.8)
    backend.update(_observe(Pose2(0.0, 0.0, 0.0), [[2.0, 1.0], [2.0, 1.01]], 0))
    assert len(backend.estimate().landmark_ids) == 2


def test_known_association_never_merges() -> None:
    from twinslam.frontend.association import KnownPolicy

    ekf = EkfSlam(EkfConfig(), initial_pose=Pose2(0.0, 0.0, 0.0), initial_cov=1e-6 * np.eye(3),
                  policy=KnownPolicy())
    obs = _observe(Pose2(0.0, 0.0, 0.0), [[2.0, 1.0], [2.0, 1.01]], 0)
    ekf.update(Observations(0, obs.range_m, obs.bearing_rad, obs.cov, ids=np.array([3, 4])))
    assert "merges" not in ekf.diagnostics()


def test_pre_filter_bound() -> None:
    """``[I, -I] P [I; -I] <= 2 (P_aa + P_bb)``: the marginal-only ``d2`` halved never exceeds
    the joint one, for random joint covariances (seeded)."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        a = rng.normal(size=(4, 4)) * rng.uniform(0.01, 1.0, size=4)
        p = a @ a.T + 1e-9 * np.eye(4)
        d = rng.normal(size=2)
        joint = pair_d2(d, p[:2, :2] + p[2:, 2:] - p[:2, 2:] - p[2:, :2])
        marginal = pair_d2(d, p[:2, :2] + p[2:, 2:])
        assert marginal / 2.0 <= joint * (1 + 1e-9)


def _pairs(positions: FloatArray, covs: FloatArray, cross: FloatArray,
           co: CoObservations | None = None) -> list[tuple[int, int, float]]:
    ids = np.arange(len(positions))

    def lookup(pairs: Sequence[tuple[int, int]]) -> list[FloatArray]:
        return [cross[i, j] for i, j in pairs]

    return duplicate_pairs(ids, positions, covs, lookup, gate_d2=13.8, co=co or CoObservations())


def test_correlation_decides() -> None:
    """Two estimates 0.3 m apart, each 0.2 m uncertain: one point when independent, two when
    mapped from one uncertain pose (correlated: their relative position is well known)."""
    positions = np.array([[0.0, 0.0], [0.3, 0.0]])
    covs = np.repeat((0.2**2 * np.eye(2))[None], 2, axis=0)
    independent = np.zeros((2, 2, 2, 2))
    assert [p[:2] for p in _pairs(positions, covs, independent)] == [(0, 1)]
    correlated = np.zeros((2, 2, 2, 2))
    correlated[0, 1] = correlated[1, 0] = 0.99 * 0.2**2 * np.eye(2)
    assert _pairs(positions, covs, correlated) == []


def test_ambiguous_copy_is_left() -> None:
    """A copy compatible with two distinct landmarks (seen together, so not one) waits."""
    positions = np.array([[0.0, 0.0], [0.4, 0.0], [0.2, 0.0]])
    covs = np.array([0.01**2 * np.eye(2), 0.01**2 * np.eye(2), 0.2**2 * np.eye(2)])
    cross = np.zeros((3, 3, 2, 2))
    co = CoObservations()
    co.add([0, 1])
    assert _pairs(positions, covs, cross, co) == []
    # three copies of one point are one cluster: the closest pair merges first
    positions = np.array([[0.0, 0.0], [0.05, 0.0], [0.02, 0.0]])
    assert [p[:2] for p in _pairs(positions, covs, cross)] == [(0, 2)]


def test_co_observations_follow_a_merge() -> None:
    co = CoObservations()
    co.add([1, 2])
    co.add([3, 4])
    co.merge(kept=1, removed=3)  # 3 was 1: what 3 was seen with, 1 was seen with
    assert co.together(1, 4)
    assert co.together(4, 1)
    assert co.together(1, 2)
    assert not co.together(3, 4)


def test_constraint_update_is_the_kalman_update() -> None:
    """:func:`constrain_equal` against the dense update with ``H = [0 I -I]``, ``R = 0``."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(9, 9))
    p = a @ a.T + 0.1 * np.eye(9)
    x = rng.normal(size=9)
    st = StateGaussian(x[:3], p[:3, :3], capacity=4, growth_factor=2.0)
    for _j in range(3):
        n = st.dim
        st.append_landmark(x[n : n + 2], p[n : n + 2, :n], p[n : n + 2, n : n + 2])
    h = np.zeros((2, 9))
    h[:, 3:5], h[:, 7:9] = np.eye(2), -np.eye(2)
    s = h @ p @ h.T
    k = p @ h.T @ np.linalg.inv(s)
    x_ref, p_ref = x - k @ (h @ x), p - k @ s @ k.T
    d2 = constrain_equal(st, 0, 2)
    assert d2 == pytest.approx(float((h @ x) @ np.linalg.solve(s, h @ x)), rel=1e-12)
    x_ref[2] = np.arctan2(np.sin(x_ref[2]), np.cos(x_ref[2]))
    np.testing.assert_allclose(st.mean, x_ref, atol=1e-12)
    np.testing.assert_allclose(st.dense(), p_ref, atol=1e-12)
    np.testing.assert_allclose(st.mean[3:5], st.mean[7:9], atol=1e-12)
    st.remove_landmark(2)
    keep = list(range(7))
    np.testing.assert_allclose(st.dense(), p_ref[np.ix_(keep, keep)], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(st.dense()) > 0)


def _sim_run(merge: float | None) -> tuple[int, int, dict[str, float], dict[str, float]]:
    config = config_from_mapping({
        "source": {"world": "basic", "duration_s": 30.0},
        "sensor": "fake",
        "seed": 0,
        "association": {"policy": "nearest", "nearest_max_distance_m": 0.03},
        "ekf": {"merge_gate_d2": merge},
        "graph": {"merge_gate_d2": merge},
        "backends": ["ekf", "graph"],
        "batch": False,
    })
    ev = evaluate(run_config(config, progress=False))
    e, g = ev.estimators["ekf"], ev.estimators["graph"]
    assert e.map is not None
    assert g.map is not None
    assert e.run is not None
    assert g.run is not None
    return e.map.duplicates, g.map.duplicates, dict(e.run.diagnostics), dict(g.run.diagnostics)


def test_simulated_duplicates_are_merged() -> None:
    """``nearest`` with a gate tighter than the drift maps cylinders twice; merging finds the
    copies (a short run of the ``basic`` world, fake sensor)."""
    dup_e, dup_g, _, _ = _sim_run(None)
    assert dup_e > 0
    assert dup_g > 0
    dup_e, dup_g, diag_e, diag_g = _sim_run(13.8)
    assert (dup_e, dup_g) == (0, 0)
    assert diag_e["merges"] > 0
    assert diag_g["merges"] > 0

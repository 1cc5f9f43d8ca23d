"""Corner and door-edge landmarks: detection, kinds through association and back ends, the
corridor world's walls, ground truth and navigator."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from twinslam.compare.cli_run import SENSOR_CHOICES
from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import AssociationConfig, LandmarkBelief, make_policy
from twinslam.frontend.corners import CornerConfig, CornerDetector
from twinslam.frontend.errors import InputError
from twinslam.frontend.hough import HoughExtractor
from twinslam.frontend.landmarks import LandmarkKind
from twinslam.frontend.lines import LineConfig, LineExtractor
from twinslam.frontend.pipeline import SENSORS
from twinslam.frontend.se2 import Pose2, wrap_angles
from twinslam.frontend.types import Decision, Observations, Recording, ScanSample, TruthSample
from twinslam.graph.slam import GraphConfig, GraphSlam
from twinslam.sim.features import wall_features
from twinslam.sim.robot import simulate_motion
from twinslam.sim.run import simulate
from twinslam.sim.scenario import Scenario, SimNoise, load_scenario
from twinslam.sim.world_config import Arena, Cylinders, WallRings, World

CORNER, DOOR = int(LandmarkKind.CORNER), int(LandmarkKind.DOOR_EDGE)


def _detections(
    rec: Recording, config: CornerConfig | None = None
) -> list[tuple[Pose2, Observations]]:
    truth = {s.stamp_ns: s.pose for s in rec.of_type(TruthSample)}
    det = CornerDetector(config or CornerConfig(), LineConfig(), rec.robot)
    return [(truth[s.stamp_ns], det.detect(s).observations) for s in rec.of_type(ScanSample)]


def test_sensor_choices_of_the_cli_are_the_front_ends() -> None:
    assert SENSOR_CHOICES == SENSORS


def test_landmark_field_corners_are_the_arenas() -> None:
    rec = simulate("landmark_field", 2, duration_s=80.0)
    assert rec.true_features is not None
    true = rec.true_features.positions
    np.testing.assert_array_equal(rec.true_features.kind_array(), [CORNER] * 4)
    np.testing.assert_allclose(np.abs(true), 2.5)
    found = set()
    count = 0
    for pose, obs in _detections(rec):
        if len(obs) == 0:
            continue
        assert set(obs.kind_array().tolist()) <= {CORNER}  # a closed box has no door edges
        for p in pose.apply(obs.points()):
            d = np.hypot(*(true - p).T)
            assert d.min() < 0.05
            found.add(int(np.argmin(d)))
            count += 1
    assert found == {0, 1, 2, 3}
    assert count > 100


def test_cylinders_alone_give_no_corners() -> None:
    # walls beyond the lidar's reach: the scans see only the cylinders
    world = World(
        arena=Arena(x_length_m=30.0, y_length_m=30.0),
        cylinders=Cylinders(x_m=(1.0, -0.8, 0.3, 1.2), y_m=(0.2, 0.9, -1.1, -0.9),
                            radius_m=(0.1, 0.05, 0.08, 0.1)),
    )
    rec = simulate(Scenario(name="poles", world=world, duration_s=20.0), 4)
    scans = rec.of_type(ScanSample)
    assert scans
    assert all(np.isfinite(s.ranges).any() for s in scans)
    assert sum(len(obs) for _, obs in _detections(rec)) == 0


def test_wall_features_of_rings_by_the_side_of_free_space() -> None:
    # a square room with one alcove (a recess of the outer ring) and a square pillar
    outer = [(-3, -3), (3, -3), (3, -1), (4, -1), (4, 1), (3, 1), (3, 3), (-3, 3)]
    pillar = [(-1, -1), (0, -1), (0, 0), (-1, 0)]
    walls = WallRings(
        x_m=tuple(float(p[0]) for p in outer + pillar),
        y_m=tuple(float(p[1]) for p in outer + pillar),
        ring=(0,) * len(outer) + (1,) * len(pillar),
    )
    truth = wall_features(World(arena=Arena(x_length_m=10, y_length_m=10), walls=walls))
    kind = {tuple(p): int(k) for p, k in zip(truth.positions.tolist(), truth.kind_array(),
                                             strict=True)}
    assert kind[(-3.0, -3.0)] == CORNER
    assert kind[(4.0, 1.0)] == CORNER
    assert kind[(3.0, -1.0)] == DOOR
    assert kind[(3.0, 1.0)] == DOOR
    assert all(kind[(float(x), float(y))] == DOOR for x, y in pillar)
    assert len(kind) == 12


def test_corridor_truth_and_the_walls_of_the_loop() -> None:
    scenario = load_scenario("corridor")
    truth = wall_features(scenario.world)
    kinds = truth.kind_array()
    assert int(np.sum(kinds == CORNER)) == 12
    assert int(np.sum(kinds == DOOR)) == 12
    x = np.array(scenario.world.walls.x_m)
    y = np.array(scenario.world.walls.y_m)
    ring = np.array(scenario.world.walls.ring)
    assert x[ring == 0].min() == -10.0
    assert y[ring == 0].min() < -6.0
    assert x[ring == 1].max() - x[ring == 1].min() == 16.0  # a 2 m wide corridor


def test_the_wall_follower_turns_left_at_the_first_corner() -> None:
    scenario = replace(load_scenario("corridor"), noise=SimNoise.zero(), duration_s=50.0)
    motion = simulate_motion(scenario, np.random.default_rng(0))
    theta = np.unwrap(motion.theta)
    assert theta[-1] - theta[0] == pytest.approx(0.5 * math.pi, abs=0.05)
    assert motion.collisions == 0
    # along the first leg parallel to the block at the wanted distance (1 m)
    leg = (motion.x > -4.0) & (motion.x < 6.0)
    np.testing.assert_allclose(motion.y[leg], -5.0, atol=0.05)


@pytest.mark.slow
def test_the_wall_follower_drives_two_loops_round_the_corridor() -> None:
    scenario = load_scenario("corridor")
    scenario = replace(scenario, noise=SimNoise.zero())
    motion = simulate_motion(scenario, np.random.default_rng(0))
    theta = np.unwrap(motion.theta)
    turned = (theta[-1] - theta[0]) / (2.0 * math.pi)
    assert turned == pytest.approx(2.0, abs=0.05)  # two laps of left turns, then it stops
    assert motion.collisions == 0
    xy = np.column_stack([motion.x, motion.y])
    inner = (np.abs(xy[:, 0]) < 8.0 + 0.3) & (np.abs(xy[:, 1]) < 4.0 + 0.3)
    assert not inner.any()  # never touches the block
    moved = np.hypot(*np.diff(xy, axis=0).T)
    assert moved[-100:].max() == 0.0  # stopped before the end of the run
    assert moved.sum() > 2 * 2 * (18.0 + 10.0)


def test_feature_covariance_matches_its_error_over_a_run() -> None:
    rec = simulate("corridor", 5, duration_s=60.0)
    assert rec.true_features is not None
    true, true_kind = rec.true_features.positions, rec.true_features.kind_array()
    nees = []
    for pose, obs in _detections(rec):
        for i, p in enumerate(pose.apply(obs.points()) if len(obs) else []):
            same = np.flatnonzero(true_kind == obs.kind_array()[i])
            j = same[int(np.argmin(np.hypot(*(true[same] - p).T)))]
            local = pose.inverse().apply(true[j])
            y = np.array([obs.range_m[i] - np.hypot(*local),
                          obs.bearing_rad[i] - math.atan2(local[1], local[0])])
            y[1] = wrap_angles(y[1:])[0]
            nees.append(float(y @ np.linalg.solve(obs.cov[i], y)))
    v = np.array(nees)
    assert len(v) > 300
    lo, hi = chi2.ppf([0.025, 0.975], 2)
    inside = float(np.mean((v >= lo) & (v <= hi)))
    # 95 % of the NEES values of a consistent detector lie in the band: 3 binomial sigmas
    sigma = math.sqrt(0.95 * 0.05 / len(v))
    assert abs(inside - 0.95) < 3 * sigma + 0.005, inside


def test_hough_and_split_and_merge_find_the_same_walls() -> None:
    rec = simulate("corridor", 1, duration_s=10.0)
    scan = rec.of_type(ScanSample)[10]
    sm = LineExtractor(LineConfig(), rec.robot).segments(scan)
    hough = HoughExtractor(CornerConfig().hough, LineConfig(), rec.robot).segments(scan)
    assert len(sm) >= 3
    assert len(hough) >= 3
    for seg in sm:
        if seg.length_m < 1.0:
            continue
        best = min(abs(wrap_angles(np.array([seg.phi_rad - h.phi_rad]))[0])
                   + abs(seg.rho_m - h.rho_m) for h in hough)
        assert best < 0.05


def _observation(kind: int, xy: tuple[float, float]) -> Observations:
    r = math.hypot(*xy)
    return Observations(
        1, np.array([r]), np.array([math.atan2(xy[1], xy[0])]),
        np.array([np.diag([1e-4, 1e-4])]), kinds=np.array([kind]),
    )


@pytest.mark.parametrize("policy", ["nearest", "mahalanobis", "jcbb"])
def test_association_never_pairs_kinds(policy: str) -> None:
    pol = make_policy(AssociationConfig(policy=policy))  # type: ignore[arg-type]
    belief = LandmarkBelief(
        pose=Pose2.identity(),
        landmark_ids=np.array([7]),
        positions=np.array([[2.0, 0.0]]),
        predicted=np.array([[2.0, 0.0]]),
        hph=np.array([np.diag([1e-4, 1e-4])]),
        joint_hph=lambda idx: np.diag([1e-4, 1e-4] * len(idx)),
        kinds=np.array([CORNER]),
    )
    same = pol.associate(_observation(CORNER, (2.0, 0.0)), belief)
    other = pol.associate(_observation(DOOR, (2.0, 0.0)), belief)
    assert same[0].decision is Decision.MATCHED
    assert same[0].landmark_id == 7
    assert other[0].decision is Decision.NEW


def test_observations_check_their_kinds() -> None:
    obs = _observation(CORNER, (1.0, 1.0))
    with pytest.raises(InputError, match="kind 9"):
        replace(obs, kinds=np.array([9])).validate()
    with pytest.raises(InputError, match="kinds must have shape"):
        replace(obs, kinds=np.array([1, 1])).validate()
    both = Observations.concatenate(1, [obs, _observation(DOOR, (2.0, 0.0))])
    assert both.kind_array().tolist() == [CORNER, DOOR]
    plain = Observations(1, np.array([1.0]), np.array([0.0]), np.array([np.eye(2) * 1e-4]))
    assert plain.kind_array().tolist() == [int(LandmarkKind.CYLINDER)]


@pytest.mark.parametrize("backend", ["ekf", "graph"])
def test_back_ends_keep_the_kind_of_each_landmark(backend: str) -> None:
    pol = make_policy(AssociationConfig(policy="mahalanobis"))
    cov = np.diag([1e-6, 1e-6, 1e-6])
    slam = (
        EkfSlam(EkfConfig(), initial_pose=Pose2.identity(), initial_cov=cov, policy=pol)
        if backend == "ekf"
        else GraphSlam(GraphConfig(), initial_pose=Pose2.identity(), initial_cov=cov, policy=pol)
    )
    first = Observations.concatenate(
        1, [_observation(CORNER, (2.0, 0.0)), _observation(DOOR, (2.0, 0.05))]
    )
    slam.update(first)
    est = slam.estimate()
    assert est.landmark_kinds is not None
    assert sorted(est.landmark_kinds.tolist()) == [CORNER, DOOR]
    # seen again: each matches the landmark of its own kind, although both are near each
    report = slam.update(replace(first, stamp_ns=2))
    assert report.count(Decision.MATCHED) == 2
    est = slam.estimate()
    assert len(est.landmark_ids) == 2

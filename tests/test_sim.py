"""The simulator: exact odometry without noise, drift with slip that matches the WheelNoise
model, analytic lidar ranges, collisions, reproducibility, the shipped worlds and bad input."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from twinslam.frontend.config import build
from twinslam.frontend.diffdrive import TB3_MOTOR_CMD_RAD_S
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.noise import RangeBearingNoise, WheelNoise
from twinslam.frontend.odometry import WheelOdometry
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, Twist2D, wrap_angle
from twinslam.frontend.types import LandmarkSample, Recording, ScanSample, TruthSample, WheelSample
from twinslam.sim.command_config import CommandConfig, ConstantTwist, DriveConfig, TwistSequence
from twinslam.sim.commands import SequenceSource
from twinslam.sim.robot import simulate_motion
from twinslam.sim.run import simulate
from twinslam.sim.scenario import (
    LandmarkSensorConfig,
    LidarConfig,
    Scenario,
    SimNoise,
    load_scenario,
    scenario_to_yaml,
    shipped_worlds,
)
from twinslam.sim.sensors import lidar_readings
from twinslam.sim.world import WorldGeometry
from twinslam.sim.world_config import Arena, Cylinders, World

ROBOT = RobotDescription()


class _Sensors(TypedDict):
    lidar: LidarConfig
    landmark_sensor: LandmarkSensorConfig


NO_SENSORS: _Sensors = {
    "lidar": LidarConfig(enabled=False),
    "landmark_sensor": LandmarkSensorConfig(enabled=False),
}


def _world(size_m: float, cylinders: list[tuple[float, float, float]] | None = None) -> World:
    cyl = cylinders or []
    return World(
        Arena(size_m, size_m),
        Cylinders(
            tuple(c[0] for c in cyl), tuple(c[1] for c in cyl), tuple(c[2] for c in cyl)
        ),
    )


def _constant(vx: float, omega: float = 0.0) -> CommandConfig:
    return CommandConfig(source="constant", constant=ConstantTwist(vx, omega))


def _odometry_poses(rec: Recording) -> dict[int, Pose2]:
    odo = WheelOdometry(rec.robot, WheelNoise(), rec.initial_pose)
    out = {}
    for s in rec.of_type(WheelSample):
        odo.step(s)
        out[s.stamp_ns] = odo.pose
    return out


def _pose_error(a: Pose2, b: Pose2) -> float:
    return max(abs(a.x - b.x), abs(a.y - b.y), abs(wrap_angle(a.theta - b.theta)))


# --------------------------------------------------------------------------------------------
# odometry against ground truth
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("world", ["basic", "landmark_field"])
def test_without_noise_wheel_odometry_equals_ground_truth_over_the_whole_run(world: str) -> None:
    sc = dataclasses.replace(load_scenario(world), **NO_SENSORS)
    rec = simulate(sc, seed=3, noise=SimNoise.zero())
    odom = _odometry_poses(rec)
    truth = rec.truth()
    assert len(truth) == round(sc.duration_s * 50) + 1
    worst = max(_pose_error(odom[t.stamp_ns], t.pose) for t in truth)
    assert worst < 1e-9
    travelled = sum(a.pose.distance_to(b.pose) for a, b in itertools.pairwise(truth))
    assert travelled > 9.0  # a real drive, not a robot standing still


def _straight_runs(seeds: int, duration_s: float) -> tuple[np.ndarray, np.ndarray, Scenario]:
    """Final heading errors and position errors at 1/4, 1/2 and the whole of a straight drive."""
    noise = dataclasses.replace(
        SimNoise.zero(), slip=WheelNoise(slip_fraction_std=0.05)
    )
    sc = Scenario(
        name="straight",
        world=_world(40.0),
        start=Pose2(-15.0, 0.0, 0.0),
        duration_s=duration_s,
        command=_constant(0.2),
        noise=noise,
        **NO_SENSORS,
    )
    marks = [round(duration_s * f * 1e9) for f in (0.25, 0.5, 1.0)]
    heading = np.empty(seeds)
    position = np.empty((seeds, len(marks)))
    for seed in range(seeds):
        rec = simulate(sc, seed=seed)
        odom = _odometry_poses(rec)
        truth = {t.stamp_ns: t.pose for t in rec.truth()}
        heading[seed] = wrap_angle(odom[marks[-1]].theta - truth[marks[-1]].theta)
        position[seed] = [odom[m].distance_to(truth[m]) for m in marks]
    return heading, position, sc


@pytest.fixture(scope="module")
def straight() -> tuple[np.ndarray, np.ndarray, Scenario]:
    return _straight_runs(seeds=40, duration_s=20.0)


def test_with_slip_odometry_drifts_and_the_drift_grows_with_distance(
    straight: tuple[np.ndarray, np.ndarray, Scenario],
) -> None:
    _, position, _ = straight
    mean = position.mean(axis=0)  # after 1 m, 2 m, 4 m
    assert mean[0] > 1e-3
    assert mean[0] < mean[1] < mean[2]
    # heading random walk: lateral error grows like distance^1.5 (factor 2.8 per doubling)
    assert mean[2] / mean[1] > 2.0
    assert mean[1] / mean[0] > 2.0


def test_slip_heading_error_matches_the_wheel_noise_model(
    straight: tuple[np.ndarray, np.ndarray, Scenario],
) -> None:
    """The simulated slip is the WheelNoise model: over N encoder periods with wheel increments
    dphi each, var(heading error) = N * 2 (r / D)^2 k^2 dphi^2 -- chi-square over 40 seeds."""
    heading, _, sc = straight
    r, d = ROBOT.wheel_radius_m, ROBOT.track_width_m
    periods = round(sc.duration_s * sc.rates.encoder_hz)
    dphi = 0.2 / sc.rates.encoder_hz / r
    k = sc.noise.slip.slip_fraction_std
    var = periods * 2.0 * (r / d) ** 2 * (k * dphi) ** 2
    statistic = float(np.sum(heading**2) / var)
    n = len(heading)
    assert stats.chi2.ppf(0.0005, n) < statistic < stats.chi2.ppf(0.9995, n)


def test_default_noise_on_basic_gives_visible_odometry_drift() -> None:
    errors = []
    for seed in range(5):
        rec = simulate(dataclasses.replace(load_scenario("basic"), **NO_SENSORS), seed=seed)
        final = rec.truth()[-1]
        errors.append(_odometry_poses(rec)[final.stamp_ns].distance_to(final.pose))
    assert np.mean(errors) > 0.1


def test_slip_is_not_seen_by_the_encoders() -> None:
    """With only slip on, the encoders report exactly the commanded wheel rotation."""
    noise = dataclasses.replace(SimNoise.zero(), slip=WheelNoise(slip_fraction_std=0.2))
    sc = Scenario(world=_world(10.0), duration_s=4.0, command=_constant(0.1, 0.5),
                  noise=noise, **NO_SENSORS)
    rec = simulate(sc, seed=1)
    last = rec.of_type(WheelSample)[-1]
    wheels = ROBOT.drive().wheels_from_twist(Twist2D(0.5, 0.1, 0.0))
    assert last.left_rad == pytest.approx(wheels.left * 4.0, rel=1e-12)
    assert last.right_rad == pytest.approx(wheels.right * 4.0, rel=1e-12)
    odom = _odometry_poses(rec)[last.stamp_ns]
    assert odom.distance_to(rec.truth()[-1].pose) > 1e-3  # the ground did not follow exactly


# --------------------------------------------------------------------------------------------
# lidar
# --------------------------------------------------------------------------------------------


def _analytic_circle_range(d: float, r: float, a: float) -> float:
    """Range from the origin along angle ``a`` to a circle of radius r centred at (d, 0)."""
    disc = r * r - (d * math.sin(a)) ** 2
    return d * math.cos(a) - math.sqrt(disc) if disc >= 0 and math.cos(a) > 0 else math.inf


@settings(max_examples=60, deadline=None)
@given(
    d=st.floats(0.3, 3.0),
    r=st.floats(0.02, 0.25),
    a=st.floats(-0.3, 0.3),
    phi=st.floats(-math.pi, math.pi),
    ox=st.floats(-1.0, 1.0),
    oy=st.floats(-1.0, 1.0),
)
def test_ray_cast_against_a_cylinder_gives_the_analytic_range(
    d: float, r: float, a: float, phi: float, ox: float, oy: float
) -> None:
    # place the circle at distance d along phi from the origin (ox, oy); cast at phi + a
    cx, cy = ox + d * math.cos(phi), oy + d * math.sin(phi)
    world = World(Arena(20.0, 20.0), Cylinders((cx,), (cy,), (min(r, 0.9 * d),)))
    geom = WorldGeometry(world)
    got = float(geom.cast_rays(np.array([[ox, oy]]), np.array([phi + a]))[0])
    expected = _analytic_circle_range(d, min(r, 0.9 * d), a)
    if math.isinf(expected):
        assert got > d  # missed the cylinder: hits a wall beyond it
    else:
        assert got == pytest.approx(expected, abs=1e-9)


def test_ray_cast_against_the_walls() -> None:
    geom = WorldGeometry(_world(4.0))  # walls at +/-2
    origins = np.array([[0.5, -0.25]] * 4)
    angles = np.array([0.0, math.pi / 2, math.pi, math.atan2(1.0, 1.0)])
    got = geom.cast_rays(origins, angles)
    assert got == pytest.approx([1.5, 2.25, 2.5, 1.5 * math.sqrt(2.0)], abs=1e-12)


def _static_scenario(**changes: Any) -> Scenario:
    """A robot standing at the origin facing +x, a cylinder 1.5 m ahead, walls at +/-3 m."""
    base = Scenario(
        name="static",
        world=_world(6.0, [(1.5, 0.0, 0.1)]),
        start=Pose2(0.0, 0.0, 0.0),
        duration_s=1.0,
        command=_constant(0.0),
        noise=SimNoise.zero(),
    )
    return dataclasses.replace(base, **changes)


def test_scan_is_in_the_base_scan_frame_and_hits_the_analytic_ranges() -> None:
    rec = simulate(_static_scenario())
    scans = rec.of_type(ScanSample)
    assert len(scans) == 6  # 5 Hz over 1 s, stamps 0 .. 1 s
    scan = scans[0]
    assert len(scan.ranges) == 360
    assert scan.angle_min == 0.0
    assert scan.angle_increment == pytest.approx(math.radians(1.0))
    assert (scan.range_min, scan.range_max) == (0.12, 3.5)
    lidar_x = ROBOT.lidar_mount.x  # 0.032 m behind the base centre
    assert lidar_x == pytest.approx(-0.032)
    assert scan.ranges[0] == pytest.approx(1.5 - lidar_x - 0.1, abs=1e-12)
    assert scan.ranges[90] == pytest.approx(3.0, abs=1e-12)
    assert scan.ranges[180] == pytest.approx(3.0 + lidar_x, abs=1e-12)
    a = math.radians(2.0)  # beam 2 still hits the cylinder (seen from the lidar)
    assert scan.ranges[2] == pytest.approx(_analytic_circle_range(1.5 - lidar_x, 0.1, a), abs=1e-12)


def test_no_return_value_is_zero_for_the_lds_and_inf_for_rep_117() -> None:
    far = {"world": _world(10.0)}  # walls 5 m away: beyond range_max on most beams
    zero = simulate(_static_scenario(**far, lidar=LidarConfig(no_return="zero")))
    inf = simulate(_static_scenario(**far, lidar=LidarConfig(no_return="inf")))
    rz = zero.of_type(ScanSample)[0].ranges
    ri = inf.of_type(ScanSample)[0].ranges
    missing = rz == 0.0
    assert missing.sum() > 300
    assert np.all(np.isposinf(ri[missing]))
    assert np.array_equal(rz[~missing], ri[~missing])
    cfg_inf, cfg_zero = LidarConfig(no_return="inf"), LidarConfig(no_return="zero")
    true = np.array([0.05, 0.12, 1.0, 3.5, 3.6, np.inf])
    assert lidar_readings(true, cfg_inf).tolist() == [-np.inf, 0.12, 1.0, 3.5, np.inf, np.inf]
    assert lidar_readings(true, cfg_zero).tolist() == [0.0, 0.12, 1.0, 3.5, 0.0, 0.0]


def test_lidar_range_noise_and_resolution() -> None:
    noise = dataclasses.replace(SimNoise.zero(), lidar_range_std_m=0.01, lidar_quantisation=True)
    rec = simulate(_static_scenario(noise=noise, duration_s=20.0), seed=5)
    scans = rec.of_type(ScanSample)
    beam90 = np.array([s.ranges[90] for s in scans])  # true range exactly 3.0 m (the wall)
    steps = np.array([s.ranges[80:100] for s in scans]).ravel() / 0.001
    assert np.allclose(steps, np.round(steps), atol=1e-6)  # multiples of the 1 mm resolution
    errors = beam90 - 3.0
    n = len(errors)
    statistic = float(np.sum(errors**2) / (0.01**2 + 0.001**2 / 12))
    assert stats.chi2.ppf(0.0005, n) < statistic < stats.chi2.ppf(0.9995, n)


def test_sweep_motion_casts_each_beam_from_the_pose_at_its_time() -> None:
    """A robot turning at omega sees, with sweep motion, a cylinder at bearing b (from the
    lidar at t = 0) on the beam i where omega * i * dt_beam + i * increment = b."""
    robot = RobotDescription(lidar_mount=Pose2(0.0, 0.0, 0.0))
    b = math.radians(120.0)
    world = _world(6.0, [(1.5 * math.cos(b), 1.5 * math.sin(b), 0.05)])
    omega = 1.0
    common = {"world": world, "robot": robot, "command": _constant(0.0, omega)}
    still = simulate(_static_scenario(**common, lidar=LidarConfig(no_return="inf")))
    swept = simulate(
        _static_scenario(**common, lidar=LidarConfig(sweep_motion=True, no_return="inf"))
    )
    dt_beam = 0.2 / 360
    inc = math.radians(1.0)
    expected = b / (inc + omega * dt_beam)
    assert int(np.argmin(still.of_type(ScanSample)[0].ranges)) == 120
    assert int(np.argmin(swept.of_type(ScanSample)[0].ranges)) == round(expected)
    assert round(expected) <= 117  # the sweep shifts the cylinder by several beams
    # with sweep motion the last scan must end within the run
    assert swept.of_type(ScanSample)[-1].stamp_ns == 800_000_000


# --------------------------------------------------------------------------------------------
# fake landmark sensor
# --------------------------------------------------------------------------------------------


def test_fake_sensor_reports_true_range_bearing_within_max_range_and_hides_occluded() -> None:
    cylinders = [(1.0, 0.0, 0.05), (1.6, 0.0, 0.05), (0.0, 1.2, 0.05), (-1.9, 0.0, 0.05)]
    sc = _static_scenario(
        world=_world(6.0, cylinders),
        start=Pose2(0.0, 0.0, 0.3),
        landmark_sensor=LandmarkSensorConfig(max_range_m=1.8),
    )
    sample = simulate(sc).of_type(LandmarkSample)[0]
    # id 1 hides behind id 0, id 3 is beyond max range
    assert sample.ids is not None
    assert sample.ids.tolist() == [0, 2]
    assert sample.range_m == pytest.approx([1.0, 1.2], abs=1e-12)
    assert sample.bearing_rad == pytest.approx([-0.3, math.pi / 2 - 0.3], abs=1e-12)
    seen = simulate(dataclasses.replace(
        sc, landmark_sensor=LandmarkSensorConfig(max_range_m=1.8, occlusion=False)))
    ids = seen.of_type(LandmarkSample)[0].ids
    assert ids is not None
    assert ids.tolist() == [0, 1, 2]


def test_fake_sensor_noise_follows_range_bearing_noise() -> None:
    noise = dataclasses.replace(
        SimNoise.zero(), landmark=RangeBearingNoise(0.02, 0.03, range_std_per_m=0.01)
    )
    sc = _static_scenario(noise=noise, duration_s=40.0)
    rec = simulate(sc, seed=2)
    samples = rec.of_type(LandmarkSample)
    r = np.array([s.range_m[0] for s in samples])
    b = np.array([s.bearing_rad[0] for s in samples])
    n = len(r)
    sr = 0.02 + 0.01 * 1.5
    for err, sigma in ((r - 1.5, sr), (b - 0.0, 0.03)):
        statistic = float(np.sum(err**2) / sigma**2)
        assert stats.chi2.ppf(0.0005, n) < statistic < stats.chi2.ppf(0.9995, n)
    assert rec.metadata["landmark_noise"] == {
        "range_std_m": 0.02,
        "bearing_std_rad": 0.03,
        "range_std_per_m": 0.01,
        "single_range_variance_fraction": 1.0,
        "single_bearing_variance_fraction": 1.0,
    }


# --------------------------------------------------------------------------------------------
# collisions
# --------------------------------------------------------------------------------------------


def _penetration(geom: WorldGeometry, xs: np.ndarray, ys: np.ndarray) -> float:
    return max(geom.penetration(float(x), float(y), ROBOT.collision_radius_m)
               for x, y in zip(xs, ys, strict=True))


def test_driving_into_a_cylinder_stops_at_contact_keeping_the_heading() -> None:
    sc = _static_scenario(command=_constant(0.2), duration_s=10.0, **NO_SENSORS)
    motion = simulate_motion(sc, np.random.default_rng(0))
    geom = WorldGeometry(sc.world)
    assert _penetration(geom, motion.x, motion.y) <= 1e-9
    contact = 1.5 - 0.1 - ROBOT.collision_radius_m
    assert motion.x[-1] == pytest.approx(contact, abs=1e-9)
    assert np.all(motion.theta == 0.0)
    assert motion.collisions > 0
    # the wheels kept turning: the encoders counted the whole commanded rotation
    assert motion.left_rad[-1] == pytest.approx(0.2 * 10.0 / ROBOT.wheel_radius_m)


def test_driving_into_a_wall_stops_at_contact_keeping_the_heading() -> None:
    sc = _static_scenario(world=_world(6.0), start=Pose2(0.0, 0.0, 0.4),
                          command=_constant(0.2), duration_s=25.0, **NO_SENSORS)
    motion = simulate_motion(sc, np.random.default_rng(0))
    geom = WorldGeometry(sc.world)
    assert _penetration(geom, motion.x, motion.y) <= 1e-9
    assert motion.x[-1] == pytest.approx(3.0 - ROBOT.collision_radius_m, abs=1e-9)
    assert motion.y[-1] > 1.0  # slides along the wall
    assert np.allclose(motion.theta, 0.4)


def test_a_gap_narrower_than_the_robot_stops_it_outside_both_obstacles() -> None:
    # cylinder surface 0.2 m from the wall: the 0.22 m wide robot cannot pass
    sc = _static_scenario(world=_world(2.4, [(0.9, 0.0, 0.1)]), start=Pose2(1.0, -0.8, 1.5),
                          command=_constant(0.2), duration_s=8.0, **NO_SENSORS)
    motion = simulate_motion(sc, np.random.default_rng(0))
    geom = WorldGeometry(sc.world)
    assert motion.collisions > 0
    assert _penetration(geom, motion.x, motion.y) <= 1e-9
    assert -0.25 < motion.y[-1] < 0.0  # stuck in front of the gap
    assert motion.x[-1] == pytest.approx(1.2 - ROBOT.collision_radius_m, abs=1e-3)
    assert np.all(motion.theta == 1.5)


@settings(max_examples=12, deadline=None)
@given(
    vx=st.lists(st.floats(-0.22, 0.22), min_size=3, max_size=3),
    omega=st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
    seed=st.integers(0, 1000),
)
def test_collisions_never_leave_the_robot_inside_an_obstacle(
    vx: list[float], omega: list[float], seed: int
) -> None:
    # a cluttered arena, including a gap between a cylinder and a wall narrower than the robot
    clutter = [(0.5, 0.0, 0.1), (-0.4, 0.4, 0.08), (0.0, -0.5, 0.06), (1.05, 0.9, 0.05)]
    sc = _static_scenario(
        world=_world(2.4, clutter),
        start=Pose2(-0.6, -0.6, 0.0),
        command=CommandConfig(
            source="sequence",
            sequence=TwistSequence((2.0, 2.0, 2.0), tuple(vx), tuple(omega), repeat=True),
        ),
        duration_s=12.0,
        noise=SimNoise(),
        **NO_SENSORS,
    )
    motion = simulate_motion(sc, np.random.default_rng(seed))
    assert _penetration(WorldGeometry(sc.world), motion.x, motion.y) <= 1e-9


# --------------------------------------------------------------------------------------------
# reproducibility and the recording's shape
# --------------------------------------------------------------------------------------------


def _flat(rec: Recording) -> list[tuple[object, ...]]:
    out: list[tuple[object, ...]] = []
    for s in rec.samples:
        if isinstance(s, WheelSample):
            out.append(("w", s.stamp_ns, s.left_rad, s.right_rad))
        elif isinstance(s, TruthSample):
            out.append(("t", s.stamp_ns, s.pose))
        elif isinstance(s, ScanSample):
            out.append(("s", s.stamp_ns, s.ranges.tobytes()))
        elif isinstance(s, LandmarkSample):
            assert s.ids is not None
            out.append(("l", s.stamp_ns, s.ids.tobytes(), s.range_m.tobytes(),
                        s.bearing_rad.tobytes()))
    return out


def test_same_seed_same_recording_different_seed_different() -> None:
    a = simulate("basic", seed=7, duration_s=10.0)
    b = simulate("basic", seed=7, duration_s=10.0)
    c = simulate("basic", seed=8, duration_s=10.0)
    assert _flat(a) == _flat(b)
    fa, fc = _flat(a), _flat(c)
    assert len(fa) == len(fc)
    for kind in "wtsl":
        assert [x for x in fa if x[0] == kind] != [x for x in fc if x[0] == kind]


def test_recording_is_time_ordered_with_rates_and_metadata_as_documented() -> None:
    rec = simulate("basic", seed=4, duration_s=10.0)
    stamps = [s.stamp_ns for s in rec.samples]
    assert stamps == sorted(stamps)
    assert len(rec.of_type(WheelSample)) == 501
    assert len(rec.of_type(TruthSample)) == 501
    assert len(rec.of_type(ScanSample)) == 51
    assert len(rec.of_type(LandmarkSample)) == 51
    # encoders come before sensors at a shared stamp
    first = [type(s) for s in rec.samples if s.stamp_ns == 0]
    assert first == [WheelSample, TruthSample, LandmarkSample, ScanSample]
    assert set(rec.metadata) == {
        "world", "seed", "sim", "wheel_noise", "landmark_noise", "lidar_range_std_m", "events"
    }
    assert rec.metadata["world"] == "basic"
    assert rec.metadata["seed"] == 4
    assert rec.metadata["sim"]["duration_s"] == 10.0
    assert WheelNoise(**rec.metadata["wheel_noise"]) == SimNoise().slip
    assert RangeBearingNoise(**rec.metadata["landmark_noise"]) == SimNoise().landmark
    assert rec.metadata["lidar_range_std_m"] == 0.01
    assert rec.initial_pose == Pose2(-0.5, 0.7, 1.28)
    assert rec.truth()[0].pose == rec.initial_pose
    assert rec.true_landmarks is not None
    assert rec.true_landmarks.positions.tolist() == [[-0.5, -0.7], [0.8, -0.8], [0.4, 0.8]]


def test_a_run_is_reproduced_from_its_saved_config(tmp_path: Path) -> None:
    rec = simulate("basic", seed=11, duration_s=5.0)
    again = simulate(build(Scenario, rec.metadata["sim"]), seed=rec.metadata["seed"])
    assert _flat(again) == _flat(rec)
    path = tmp_path / "saved.yaml"
    path.write_text(scenario_to_yaml(load_scenario("landmark_field")), encoding="utf-8")
    assert load_scenario(path) == load_scenario("landmark_field")


def test_motor_command_conventions_quantise_wheel_rates() -> None:
    sc = _static_scenario(world=_world(10.0), command=_constant(0.1, 0.3), duration_s=2.0,
                          drive=DriveConfig(motor_commands=True), **NO_SENSORS)
    rec = simulate(sc)
    w = rec.of_type(WheelSample)
    rate = (w[1].left_rad - w[0].left_rad) * 50.0
    units = rate / TB3_MOTOR_CMD_RAD_S
    assert units == pytest.approx(round(units), abs=1e-9)
    exact = (0.1 - 0.08 * 0.3) / ROBOT.wheel_radius_m
    assert exact - TB3_MOTOR_CMD_RAD_S < rate <= exact  # truncated toward zero


def test_wheel_rates_are_saturated_keeping_the_curvature() -> None:
    sc = _static_scenario(world=_world(10.0), command=_constant(1.0, 2.0), duration_s=1.0,
                          **NO_SENSORS)
    w = simulate(sc).of_type(WheelSample)
    left, right = (w[1].left_rad - w[0].left_rad) * 50.0, (w[1].right_rad - w[0].right_rad) * 50.0
    assert max(abs(left), abs(right)) == pytest.approx(DriveConfig().max_wheel_rate_rad_s)
    twist = ROBOT.drive().twist_from_wheels(left, right)
    assert twist.omega / twist.vx == pytest.approx(2.0)


def test_twist_sequence_holds_each_twist_for_its_duration_then_stops_or_repeats() -> None:
    cfg = TwistSequence((1.0, 0.5), (0.1, 0.0), (0.0, 0.8))
    once, again = SequenceSource(cfg), SequenceSource(dataclasses.replace(cfg, repeat=True))
    at = [0.0, 0.99, 1.0, 1.49, 1.5, 2.2]
    assert [once.twist(t, 0, 0, 0) for t in at] == [
        Twist2D(0.0, 0.1), Twist2D(0.0, 0.1), Twist2D(0.8, 0.0), Twist2D(0.8, 0.0),
        Twist2D(0.0, 0.0), Twist2D(0.0, 0.0),
    ]
    assert again.twist(2.2, 0, 0, 0) == Twist2D(0.0, 0.1)
    assert again.twist(2.6, 0, 0, 0) == Twist2D(0.8, 0.0)


def test_waypoint_follower_visits_every_waypoint_in_order() -> None:
    sc = dataclasses.replace(load_scenario("landmark_field"), **NO_SENSORS)
    motion = simulate_motion(sc, np.random.default_rng(0))
    tol = sc.command.waypoints.tolerance_m
    t_prev = -1
    for wx, wy in sc.command.waypoints.points():
        d = np.hypot(motion.x - wx, motion.y - wy)
        reached = np.flatnonzero(d < tol)
        reached = reached[reached > t_prev]
        assert len(reached) > 0
        t_prev = int(reached[0])
    # between waypoints it drives straight: no point of the path strays from its lane
    pts = np.vstack([[sc.start.x, sc.start.y], sc.command.waypoints.points()])
    seg_a, seg_b = pts[:-1], pts[1:]
    p = np.column_stack([motion.x, motion.y])[:, None, :]
    e = seg_b - seg_a
    s = np.clip(np.sum((p - seg_a) * e, axis=2) / np.sum(e * e, axis=1), 0.0, 1.0)
    dist = np.linalg.norm(p - (seg_a + s[..., None] * e), axis=2).min(axis=1)
    assert dist.max() < 0.1


# --------------------------------------------------------------------------------------------
# the shipped worlds
# --------------------------------------------------------------------------------------------


def test_shipped_worlds_are_found_as_package_data() -> None:
    assert {"basic", "landmark_field"} <= set(shipped_worlds())


def test_basic_world_is_as_specified_and_the_loop_returns_near_the_start() -> None:
    sc = load_scenario("basic")
    assert sc.start == Pose2(-0.5, 0.7, 1.28)
    cyl = sc.world.cylinders
    assert cyl.x_m == (-0.5, 0.8, 0.4)
    assert cyl.y_m == (-0.7, -0.8, 0.8)
    assert cyl.radius_m == (0.038, 0.038, 0.038)
    rec = simulate(dataclasses.replace(sc, lidar=LidarConfig(enabled=False)), seed=0)
    truth = rec.truth()
    assert truth[-1].pose.distance_to(sc.start) < 0.1
    assert max(t.pose.distance_to(sc.start) for t in truth) > 2.0  # it did go round
    counts = [len(s.range_m) for s in rec.of_type(LandmarkSample)]
    assert min(counts) >= 1  # the fake sensor always sees a landmark on this loop


def test_landmark_field_world_layout_and_loop_closure() -> None:
    sc = load_scenario("landmark_field")
    cyl = sc.world.cylinders
    assert 8 <= len(cyl) <= 15
    c, r = cyl.centers(), cyl.radii()
    assert np.all((r >= 0.04) & (r <= 0.1))
    gaps = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
    assert gaps[~np.eye(len(c), dtype=bool)].min() >= 0.5
    x0, x1, y0, y1 = sc.world.arena.bounds
    wall = np.minimum.reduce([c[:, 0] - x0, x1 - c[:, 0], c[:, 1] - y0, y1 - c[:, 1]]) - r
    assert wall.min() >= 0.3
    assert 4.5 <= sc.world.arena.x_length_m <= 5.5
    assert 120.0 <= sc.duration_s <= 180.0
    rec = simulate(dataclasses.replace(sc, lidar=LidarConfig(enabled=False)),
                   seed=0, noise=SimNoise.zero())
    seen: dict[int, list[float]] = {}
    for s in rec.of_type(LandmarkSample):
        assert s.ids is not None
        for i in s.ids.tolist():
            seen.setdefault(i, []).append(s.stamp_ns * 1e-9)
    # some landmark first seen early is out of sight for over a minute, then seen again
    revisited = [
        i for i, t in seen.items()
        if t[0] < 30.0 and np.max(np.diff(t)) > 60.0
    ]
    assert len(revisited) >= 3
    # the lidar (3.5 m) sees several cylinders at once
    short = simulate(dataclasses.replace(sc, duration_s=30.0), noise=SimNoise.zero())
    truth = {t.stamp_ns: t.pose for t in short.truth()}
    per_scan = []
    for scan in short.of_type(ScanSample)[::5]:
        hit = scan.ranges > 0
        a = scan.angles()[hit]
        local = np.column_stack([scan.ranges[hit] * np.cos(a), scan.ranges[hit] * np.sin(a)])
        points = (truth[scan.stamp_ns] @ ROBOT.lidar_mount).apply(local)
        on_surface = np.abs(np.hypot(*(points[:, None, :] - c[None]).transpose(2, 0, 1)) - r)
        per_scan.append(int(np.sum((on_surface < 1e-9).sum(axis=0) >= 2)))
    assert min(per_scan) >= 3


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------


def _scenario_file(tmp_path: Path, params: dict[str, object]) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump({"twinslam_sim": {"ros__parameters": params}}), "utf-8")
    return path


def test_unknown_world_name_is_one_clear_error() -> None:
    with pytest.raises(ConfigError, match=r"unknown world 'no_such_world'.*basic"):
        simulate("no_such_world")


def test_malformed_yaml_names_the_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("twinslam_sim:\n  ros__parameters:\n    start: [1, 2\n", "utf-8")
    before = sorted(tmp_path.iterdir())
    with pytest.raises(ConfigError, match=r"broken\.yaml: malformed YAML at line"):
        load_scenario(path)
    assert sorted(tmp_path.iterdir()) == before


@pytest.mark.parametrize(
    ("params", "pattern"),
    [
        (
            {"world": {"cylinders": {"x_m": [0.0, 1.0], "y_m": [1.0, 1.0],
                                     "radius_m": [0.05, -0.1]}}},
            r"scenario\.yaml: world\.cylinders: radius_m\[1\] must be a positive number",
        ),
        ({"robot": {"track_width_m": 0.0}}, r"scenario\.yaml: robot: .*track_width_m"),
        ({"duration_s": "long"}, r"scenario\.yaml: duration_s: expected a number"),
        ({"lidar": {"no_return": "nan"}}, r"scenario\.yaml: lidar\.no_return"),
        ({"lidar": {"rate_hz": 7.0}}, r"lidar\.rate_hz = 7\.0 Hz must divide"),
        ({"comand": {}}, r"unknown parameter comand"),
        ({"start": [9.0, 0.0, 0.0]}, r"start: the robot .* is not inside the arena"),
        ({"start": [1.0, 1.0, 0.0],
          "world": {"cylinders": {"x_m": [1.05], "y_m": [1.0], "radius_m": [0.05]}}},
         r"start: the robot .* overlaps cylinder id 0"),
        ({"world": {"cylinders": {"x_m": [2.48], "y_m": [0.0], "radius_m": [0.05]}}},
         r"world: cylinders: cylinder 0 .* not inside the arena"),
        ({"command": {"source": "sequence"}}, r"command: sequence: .* at least one twist"),
    ],
)
def test_bad_scenario_values_give_one_error_naming_the_field(
    tmp_path: Path, params: dict[str, object], pattern: str
) -> None:
    path = _scenario_file(tmp_path, params)
    before = sorted(tmp_path.iterdir())
    with pytest.raises(ConfigError, match=pattern):
        simulate(path)
    assert sorted(tmp_path.iterdir()) == before


def test_a_good_scenario_file_runs(tmp_path: Path) -> None:
    path = _scenario_file(tmp_path, {"duration_s": 1.0, "command": {"source": "constant"}})
    rec = simulate(path)
    assert rec.name == "scenario"
    assert rec.truth()[-1].pose.x == pytest.approx(0.1, abs=0.01)

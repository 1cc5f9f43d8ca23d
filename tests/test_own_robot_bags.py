"""Bags of robots other than a TurtleBot3, written by the tests from simulated runs
(:mod:`tests.robot_bags`): topics found by type, the command bag-info proposes, scan-matching
and commanded-twist motion, mocap truth, refusals of bags without motion or damaged ones, and
the bag flags' round trip through config.yaml."""

from __future__ import annotations

import json
import math
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from tests.robot_bags import VRPN, PlainBag, jackal_bag, rplidar_bag
from twinslam.compare.cli import main
from twinslam.compare.config import load_config
from twinslam.frontend.errors import SourceError
from twinslam.frontend.sources.rosbag import bag_info, read_bag

DURATION_S = 20.0
#: long enough for the commanded twist's dead reckoning to drift away from the executed motion
JACKAL_DURATION_S = 40.0


def _path_length(xy: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


def _ate(out: Path, name: str) -> float:
    metrics = json.loads((out / "metrics.json").read_text())
    value = metrics["estimators"][name]["ate_rmse_m"]
    assert value is not None
    return float(value)


def test_rplidar_bag_info_proposes_the_command_and_run_follows_the_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "rplidar"
    rec = rplidar_bag(bag, duration_s=DURATION_S)
    info = bag_info(bag)
    assert info.roles["scan"] == "/sensors/scan"
    assert "wheel speeds on /actuators/esc/wheel_velocity_axis0" in " ".join(info.notes)
    assert "signs 1,-1" in " ".join(info.notes)  # the flipped wheel is found
    words = shlex.split(info.command)
    assert words[:2] == ["twinslam", "run"]
    for flag in ("--sensor lidar", "--scan-topic /sensors/scan", "--motion scan"):
        assert flag in info.command
    assert "--lidar-mount=" in info.command  # no /tf_static: the mount is named
    out = tmp_path / "out"
    assert main([*words[1:], "--out", str(out), "--no-progress", "--no-batch"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    without_mount = read_bag(bag)  # without --lidar-mount: the default is named
    assert any("TurtleBot3 default" in w for w in without_mount.metadata["warnings"])
    truth = np.array([[s.pose.x, s.pose.y] for s in rec.truth()])
    for name in ("odometry", "ekf"):
        est = np.loadtxt(out / "trajectories" / f"{name}.tum")[:, 1:3]
        assert _path_length(est) == pytest.approx(_path_length(truth), rel=0.02)
    metrics = json.loads((out / "metrics.json").read_text())
    own = metrics["without_truth"]["odometry"]["path_length_m"]
    assert own == pytest.approx(_path_length(truth), rel=0.02)  # without ground truth
    assert metrics["without_truth"]["ekf"]["reobservation_ratio"] > 1.0
    assert metrics["clutter"] == []
    saved = load_config(out / "config.yaml")
    assert saved.source.motion == "scan"
    assert saved.sensor == "lidar"
    assert saved.source.lidar_mount == (-0.032, 0.0, 0.0)


@pytest.mark.parametrize(
    "name", [pytest.param("jackal.bag", marks=pytest.mark.slow), "jackal_ros2"]
)
def test_jackal_scan_matching_beats_the_commanded_twist_against_mocap(
    tmp_path: Path, name: str
) -> None:
    bag = tmp_path / name
    jackal_bag(bag, duration_s=JACKAL_DURATION_S)
    info = bag_info(bag)
    assert info.roles["truth"] == VRPN
    ates = {}
    for motion in ("scan", "twist"):
        out = tmp_path / motion
        args = [
            "run",
            "--bag",
            str(bag),
            "--truth-topic",
            VRPN,
            "--motion",
            motion,
            "--lidar-mount=-0.032,0,0",
            "--out",
            str(out),
            "--no-progress",
            "--no-batch",
        ]
        assert main(args) == 0
        ates[motion] = _ate(out, "odometry")
        assert load_config(out / "config.yaml").sensor == "lidar"  # the bag's default
        assert _ate(out, "ekf") < ates[motion]
    assert ates["scan"] * 5 <= ates["twist"]
    warnings = json.loads((tmp_path / "twist" / "metrics.json").read_text())
    assert "commanded, not measured" in json.dumps(warnings)


def _expect_error(args: list[str], capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    last = err[-1]
    assert last.startswith("twinslam: error: ")
    for needle in needles:
        assert needle in last
    return last


def test_no_motion_and_a_stationary_robot_are_refused_with_the_fix(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "truth_only"
    jackal_bag(bag, duration_s=2.0)
    # scans and twist left out: no motion source
    args = ["run", "--bag", str(bag), "--motion", "tf", "--out", str(tmp_path / "o")]
    _expect_error(args, capsys, "no motion source", "--allow-stationary")
    # a wheel-speed pair that reads zero all along: the robot never moves
    still = tmp_path / "still"
    writer = PlainBag(still)
    for k in range(50):
        for topic in ("/wheel_left", "/wheel_right"):
            writer.add(k * 50_000_000, topic, writer.msg("std_msgs/msg/Float64", data=0.0))
    writer.write()
    robot = tmp_path / "robot.yaml"
    robot.write_text("wheel_radius: 0.05\ntrack_width: 0.3\n")
    args = ["run", "--bag", str(still), "--robot-yaml", str(robot), "--out", str(tmp_path / "s")]
    _expect_error(args, capsys, "did not move", "--allow-stationary")


@pytest.mark.parametrize("damage", ["junk", "truncated", "empty", "random"])
def test_damaged_bags_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str
) -> None:
    bag = tmp_path / "r.bag"
    jackal_bag(bag, duration_s=6.0)
    data = bag.read_bytes()
    if damage == "junk":
        mid = len(data) // 2
        data = data[:mid] + np.random.default_rng(0).bytes(5000) + data[mid + 5000 :]
    elif damage == "truncated":
        data = data[: len(data) // 2]
    elif damage == "empty":
        data = b""
    else:
        data = np.random.default_rng(1).bytes(len(data))
    bag.write_bytes(data)
    args = ["run", "--bag", str(bag), "--truth-topic", VRPN, "--out", str(tmp_path / "o")]
    last = _expect_error(args, capsys, str(bag))
    assert "Traceback" not in last
    code = main(["bag-info", str(bag)])
    listing = capsys.readouterr()
    if damage in ("junk", "truncated") and code == 0:  # the index is readable: the shortfall
        assert "of the index's" in listing.out
    else:
        assert code == 2
        assert listing.err.count("\n") == 1
    if damage == "junk":  # the messages before the damage, with the figures as a warning
        out = tmp_path / "partial"
        assert main([*args[:-1], str(out), "--allow-partial", "--no-batch"]) == 0
        warnings = json.loads((out / "metrics.json").read_text())["warnings"]
        assert any("partial bag" in w and "of 31 messages" in w for w in warnings)


def test_every_bag_flag_round_trips_through_config_yaml(tmp_path: Path) -> None:
    from twinslam.compare.config import SourceConfig, config_for, config_to_yaml

    bag = tmp_path / "rplidar"
    rplidar_bag(bag, duration_s=4.0)
    robot = tmp_path / "robot.yaml"
    robot.write_text("wheel_radius: 0.033\ntrack_width: 0.16\n")
    out = tmp_path / "o"
    pair = "/actuators/esc/wheel_velocity_axis0,/actuators/esc/wheel_velocity_axis1"
    args = [
        "run",
        "--bag",
        str(bag),
        "--scan-topic",
        "/sensors/scan",
        "--wheel-topics",
        pair,
        "--wheel-units",
        "rev/s",
        "--wheel-signs",
        "1,-1",
        "--motion",
        "wheels",
        "--robot-yaml",
        str(robot),
        "--lidar-mount=-0.032,0,0.1",
        "--allow-partial",
        "--allow-stationary",
        "--out",
        str(out),
        "--no-progress",
        "--no-batch",
    ]
    assert main(args) == 0
    src = load_config(out / "config.yaml").source
    assert src.wheel_topics == tuple(pair.split(","))
    assert (src.wheel_units, src.wheel_signs, src.motion) == ("rev/s", (1, -1), "wheels")
    assert src.lidar_mount == (-0.032, 0.0, 0.1)
    assert (src.allow_partial, src.allow_stationary) == (True, True)
    again = tmp_path / "again"
    assert (
        main(["run", "--config", str(out / "config.yaml"), "--out", str(again), "--no-progress"])
        == 0
    )
    assert load_config(again / "config.yaml") == load_config(out / "config.yaml")
    # the topic flags the bag lacks: refused by the reader, but saved and read back the same
    source = SourceConfig(
        bag=str(bag),
        joint_topic="/js",
        landmark_topic="/lm",
        twist_topic="/cmd",
        truth_topic="/tf",
        truth_frames=("world", "robot"),
    )
    config = config_for(source)
    path = tmp_path / "c.yaml"
    path.write_text(config_to_yaml(config))
    assert load_config(path).source == source
    assert (
        main(["run", "--bag", str(bag), "--joint-topic", "/js", "--out", str(tmp_path / "x")]) == 2
    )


def test_calibrate_recovers_the_wheel_radius_and_the_flipped_sign(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "rplidar"
    rec = rplidar_bag(bag, duration_s=DURATION_S)
    robot_yaml = tmp_path / "robot.yaml"
    args = [
        "calibrate",
        "--bag",
        str(bag),
        "--out",
        str(robot_yaml),
        "--wheel-units",
        "rev/s",
        "--lidar-mount=-0.032,0,0",
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    from twinslam.frontend.sources.rosbag import load_robot_yaml

    fitted = load_robot_yaml(robot_yaml).robot
    assert fitted.wheel_radius_m == pytest.approx(rec.robot.wheel_radius_m, rel=0.02)
    # the track from a short recording with few turns: right within its stated uncertainty
    found = re.search(r"track ([0-9.]+) \+- ([0-9.]+) m", out)
    assert found is not None
    track, track_std = float(found[1]), float(found[2])
    assert track == pytest.approx(fitted.track_width_m, abs=1e-4)
    assert abs(track - rec.robot.track_width_m) < 3 * track_std
    command = next(line for line in out.splitlines() if line.startswith("command: "))
    assert "--wheel-signs 1,-1" in command
    run = shlex.split(command.removeprefix("command: "))[1:]
    result = tmp_path / "wheels"
    assert main([*run, "--out", str(result), "--no-progress", "--no-batch"]) == 0
    truth = np.array([[s.pose.x, s.pose.y] for s in rec.truth()])
    est = np.loadtxt(result / "trajectories" / "odometry.tum")[:, 1:3]
    assert _path_length(est) == pytest.approx(_path_length(truth), rel=0.02)


def test_clutter_is_named_and_a_reobserved_map_is_not() -> None:
    from twinslam.compare.self_metrics import clutter_warnings

    def entry(landmarks: int, once: float, ratio: float) -> dict[str, float | int]:
        return {
            "landmarks": landmarks,
            "seen_once_fraction": once,
            "reobservation_ratio": ratio,
            "landmarks_per_m": landmarks / 10.0,
        }

    lines = clutter_warnings(
        {
            "ekf": entry(162, 0.8, 0.3),  # most seen once
            "graph": entry(30, 0.2, 0.5),  # more created than re-observed
            "odometry": entry(0, 0.0, 0.0),
            "graph_batch": entry(14, 0.07, 111.0),  # a map of landmarks seen again and again
        }
    )
    assert len(lines) == 2
    assert "162 landmarks" in lines[0]
    assert "80 % seen once" in lines[0]
    assert "0.50 re-observations per new landmark" in lines[1]
    assert all("corner landmarks" in line for line in lines)


def _tf(bag: PlainBag, ns: int, parent: str, child: str, x: float, yaw: float) -> object:
    vector = bag.msg("geometry_msgs/msg/Vector3", x=x, y=0.0, z=0.0)
    rotation = bag.msg(
        "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )
    transform = bag.msg("geometry_msgs/msg/Transform", translation=vector, rotation=rotation)
    stamped = bag.msg(
        "geometry_msgs/msg/TransformStamped",
        header=bag.hdr(ns, parent),
        child_frame_id=child,
        transform=transform,
    )
    return bag.msg("tf2_msgs/msg/TFMessage", transforms=[stamped])


def test_motion_from_tf_and_mocap_truth_from_a_tf_frame_pair(tmp_path: Path) -> None:
    from twinslam.frontend.sources.rosbag import BagOptions
    from twinslam.frontend.types import TruthSample, VelocitySample

    path = tmp_path / "tf"
    bag = PlainBag(path)
    for k in range(40):
        ns = k * 50_000_000
        bag.add(ns, "/tf", _tf(bag, ns, "odom", "base_link", 0.01 * k, 0.0))
        bag.add(ns + 1, "/tf", _tf(bag, ns, "world", "robot", 1.0 + 0.0105 * k, 0.002 * k))
    bag.write()
    rec = read_bag(path, BagOptions(truth_topic="/tf", truth_frames=("world", "robot")))
    assert rec.metadata["bag"]["motion"] == "tf"
    velocities = rec.of_type(VelocitySample)
    assert len(velocities) == 40
    assert velocities[5].v_m_s == pytest.approx(0.2, abs=1e-6)  # 1 cm per 50 ms
    truth = rec.of_type(TruthSample)
    assert len(truth) == 40
    assert truth[-1].pose.x == pytest.approx(1.0 + 0.0105 * 39)
    assert truth[-1].pose.theta == pytest.approx(0.002 * 39)
    with pytest.raises(SourceError, match=r"no transform world -> jackal"):
        read_bag(path, BagOptions(truth_topic="/tf", truth_frames=("world", "jackal")))


def test_two_scan_topics_are_ambiguous_and_the_flags_are_named(tmp_path: Path) -> None:
    path = tmp_path / "two"
    bag = PlainBag(path)
    for k in range(3):
        ranges = np.full(360, 2.0)
        for topic in ("/front/scan", "/rear/scan"):
            bag.add(k * 10**8, topic, bag.scan(k * 10**8, "laser", ranges, 0.1, 10.0))
    bag.write()
    with pytest.raises(SourceError, match=r"--scan-topic /front/scan or --scan-topic /rear/scan"):
        read_bag(path)
    assert "--scan-topic /front/scan or --scan-topic /rear/scan" in " ".join(bag_info(path).notes)


def test_a_run_without_anything_for_its_sensor_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "j"
    jackal_bag(bag, duration_s=4.0)
    args = ["run", "--bag", str(bag), "--sensor", "fake", "--out", str(tmp_path / "o")]
    _expect_error(args, capsys, "--sensor fake needs landmark observations", "--sensor lidar")


def test_truth_as_transform_stamped(tmp_path: Path) -> None:
    from twinslam.frontend.sources.rosbag import BagOptions
    from twinslam.frontend.types import TruthSample

    path = tmp_path / "ts"
    bag = PlainBag(path)
    for k in range(10):
        ns = k * 10**8
        message = _tf(bag, ns, "world", "robot", 0.1 * k, 0.01 * k)
        bag.add(ns, "/tf", _tf(bag, ns, "odom", "base_link", 0.1 * k, 0.0))
        bag.add(ns, "/mocap/robot", message.transforms[0])  # type: ignore[attr-defined]
    bag.write()
    rec = read_bag(path, BagOptions(truth_topic="/mocap/robot"))
    truth = rec.of_type(TruthSample)
    assert [t.pose.x for t in truth] == pytest.approx([0.1 * k for k in range(10)])
    assert truth[-1].pose.theta == pytest.approx(0.09)

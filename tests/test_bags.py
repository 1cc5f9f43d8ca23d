"""ROS bags in and out: round trips, a bag written by other software, messy and damaged bags,
and the result bag (twinslam.frontend.sources.rosbag, twinslam.compare.export)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from twinslam.compare.export import (
    ExportError,
    ResultTrack,
    write_recording_bag,
    write_result_bag,
)
from twinslam.frontend.errors import ConfigError, SourceError
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, quaternion_to_yaw, yaw_to_quaternion
from twinslam.frontend.sources.rosbag import (
    BagOptions,
    bag_info,
    lidar_mount_from_tf,
    load_robot_yaml,
    read_bag,
    sidecar_path,
)
from twinslam.frontend.types import (
    Estimate,
    LandmarkSample,
    Recording,
    Sample,
    ScanSample,
    TrajectoryPoint,
    TruthSample,
    VelocitySample,
    WheelSample,
)

ROOT = Path(__file__).resolve().parents[1]
#: The shared data folder beside the checkout (or beside the folder of git worktrees).
NAV2_BAG = next(
    (
        p / "shared" / "data" / "bags" / "nav2_turtlebot.mcap"
        for p in ROOT.parents
        if (p / "shared" / "data" / "bags" / "nav2_turtlebot.mcap").is_file()
    ),
    ROOT.parent / "shared" / "data" / "bags" / "nav2_turtlebot.mcap",
)
HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
MS = 1_000_000

# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def _hand_recording(robot: RobotDescription | None = None) -> Recording:
    """Wheels at 50 Hz, truth at 50 Hz, scans and landmarks at 5 Hz over 1 s, with the edge
    cases a round trip must keep: no-return ranges, two beam counts, ids unknown, no landmark."""
    rng = np.random.default_rng(4)
    samples: list[Sample] = []
    for k in range(51):
        t = 1_000 * MS + k * 20 * MS
        samples.append(WheelSample(t, 0.31 * k + 0.01 * math.sin(k), 0.29 * k))
        samples.append(TruthSample(t, Pose2(0.01 * k, -0.002 * k, 0.02 * k)))
        if k % 10 == 0:
            j = k // 10
            ids = None if j == 3 else np.array([4, 9, 2][: 3 - (j == 4) * 3], dtype=np.int64)
            n = 0 if j == 4 else 3
            samples.append(
                LandmarkSample(
                    t,
                    ids,
                    rng.uniform(0.3, 3.0, n),
                    rng.uniform(-math.pi, math.pi, n),
                )
            )
            beams = 360 if j % 2 == 0 else 229
            ranges = rng.uniform(0.12, 3.4, beams)
            ranges[::17] = np.inf
            ranges[5::23] = 0.0
            ranges[7::31] = np.nan
            samples.append(ScanSample(t, -math.pi, 2 * math.pi / beams, 0.12, 3.5, ranges))
    samples.sort(key=lambda s: (s.stamp_ns, _KIND[type(s)]))
    return Recording(
        name="hand",
        robot=robot or RobotDescription(lidar_mount=Pose2(-0.03, 0.01, 0.2)),
        samples=tuple(samples),
        initial_pose=Pose2(0.5, -0.25, 0.1),
        true_landmarks=TrueLandmarks(
            np.array([2, 4, 9]),
            np.array([[1.0, 2.0], [-1.0, 0.5], [3.0, -2.0]]),
            np.array([0.05, 0.07, np.nan]),
        ),
        metadata={"world": "hand", "seed": 7, "wheel_noise": {"slip_fraction_std": 0.015}},
    )


_KIND: dict[type, int] = {
    WheelSample: 0,
    VelocitySample: 0,
    TruthSample: 1,
    LandmarkSample: 2,
    ScanSample: 3,
}

#: float32 holds 24 bits of mantissa: LaserScan fields come back to this relative tolerance.
F32 = 2.0**-23


def _assert_same_sample(a: Sample, b: Sample) -> None:
    assert type(a) is type(b)
    assert a.stamp_ns == b.stamp_ns
    if isinstance(a, WheelSample) and isinstance(b, WheelSample):
        assert (a.left_rad, a.right_rad) == (b.left_rad, b.right_rad)
    elif isinstance(a, VelocitySample) and isinstance(b, VelocitySample):
        assert (a.v_m_s, a.w_rad_s) == (b.v_m_s, b.w_rad_s)
    elif isinstance(a, TruthSample) and isinstance(b, TruthSample):
        np.testing.assert_allclose(a.pose.as_array(), b.pose.as_array(), rtol=0, atol=1e-12)
    elif isinstance(a, ScanSample) and isinstance(b, ScanSample):
        for f in ("angle_min", "angle_increment", "range_min", "range_max"):
            assert getattr(a, f) == pytest.approx(getattr(b, f), rel=F32, abs=1e-30)
        assert a.ranges.shape == b.ranges.shape
        np.testing.assert_allclose(a.ranges, b.ranges, rtol=F32, equal_nan=True)
    elif isinstance(a, LandmarkSample) and isinstance(b, LandmarkSample):
        if b.ids is None:
            assert a.ids is None
        else:
            assert a.ids is not None
            np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_allclose(a.range_m, b.range_m, rtol=1e-14)
        np.testing.assert_allclose(
            np.cos(a.bearing_rad - b.bearing_rad), np.ones(len(b.bearing_rad)), atol=1e-14
        )


def _assert_same_recording(got: Recording, want: Recording) -> None:
    assert got.name == want.name
    assert got.robot == want.robot
    assert got.initial_pose == want.initial_pose
    assert len(got.samples) == len(want.samples)
    for a, b in zip(got.samples, want.samples, strict=True):
        _assert_same_sample(a, b)
    for key, value in want.metadata.items():
        assert got.metadata[key] == value, key
    if want.true_landmarks is None:
        assert got.true_landmarks is None
    else:
        assert got.true_landmarks is not None
        np.testing.assert_array_equal(got.true_landmarks.ids, want.true_landmarks.ids)
        np.testing.assert_array_equal(got.true_landmarks.positions, want.true_landmarks.positions)
        np.testing.assert_array_equal(got.true_landmarks.radii_m, want.true_landmarks.radii_m)


def _raw_bag(
    path: Path,
    messages: Sequence[tuple[str, int, Any]],
    storage: StoragePlugin = StoragePlugin.MCAP,
) -> Path:
    """A bag folder written directly with rosbags: (topic, record time, message) in order."""
    with Writer(path, version=8, storage_plugin=storage) as writer:
        conns: dict[str, Any] = {}
        for topic, t, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=HUMBLE)
            writer.write(conns[topic], t, HUMBLE.serialize_cdr(msg, msg.__msgtype__))
    return path


def _t(ns: int) -> Any:
    return HUMBLE.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _hdr(ns: int, frame: str = "") -> Any:
    return HUMBLE.types["std_msgs/msg/Header"](stamp=_t(ns), frame_id=frame)


def _joint(ns: int, pos: Sequence[float] = (), vel: Sequence[float] = ()) -> Any:
    return HUMBLE.types["sensor_msgs/msg/JointState"](
        header=_hdr(ns),
        name=["wheel_left_joint", "wheel_right_joint"],
        position=np.array(pos, dtype=np.float64),
        velocity=np.array(vel, dtype=np.float64),
        effort=np.zeros(0),
    )


def _scan(ns: int, ranges: Sequence[float], range_max: float = 3.5) -> Any:
    n = len(ranges)
    return HUMBLE.types["sensor_msgs/msg/LaserScan"](
        header=_hdr(ns, "base_scan"),
        angle_min=0.0,
        angle_max=2 * math.pi * (n - 1) / n,
        angle_increment=2 * math.pi / n,
        time_increment=0.0,
        scan_time=0.2,
        range_min=0.12,
        range_max=range_max,
        ranges=np.array(ranges, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )


def _string(text: str) -> Any:
    return HUMBLE.types["std_msgs/msg/String"](data=text)


def _robot_yaml(tmp_path: Path) -> Path:
    path = tmp_path / "diff_params.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    wheel_radius: 0.033\n    track_width: 0.16\n"
        "    motor_cmd_max: 265\n    motor_cmd_per_rad_sec: 0.024\n"
        "    encoder_ticks_per_rad: 651.8986469044033\n    collision_radius: 0.11\n"
    )
    return path


# --------------------------------------------------------------------------------------------
# round trips
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "storage"),
    [("run.mcap", "mcap"), ("run.db3", "sqlite3"), ("run_folder", "mcap"), ("db", "sqlite3")],
)
def test_hand_made_recording_round_trips(tmp_path: Path, name: str, storage: Any) -> None:
    rec = _hand_recording()
    path = write_recording_bag(rec, tmp_path / name, storage=storage)
    assert path.is_dir() == (name in ("run_folder", "db"))
    assert sidecar_path(path).is_file()
    got = read_bag(path)
    _assert_same_recording(got, rec)
    if path.is_dir():  # the storage file inside the folder finds the folder's sidecar
        (inner,) = [f for f in path.iterdir() if f.suffix in (".mcap", ".db3")]
        _assert_same_recording(read_bag(inner), rec)
    assert got.metadata["warnings"] == [
        "/scan: beam count varies between scans (229..360); each scan keeps its own"
    ]
    # the sidecar is not needed for the lidar mount: /tf_static carries it
    sidecar_path(path).unlink()
    bare = read_bag(path, BagOptions(robot_yaml=_robot_yaml(tmp_path)))
    np.testing.assert_allclose(
        bare.robot.lidar_mount.as_array(), rec.robot.lidar_mount.as_array(), atol=1e-15
    )
    assert isinstance(rec.samples[1], TruthSample)
    assert bare.initial_pose == rec.samples[1].pose  # the first truth pose, without a sidecar


def test_velocity_recording_round_trips_through_odom(tmp_path: Path) -> None:
    samples = tuple(
        VelocitySample(k * 15 * MS, 0.2 + 0.01 * k, 0.5 * math.sin(0.1 * k)) for k in range(40)
    )
    rec = Recording("vel", RobotDescription(), samples, metadata={"dataset": "x"})
    path = write_recording_bag(rec, tmp_path / "v.mcap")
    got = read_bag(path)
    _assert_same_recording(got, rec)
    assert got.metadata["bag"]["topics"]["odometry"] == "/odom"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_simulated_recording_round_trips(tmp_path: Path, storage: Any) -> None:
    from twinslam.sim.run import simulate

    rec = simulate("landmark_field", seed=3, duration_s=4.0)
    kinds = {type(s) for s in rec.samples}
    assert {WheelSample, TruthSample, ScanSample, LandmarkSample} <= kinds
    suffix = ".mcap" if storage == "mcap" else ".db3"
    got = read_bag(write_recording_bag(rec, tmp_path / f"sim{suffix}", storage=storage))
    _assert_same_recording(got, rec)
    assert got.metadata["warnings"] == []


# --------------------------------------------------------------------------------------------
# a bag written by other software
# --------------------------------------------------------------------------------------------


@pytest.mark.skipif(not NAV2_BAG.is_file(), reason=f"shared data absent: {NAV2_BAG} not found")
def test_nav2_bag_reads_as_odometry_only() -> None:
    rec = read_bag(NAV2_BAG)
    velocities = rec.of_type(VelocitySample)
    assert len(velocities) == len(rec.samples) == 2639
    assert not rec.of_type(ScanSample)
    assert not rec.has_truth
    stamps = np.array([s.stamp_ns for s in velocities])
    assert np.all(np.diff(stamps) > 0)
    # header stamps (simulated time, ~929 s) order the samples, not the recorder's wall clock
    assert 900e9 < stamps[0] < 1000e9
    assert max(s.v_m_s for s in velocities) == pytest.approx(0.5, abs=1e-9)
    warnings = rec.metadata["warnings"]
    assert any("no scan topic" in w for w in warnings)
    assert any("odometry only" in w for w in warnings)
    assert any("gap" in w and "1.764 s" in w for w in warnings)
    info = bag_info(NAV2_BAG)
    assert info.roles["odometry"] == "/odom"
    assert "scan" not in info.roles
    assert {t.name: t.count for t in info.topics} == {
        "/amcl_pose": 135,
        "/odom": 2639,
        "/tf": 5422,
        "/tf_static": 1,
    }
    text = str(info)
    assert "nav_msgs/msg/Odometry" in text
    assert "no scan topic" in text


def test_bag_info_names_roles_and_refusals(tmp_path: Path) -> None:
    path = write_recording_bag(_hand_recording(), tmp_path / "r.mcap")
    info = bag_info(path)
    assert info.roles == {
        "scan": "/scan",
        "wheels": "/joint_states",
        "landmarks": "/fake_sensor",
        "truth": "/ground_truth",
        "tf_static": "/tf_static",
    }
    assert info.sidecar == sidecar_path(path)
    with AnyReader([path]) as reader:
        (conn,) = [c for c in reader.connections if c.topic == "/tf_static"]
        (qos,) = conn.ext.offered_qos_profiles  # type: ignore[union-attr]
    assert qos.durability is QosDurability.TRANSIENT_LOCAL
    assert qos.reliability is QosReliability.RELIABLE
    assert qos.depth == 1
    assert {t.name: t.count for t in info.topics}["/joint_states"] == 51
    wrong = _raw_bag(tmp_path / "wrong", [("/scan", 1, _string("x")), ("/odom", 2, _string("y"))])
    notes = " ".join(bag_info(wrong).notes)
    assert "/scan has type std_msgs/msg/String" in notes


# --------------------------------------------------------------------------------------------
# messy bags
# --------------------------------------------------------------------------------------------


def test_out_of_order_and_duplicated_stamps_are_sorted_counted_and_reported(
    tmp_path: Path,
) -> None:
    stamps = [0, 20, 40, 30, 60, 60, 80, 10_000]  # one late, one repeated, then a gap
    msgs = [("/joint_states", i, _joint(s * MS, (0.1 * s, 0.2 * s))) for i, s in enumerate(stamps)]
    rec = read_bag(_raw_bag(tmp_path / "messy", msgs), BagOptions(robot_yaml=_robot_yaml(tmp_path)))
    wheels = rec.of_type(WheelSample)
    assert [w.stamp_ns // MS for w in wheels] == [0, 20, 30, 40, 60, 80, 10_000]
    assert wheels[2].left_rad == pytest.approx(3.0)
    text = " ".join(rec.metadata["warnings"])
    assert "1 message(s) out of stamp order" in text
    assert "1 message(s) repeat an earlier stamp" in text
    assert "1 gap(s)" in text
    assert rec.robot.ticks_per_rev == 4096


def test_joint_velocities_are_integrated_when_positions_are_absent(tmp_path: Path) -> None:
    # left wheel accelerates linearly, w = t: the trapezoid rule is exact, angle = t^2 / 2
    msgs = [("/joint_states", k, _joint(k * 100 * MS, (), (0.1 * k, 1.0))) for k in range(11)]
    rec = read_bag(_raw_bag(tmp_path / "vel", msgs), BagOptions(robot_yaml=_robot_yaml(tmp_path)))
    last = rec.of_type(WheelSample)[-1]
    assert last.left_rad == pytest.approx(0.5, rel=1e-12)
    assert last.right_rad == pytest.approx(1.0, rel=1e-12)
    assert any("integrated from joint velocities" in w for w in rec.metadata["warnings"])


def test_scans_keep_beam_counts_and_range_max_is_clamped_to_the_sensor(tmp_path: Path) -> None:
    msgs = [
        ("/scan", 1, _scan(100 * MS, [1.0, 0.0, np.inf, 2.0], range_max=100.0)),
        ("/scan", 2, _scan(300 * MS, [1.0, 5.0, 2.0], range_max=100.0)),
        ("/scan", 3, _scan(200 * MS, [np.nan, 1.5, 1.5, 1.5, 1.5], range_max=100.0)),
    ]
    options = BagOptions(lidar_range_max_m=3.5, allow_stationary=True)
    rec = read_bag(_raw_bag(tmp_path / "scans", msgs), options)
    scans = rec.of_type(ScanSample)
    assert [len(s.ranges) for s in scans] == [4, 5, 3]  # sorted by stamp
    assert all(s.range_max == 3.5 for s in scans)
    # no-returns (0, inf, NaN, beyond the limit) stay in place: 2 + 1 + 1
    assert rec.metadata["bag"]["scan_beams"]["/scan:no_return_beams"] == 4
    text = " ".join(rec.metadata["warnings"])
    assert "beam count varies" in text
    assert "clamped to the sensor limit 3.5 m" in text
    assert "motion from scan matching of /scan" in text


def test_odometry_without_twists_gives_differenced_velocities(tmp_path: Path) -> None:
    odom_type = HUMBLE.types["nav_msgs/msg/Odometry"]
    msgs = []
    for k in range(6):
        pose = Pose2(0.0, 0.0, 0.0)
        for _ in range(k):
            pose = pose @ Pose2(0.05, 0.0, 0.1)
        msg = odom_type(
            header=_hdr(k * 100 * MS, "odom"),
            child_frame_id="base_link",
            pose=HUMBLE.types["geometry_msgs/msg/PoseWithCovariance"](
                pose=HUMBLE.types["geometry_msgs/msg/Pose"](
                    position=HUMBLE.types["geometry_msgs/msg/Point"](x=pose.x, y=pose.y, z=0.0),
                    orientation=HUMBLE.types["geometry_msgs/msg/Quaternion"](
                        **dict(zip("xyzw", yaw_to_quaternion(pose.theta), strict=True))
                    ),
                ),
                covariance=np.zeros(36),
            ),
            twist=HUMBLE.types["geometry_msgs/msg/TwistWithCovariance"](
                twist=HUMBLE.types["geometry_msgs/msg/Twist"](
                    linear=HUMBLE.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    angular=HUMBLE.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                ),
                covariance=np.zeros(36),
            ),
        )
        msgs.append(("/odom", k, msg))
    rec = read_bag(_raw_bag(tmp_path / "odom", msgs))
    vel = rec.of_type(VelocitySample)
    # each step T = (0.05 m, 0, 0.1 rad) over 0.1 s; its log has w = 0.1 and, for y = 0,
    # vx = x (w / 2) cot(w / 2) (the SE(2) logarithm)
    vx = 0.05 * 0.05 / math.tan(0.05)
    assert [v.w_rad_s for v in vel[:-1]] == pytest.approx([1.0] * 5, rel=1e-9)
    assert [v.v_m_s for v in vel[:-1]] == pytest.approx([vx / 0.1] * 5, rel=1e-9)
    assert (vel[-1].v_m_s, vel[-1].w_rad_s) == (0.0, 0.0)
    assert any("differenced poses" in w for w in rec.metadata["warnings"])


def test_lidar_mount_from_a_static_tree_hanging_either_way() -> None:
    mount = Pose2(-0.04, 0.01, math.pi / 2)
    tree = {
        "base_footprint": ("base_link", Pose2(0.0, 0.0, 0.0)),  # as the Nav2 bag has it
        "shell_link": ("base_link", Pose2(0.0, 0.0, 0.0)),
        "rplidar_link": ("shell_link", mount),
    }
    found = lidar_mount_from_tf(tree, "rplidar_link")
    assert found is not None
    np.testing.assert_allclose(found[0].as_array(), mount.as_array(), atol=1e-15)
    assert found[1] == "base_footprint"
    assert lidar_mount_from_tf(tree, "camera") is None


def test_ros1_bag_is_read(tmp_path: Path) -> None:
    noetic = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "old.bag"
    time_type = noetic.types["builtin_interfaces/msg/Time"]
    with Writer1(path) as writer:
        conn = writer.add_connection(
            "/joint_states", "sensor_msgs/msg/JointState", typestore=noetic
        )
        for k in range(5):
            msg = noetic.types["sensor_msgs/msg/JointState"](
                header=noetic.types["std_msgs/msg/Header"](
                    seq=k, stamp=time_type(sec=10, nanosec=k * 1000), frame_id=""
                ),
                name=["wheel_left_joint", "wheel_right_joint"],
                position=np.array([0.5 * k, -0.5 * k]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            writer.write(conn, 10**9 + k, noetic.serialize_ros1(msg, msg.__msgtype__))
    rec = read_bag(path, BagOptions(robot_yaml=_robot_yaml(tmp_path)))
    wheels = rec.of_type(WheelSample)
    assert [w.stamp_ns for w in wheels] == [10 * 10**9 + k * 1000 for k in range(5)]
    assert wheels[-1].right_rad == -2.0
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceError, match=r"old\.bag: cannot open the bag"):
        read_bag(path, BagOptions(robot_yaml=_robot_yaml(tmp_path)))


# --------------------------------------------------------------------------------------------
# damaged bags and bad input: one SourceError naming the file
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["t.mcap", "t.db3"])
def test_truncated_bag_is_one_clear_error(tmp_path: Path, name: str) -> None:
    storage: Any = "mcap" if name.endswith("mcap") else "sqlite3"
    path = write_recording_bag(_hand_recording(), tmp_path / name, storage=storage)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(SourceError, match=str(path)):
        read_bag(path)


def test_bag_with_no_usable_topics(tmp_path: Path) -> None:
    path = _raw_bag(tmp_path / "chatter", [("/chatter", 5, _string("hello"))])
    with pytest.raises(SourceError, match=r"chatter: no usable topics.*/chatter \(std_msgs"):
        read_bag(path)


def test_topic_of_an_unexpected_type(tmp_path: Path) -> None:
    path = _raw_bag(tmp_path / "wrong", [("/scan", 5, _string("not a scan"))])
    with pytest.raises(SourceError, match=r"wrong: topic /scan has type std_msgs/msg/String"):
        read_bag(path)


def test_missing_robot_description(tmp_path: Path) -> None:
    path = write_recording_bag(_hand_recording(), tmp_path / "r.mcap")
    sidecar_path(path).unlink()
    with pytest.raises(SourceError, match=r"r\.mcap: /joint_states gives wheel angles.*robot"):
        read_bag(path)


def test_missing_file_wrong_suffix_and_absent_explicit_topic(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match=r"nope\.mcap: no such bag"):
        read_bag(tmp_path / "nope.mcap")
    text = tmp_path / "notes.txt"
    text.write_text("x")
    with pytest.raises(SourceError, match=r"notes\.txt: not a bag"):
        read_bag(text)
    path = write_recording_bag(_hand_recording(), tmp_path / "r.mcap")
    with pytest.raises(
        SourceError, match=r"/base/scan \(asked for as lidar scans\) is not in the bag"
    ):
        read_bag(path, BagOptions(scan_topic="/base/scan"))


def test_robot_yaml_in_diff_params_style(tmp_path: Path) -> None:
    parsed = load_robot_yaml(_robot_yaml(tmp_path))
    assert parsed.robot == RobotDescription(0.033, 0.16, 4096, 0.11)
    tb3 = tmp_path / "burger.yaml"
    tb3.write_text(
        "turtlebot3_node:\n  ros__parameters:\n    wheels:\n      separation: 0.287\n"
        "      radius: 0.033\ndiff_drive_controller:\n  ros__parameters:\n"
        "    left_wheel_names: [left_wheel]\n    right_wheel_names: [right_wheel]\n"
    )
    waffle = load_robot_yaml(tb3)
    assert waffle.robot.track_width_m == 0.287
    assert (waffle.left_joint, waffle.right_joint) == ("left_wheel", "right_wheel")
    broken = tmp_path / "broken.yaml"
    broken.write_text("wheel_radius: 0.033\n")
    with pytest.raises(ConfigError, match=r"broken.yaml: the robot description needs track_width"):
        load_robot_yaml(broken)


# --------------------------------------------------------------------------------------------
# atomic writing
# --------------------------------------------------------------------------------------------


def test_writing_is_atomic(tmp_path: Path) -> None:
    rec = _hand_recording()
    path = write_recording_bag(rec, tmp_path / "r.mcap")
    before = path.read_bytes()
    with pytest.raises(ExportError, match="exists already"):
        write_recording_bag(rec, path)
    assert path.read_bytes() == before
    # a landmark id that does not fit a Marker's int32 fails half-way: nothing is left behind
    bad = LandmarkSample(rec.end_ns, np.array([2**40]), np.array([1.0]), np.array([0.0]))
    broken = Recording("bad", rec.robot, (*rec.samples, bad))
    with pytest.raises(ExportError, match=r"bad\.mcap: writing the bag failed"):
        write_recording_bag(broken, tmp_path / "bad.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.mcap", "r.mcap.twinslam.yaml"]
    with pytest.raises(ExportError, match="holds mcap storage"):
        write_recording_bag(rec, tmp_path / "x.mcap", storage="sqlite3")
    replaced = write_recording_bag(rec, path, overwrite=True)
    assert read_bag(replaced).name == "hand"


# --------------------------------------------------------------------------------------------
# result bag
# --------------------------------------------------------------------------------------------


def _track(shift: float, n: int = 30) -> ResultTrack:
    traj, odom = [], []
    for k in range(n):
        t = k * 100 * MS
        odom_pose = Pose2(0.1 * k, 0.0, 0.03 * k)
        traj.append(TrajectoryPoint(t, Pose2(shift, 0.02 * k, 0.01) @ odom_pose, np.eye(3) * 1e-3))
        odom.append((t, odom_pose))
    final = Estimate(
        stamp_ns=traj[-1].stamp_ns,
        pose=traj[-1].pose,
        pose_cov=np.eye(3) * 1e-3,
        landmark_ids=np.array([2, 4, 11]),
        landmarks=np.array([[1.0, 2.0], [-1.0, 0.5], [0.0, 0.0]]),
        landmark_covs=np.array([np.diag([0.04, 0.01]), [[0.02, 0.01], [0.01, 0.02]], np.eye(2)]),
    )
    return ResultTrack(traj, odom, final)


def test_result_bag_holds_expected_topics_types_and_counts(tmp_path: Path) -> None:
    tracks = {"ekf": _track(0.0), "graph": _track(0.05)}
    truth = [TruthSample(k * 50 * MS, Pose2(0.05 * k, 0.0, 0.0)) for k in range(59)]
    rec = _hand_recording()
    path = write_result_bag(
        tmp_path / "result.mcap", tracks, landmarks=rec.true_landmarks, truth=truth
    )
    with AnyReader([path]) as reader:
        topics = {name: (info.msgtype, info.msgcount) for name, info in reader.topics.items()}
        # 30 poses over 2.9 s: paths at 0, 1, 2 s (growing) plus the complete one
        assert topics == {
            "/tf": ("tf2_msgs/msg/TFMessage", 59),  # stamps 0..2.9 s every 50 ms, merged
            "/ekf/path": ("nav_msgs/msg/Path", 4),
            "/graph/path": ("nav_msgs/msg/Path", 4),
            "/ekf/landmarks": ("visualization_msgs/msg/MarkerArray", 1),
            "/graph/landmarks": ("visualization_msgs/msg/MarkerArray", 1),
            "/ground_truth/path": ("nav_msgs/msg/Path", 4),
            "/ground_truth/landmarks": ("visualization_msgs/msg/MarkerArray", 1),
        }
        tf: dict[tuple[int, str], Any] = {}
        markers: list[Any] = []
        last_path = None
        for conn, _, raw in reader.messages():
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/tf":
                for t in msg.transforms:
                    stamp = t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
                    tf[(stamp, t.child_frame_id)] = t
            elif conn.topic == "/ekf/landmarks":
                markers = list(msg.markers)
            elif conn.topic == "/ekf/path":
                last_path = msg
    ekf = tracks["ekf"]
    assert last_path is not None
    assert len(last_path.poses) == len(ekf.trajectory)
    for point in ekf.trajectory:  # map -> ekf/odom -> ekf/base_footprint composes to the pose
        a, b = tf[(point.stamp_ns, "ekf/odom")], tf[(point.stamp_ns, "ekf/base_footprint")]
        assert a.header.frame_id == "map"
        assert b.header.frame_id == "ekf/odom"

        def planar(t: Any) -> Pose2:
            r = t.transform.rotation
            return Pose2(
                t.transform.translation.x,
                t.transform.translation.y,
                quaternion_to_yaw(r.x, r.y, r.z, r.w),
            )

        np.testing.assert_allclose(
            (planar(a) @ planar(b)).as_array(), point.pose.as_array(), atol=1e-12
        )
    kinds = [(m.ns, m.type) for m in markers]
    assert kinds.count(("ekf/landmarks", 3)) == 3  # cylinders
    assert kinds.count(("ekf/landmarks/covariance_95", 4)) == 3  # LINE_STRIP ellipses
    assert markers[0].action == 3  # DELETEALL first
    # true landmark 2 is drawn with its true diameter, the unknown id 11 with the default
    scale = {m.id: m.scale.x for m in markers if m.type == 3}
    assert scale == {2: pytest.approx(0.1), 4: pytest.approx(0.14), 11: pytest.approx(0.1)}


def test_result_bag_refuses_bad_names(tmp_path: Path) -> None:
    with pytest.raises(ExportError, match="cannot be a frame prefix"):
        write_result_bag(tmp_path / "r.mcap", {"my ekf": _track(0)})
    assert list(tmp_path.iterdir()) == []


def test_result_bag_bounds_the_growing_paths(tmp_path: Path) -> None:
    track = _track(0.0, n=300)  # 29.9 s of poses
    path = write_result_bag(tmp_path / "long.mcap", {"ekf": track}, path_period_s=0.1)
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == "/ekf/path"]
        lengths = [
            len(cast(Any, reader.deserialize(raw, c.msgtype)).poses)
            for c, _, raw in reader.messages(connections=conns)
        ]
    assert len(lengths) == 21  # 20 growing paths (every 1.495 s) and the complete one
    assert lengths[-1] == 300
    assert lengths == sorted(lengths)


def test_unused_odometry_of_another_type_does_not_refuse_a_wheel_bag(tmp_path: Path) -> None:
    msgs = [("/joint_states", k, _joint(k * 20 * MS, (0.1 * k, 0.1 * k))) for k in range(3)]
    path = _raw_bag(tmp_path / "mixed", [*msgs, ("/odom", 9, _string("not odometry"))])
    rec = read_bag(path, BagOptions(robot_yaml=_robot_yaml(tmp_path), allow_stationary=True))
    assert len(rec.of_type(WheelSample)) == 3
    assert any("/odom (std_msgs/msg/String) is not used" in w for w in rec.metadata["warnings"])

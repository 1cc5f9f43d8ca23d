"""Round trips of the recording writer and the bag reader, compared message by message.

In the style of rosbags' own tests: a Recording is written as a bag, the bag's messages are
decoded and compared field by field with the messages the samples stand for, and a recording
read back and written again gives the same messages (MCAP and sqlite3, file and folder).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, quaternion_to_yaw
from twinslam.frontend.sources.bag_files import Storage
from twinslam.frontend.sources.bag_topics import DEFAULT_TOPICS, WHEEL_JOINTS
from twinslam.frontend.sources.rosbag import read_bag, write_recording_bag
from twinslam.frontend.types import (
    NS_PER_S,
    LandmarkSample,
    Recording,
    Sample,
    ScanSample,
    TruthSample,
    VelocitySample,
    WheelSample,
)

MS = 1_000_000
LAYOUTS: Sequence[tuple[str, Storage]] = (
    ("run.mcap", "mcap"),
    ("run.db3", "sqlite3"),
    ("run_folder", "mcap"),
    ("run_db", "sqlite3"),
)


def _recording() -> Recording:
    """Wheels and truth at 50 Hz, scans and landmarks at 5 Hz, over 1 s; one landmark sample
    without ids and one without observations."""
    rng = np.random.default_rng(11)
    samples: list[Sample] = []
    for k in range(51):
        t = 2_000 * MS + k * 20 * MS
        samples.append(WheelSample(t, 0.3 * k + 0.01 * math.sin(k), 0.28 * k))
        samples.append(TruthSample(t, Pose2(0.01 * k, 0.003 * k, math.remainder(0.2 * k, 6.28))))
        if k % 10 == 0:
            j = k // 10
            n = 0 if j == 4 else 2
            ids = None if j == 2 else np.array([7, 3][:n], dtype=np.int64)
            samples.append(
                LandmarkSample(t, ids, rng.uniform(0.3, 3.0, n), rng.uniform(-3.0, 3.0, n))
            )
            ranges = rng.uniform(0.12, 3.4, 90)
            ranges[::11] = np.inf
            samples.append(ScanSample(t, -math.pi, 2 * math.pi / 90, 0.12, 3.5, ranges))
    return Recording(
        name="roundtrip",
        robot=RobotDescription(lidar_mount=Pose2(-0.032, 0.0, 0.0)),
        samples=tuple(samples),
        initial_pose=Pose2(0.0, 0.0, 0.0),
        true_landmarks=TrueLandmarks(
            np.array([3, 7]), np.array([[1.0, 2.0], [-1.0, 0.5]]), np.array([0.05, 0.07])
        ),
        metadata={"world": "roundtrip", "seed": 11},
    )


def _messages(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Topic -> ``[(record time, decoded message)]`` in record order."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path]) as reader:
        for conn, record_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append(
                (int(record_ns), reader.deserialize(raw, conn.msgtype))
            )
    return out


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)


def _assert_same_message(
    a: Any, b: Any, *, atol: float, where: str = "msg", fields: Mapping[str, float] | None = None
) -> None:
    """Field-by-field equality of two decoded messages (floats to ``atol``, relative and
    absolute; 0 is exact); ``fields`` gives other tolerances by field path (``topic.a.b``)."""
    fields = fields or {}
    atol = fields.get(where, atol)
    if hasattr(a, "__dataclass_fields__"):
        assert type(a).__name__ == type(b).__name__, where
        for name in a.__dataclass_fields__:
            _assert_same_message(
                getattr(a, name),
                getattr(b, name),
                atol=atol,
                where=f"{where}.{name}",
                fields=fields,
            )
    elif isinstance(a, np.ndarray):
        assert a.dtype == np.asarray(b).dtype, where
        np.testing.assert_allclose(a, b, rtol=atol, atol=atol, equal_nan=True, err_msg=where)
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_message(x, y, atol=atol, where=f"{where}[{i}]", fields=fields)
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=atol, abs=atol), where
    else:
        assert a == b, where


@pytest.mark.parametrize(("name", "storage"), LAYOUTS)
def test_written_messages_are_the_samples(tmp_path: Path, name: str, storage: Storage) -> None:
    rec = _recording()
    msgs = _messages(write_recording_bag(rec, tmp_path / name, storage=storage))
    assert set(msgs) == {DEFAULT_TOPICS[r] for r in DEFAULT_TOPICS if r != "odometry"}
    # record times are the header stamps, which are the samples' stamps
    for topic, items in msgs.items():
        if topic != DEFAULT_TOPICS["tf_static"]:
            for record_ns, msg in items:
                stamp = _stamp(msg.markers[0]) if topic == "/fake_sensor" else _stamp(msg)
                assert record_ns == stamp, topic

    wheels = rec.of_type(WheelSample)
    joints = [m for _, m in msgs["/joint_states"]]
    assert [_stamp(m) for m in joints] == [w.stamp_ns for w in wheels]
    for w, m in zip(wheels, joints, strict=True):
        assert list(m.name) == list(WHEEL_JOINTS)
        assert m.position.tolist() == [w.left_rad, w.right_rad]  # float64: exact

    scans = rec.of_type(ScanSample)
    for s, (_, m) in zip(scans, msgs["/scan"], strict=True):
        assert m.header.frame_id == "base_scan"
        assert m.ranges.dtype == np.float32
        np.testing.assert_array_equal(m.ranges, s.ranges.astype(np.float32))
        assert m.angle_min == np.float32(s.angle_min)
        assert m.angle_increment == np.float32(s.angle_increment)
        assert (m.range_min, m.range_max) == (np.float32(s.range_min), np.float32(s.range_max))
        assert m.angle_max == pytest.approx(s.angle_min + 89 * s.angle_increment, rel=1e-6)

    truth = rec.of_type(TruthSample)
    for ts, (_, m) in zip(truth, msgs["/ground_truth"], strict=True):
        assert (m.header.frame_id, m.child_frame_id) == ("map", "base_footprint")
        q = m.pose.pose.orientation
        yaw = quaternion_to_yaw(q.x, q.y, q.z, q.w)
        got = Pose2(m.pose.pose.position.x, m.pose.pose.position.y, yaw)
        np.testing.assert_allclose(got.as_array(), ts.pose.as_array(), rtol=0, atol=1e-15)

    for ls, (_, m) in zip(rec.of_type(LandmarkSample), msgs["/fake_sensor"], strict=True):
        assert m.markers[0].action == 3  # DELETEALL, then one cylinder per observation
        cylinders = m.markers[1:]
        assert [c.type for c in cylinders] == [3] * len(ls.range_m)
        assert {c.ns for c in cylinders} <= {"unidentified" if ls.ids is None else "landmark"}
        if ls.ids is not None:
            assert [c.id for c in cylinders] == ls.ids.tolist()
        xy = np.array([[c.pose.position.x, c.pose.position.y] for c in cylinders]).reshape(-1, 2)
        np.testing.assert_allclose(xy[:, 0], ls.range_m * np.cos(ls.bearing_rad), atol=1e-15)
        np.testing.assert_allclose(xy[:, 1], ls.range_m * np.sin(ls.bearing_rad), atol=1e-15)

    ((_, tf),) = msgs["/tf_static"]
    (t,) = tf.transforms
    assert (t.header.frame_id, t.child_frame_id) == ("base_footprint", "base_scan")
    assert t.transform.translation.x == rec.robot.lidar_mount.x


@pytest.mark.parametrize(("name", "storage"), LAYOUTS)
def test_read_then_written_again_gives_the_same_messages(
    tmp_path: Path, name: str, storage: Storage
) -> None:
    rec = _recording()
    (tmp_path / "a").mkdir()
    first = write_recording_bag(rec, tmp_path / "a" / name, storage=storage)
    back = read_bag(first)
    assert [type(s) for s in back.samples] == [type(s) for s in rec.samples]
    assert [s.stamp_ns for s in back.samples] == [s.stamp_ns for s in rec.samples]
    (tmp_path / "b").mkdir()
    second = write_recording_bag(back, tmp_path / "b" / name, storage=storage)
    a, b = _messages(first), _messages(second)
    assert {k: len(v) for k, v in a.items()} == {k: len(v) for k, v in b.items()}
    # exact except where a value passes a trigonometric function on the way: marker centres
    # (r cos b from hypot/atan2), truth quaternions (yaw from atan2) and the truth twists
    # differenced from those poses
    tolerance: Mapping[str, float] = {"/fake_sensor": 1e-15, "/ground_truth": 1e-12}
    # a scan carries angle_min and the increment; angle_max is derived from them, in float32
    fields = {"/scan.angle_max": 2.0**-23}
    for topic in a:
        for (ta, ma), (tb, mb) in zip(a[topic], b[topic], strict=True):
            assert ta == tb
            _assert_same_message(
                ma, mb, atol=tolerance.get(topic, 0.0), where=topic, fields=fields
            )


def test_velocities_round_trip_through_odometry_twists(tmp_path: Path) -> None:
    samples = tuple(
        VelocitySample(10 * MS + k * 15 * MS, 0.2 + 0.01 * k, 0.5 * math.sin(0.1 * k))
        for k in range(40)
    )
    rec = Recording("vel", RobotDescription(), samples)
    for name, storage in (("v.mcap", "mcap"), ("v.db3", "sqlite3")):
        path = write_recording_bag(rec, tmp_path / name, storage=storage)  # type: ignore[arg-type]
        msgs = _messages(path)
        odom = [m for _, m in msgs["/odom"]]
        assert [(m.twist.twist.linear.x, m.twist.twist.angular.z) for m in odom] == [
            (s.v_m_s, s.w_rad_s) for s in samples
        ]
        assert [_stamp(m) for m in odom] == [s.stamp_ns for s in samples]
        got = read_bag(path).of_type(VelocitySample)
        assert got == list(samples)

"""Simulated recordings written as other robots' bags (with rosbags), for the bag tests.

- :func:`rplidar_bag`: ``sensor_msgs/LaserScan`` on ``/sensors/scan`` with 926-937 beams (the
  count drawn per scan; ranges interpolated in angle from the simulator's 360-beam scan), the
  two wheel speeds as ``std_msgs/Float64`` in rev/s on ``/actuators/esc/wheel_velocity_axis0``
  (left) and ``..._axis1`` (right, sign flipped), no ``/tf_static``, no truth.
- :func:`jackal_bag`: ``/scan``, the *commanded* ``geometry_msgs/Twist`` on ``/cmd_vel`` (the
  command source of the scenario replayed on the simulated motion: before the drive's rate
  limit, wheel-rate noise and slip), truth as ``geometry_msgs/PoseStamped`` on
  ``/vrpn_client_node/jackal/pose``; ROS 1 ``.bag`` or ROS 2 folder.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from twinslam.frontend.types import Recording, ScanSample, TruthSample, WheelSample
from twinslam.sim.commands import make_source
from twinslam.sim.robot import Motion, simulate_motion
from twinslam.sim.run import simulate
from twinslam.sim.scenario import Scenario, load_scenario

LEFT = "/actuators/esc/wheel_velocity_axis0"
RIGHT = "/actuators/esc/wheel_velocity_axis1"
VRPN = "/vrpn_client_node/jackal/pose"


class PlainBag:
    """One writer for ROS 1 (``.bag``) and ROS 2 (a folder) bags of plain messages."""

    def __init__(self, path: Path) -> None:
        self.ros1 = path.suffix == ".bag"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        self.writer: Any = (
            Writer1(path)
            if self.ros1
            else Writer2(path, version=8, storage_plugin=StoragePlugin.MCAP)
        )
        self.conns: dict[str, Any] = {}
        self.queue: list[tuple[int, str, Any]] = []

    def t(self, ns: int) -> Any:
        return self.store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def hdr(self, ns: int, frame: str) -> Any:
        cls = self.store.types["std_msgs/msg/Header"]
        if self.ros1:
            return cls(seq=0, stamp=self.t(ns), frame_id=frame)
        return cls(stamp=self.t(ns), frame_id=frame)

    def msg(self, name: str, **fields: Any) -> Any:
        return self.store.types[name](**fields)

    def add(self, ns: int, topic: str, msg: Any) -> None:
        self.queue.append((ns, topic, msg))

    def write(self) -> None:
        self.queue.sort(key=lambda item: item[0])
        self.writer.open()
        for ns, topic, msg in self.queue:
            kind = msg.__msgtype__
            if topic not in self.conns:
                self.conns[topic] = self.writer.add_connection(topic, kind, typestore=self.store)
            data = (
                self.store.serialize_ros1(msg, kind)
                if self.ros1
                else self.store.serialize_cdr(msg, kind)
            )
            self.writer.write(self.conns[topic], ns, data)
        self.writer.close()

    def scan(self, ns: int, frame: str, ranges: np.ndarray, rmin: float, rmax: float) -> Any:
        n = len(ranges)
        return self.msg(
            "sensor_msgs/msg/LaserScan",
            header=self.hdr(ns, frame),
            angle_min=0.0,
            angle_max=2 * math.pi * (n - 1) / n,
            angle_increment=2 * math.pi / n,
            time_increment=0.0,
            scan_time=0.2,
            range_min=rmin,
            range_max=rmax,
            ranges=np.asarray(ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )


def resample(scan: ScanSample, beams: int) -> np.ndarray:
    """The scan's ranges at ``beams`` equally spaced angles over the full turn: linear in angle
    between two returns closer than 5 cm, the nearest beam elsewhere (edges stay edges)."""
    r = scan.ranges
    n = len(r)
    pos = np.arange(beams) * (n / beams)
    i0 = np.floor(pos).astype(int) % n
    i1 = (i0 + 1) % n
    f = pos - np.floor(pos)
    a, b = r[i0], r[i1]
    ok = (a > 0) & (b > 0) & np.isfinite(a) & np.isfinite(b) & (np.abs(a - b) < 0.05)
    nearest = np.where(f < 0.5, a, b)
    out: np.ndarray = np.where(ok, (1 - f) * a + f * b, nearest)
    return out


def _simulated(world: str, seed: int, duration_s: float) -> tuple[Recording, Scenario, Motion]:
    rec = simulate(world, seed, duration_s=duration_s)
    sc = load_scenario(world).with_duration(duration_s)
    motion_rng, _, _ = np.random.default_rng(seed).spawn(3)
    return rec, sc, simulate_motion(sc, motion_rng)


def rplidar_bag(
    path: Path, *, world: str = "landmark_field", seed: int = 0, duration_s: float = 40.0
) -> Recording:
    """Write the RPLidar robot's bag of a simulated run (module docstring); the recording."""
    rec, _sc, _ = _simulated(world, seed, duration_s)
    bag = PlainBag(path)
    rng = np.random.default_rng(seed + 1000)
    for s in rec.of_type(ScanSample):
        ranges = resample(s, int(rng.integers(926, 938)))
        bag.add(
            s.stamp_ns,
            "/sensors/scan",
            bag.scan(s.stamp_ns, "laser", ranges, s.range_min, s.range_max),
        )
    wheels = rec.of_type(WheelSample)
    for a, b in itertools.pairwise(wheels):
        dt = (b.stamp_ns - a.stamp_ns) / 1e9
        rev_l = (b.left_rad - a.left_rad) / dt / (2 * math.pi)
        rev_r = (b.right_rad - a.right_rad) / dt / (2 * math.pi)
        bag.add(a.stamp_ns, LEFT, bag.msg("std_msgs/msg/Float64", data=rev_l))
        bag.add(a.stamp_ns, RIGHT, bag.msg("std_msgs/msg/Float64", data=-rev_r))
    bag.write()
    return rec


def jackal_bag(
    path: Path, *, world: str = "landmark_field", seed: int = 0, duration_s: float = 40.0
) -> Recording:
    """Write the Jackal's bag of a simulated run (module docstring); the recording."""
    rec, sc, motion = _simulated(world, seed, duration_s)
    bag = PlainBag(path)
    for s in rec.of_type(ScanSample):
        bag.add(
            s.stamp_ns,
            "/scan",
            bag.scan(s.stamp_ns, "base_laser", s.ranges, s.range_min, s.range_max),
        )
    source = make_source(sc.command)
    stride = motion.encoder_stride
    dt = motion.step_ns * 1e-9
    vector3 = "geometry_msgs/msg/Vector3"
    for k in range((len(motion.x) - 1) // stride):
        i = k * stride
        twist = source.twist(i * dt, float(motion.x[i]), float(motion.y[i]), float(motion.theta[i]))
        msg = bag.msg(
            "geometry_msgs/msg/Twist",
            linear=bag.msg(vector3, x=twist.vx, y=0.0, z=0.0),
            angular=bag.msg(vector3, x=0.0, y=0.0, z=twist.omega),
        )
        bag.add(i * motion.step_ns, "/cmd_vel", msg)
    for t in rec.of_type(TruthSample):
        p = t.pose
        pose = bag.msg(
            "geometry_msgs/msg/Pose",
            position=bag.msg("geometry_msgs/msg/Point", x=p.x, y=p.y, z=0.0),
            orientation=bag.msg(
                "geometry_msgs/msg/Quaternion",
                x=0.0,
                y=0.0,
                z=math.sin(p.theta / 2),
                w=math.cos(p.theta / 2),
            ),
        )
        bag.add(
            t.stamp_ns,
            VRPN,
            bag.msg(
                "geometry_msgs/msg/PoseStamped", header=bag.hdr(t.stamp_ns, "world"), pose=pose
            ),
        )
    bag.write()
    return rec

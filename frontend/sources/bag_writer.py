"""Writing a Recording as a ROS 2 bag: :func:`write_recording_bag` (``twinslam simulate --out``).

The bag holds the topics of the contract (:mod:`twinslam.frontend.sources.bag_topics`) with
standard Humble message types, so that :func:`~twinslam.frontend.sources.bag_reader.read_bag`
reads it back as the same samples and ``ros2 bag play`` replays it to RViz:

- ``/tf_static`` (tf2_msgs/TFMessage): ``base_footprint -> base_scan``, the robot's
  ``lidar_mount``; offered QoS reliable, transient-local, keep-last 1 (what
  ``tf2_ros.StaticTransformBroadcaster`` offers), so that RViz receives it on replay;
- ``/joint_states`` (sensor_msgs/JointState): ``wheel_left_joint``, ``wheel_right_joint``
  positions [rad] as a TurtleBot3 publishes them; velocities = backward differences [rad/s];
- ``/odom`` (nav_msgs/Odometry): velocity samples as twists (the pose is their dead reckoning
  from the identity);
- ``/scan`` (sensor_msgs/LaserScan): frame ``base_scan``; ranges and angles become float32;
- ``/fake_sensor`` (visualization_msgs/MarkerArray): a DELETEALL, then one CYLINDER per visible
  landmark, marker id = landmark id (namespace ``landmark``; ``unidentified`` and an index when
  the sample has no ids), centre ``(r cos b, r sin b)`` in ``base_footprint``, diameter the true
  landmark's where known;
- ``/ground_truth`` (nav_msgs/Odometry): ``map -> base_footprint``; the twist is the body-frame
  velocity towards the next pose.

Only the topics of the sample kinds present are written.  Header stamps and record times are the
samples' ``stamp_ns``.  Beside the bag goes the sidecar ``<bag>.twinslam.yaml``
(:mod:`twinslam.frontend.sources.bag_sidecar`): robot description, initial pose, true landmarks
and the recording's metadata.  The writing is atomic
(:func:`~twinslam.frontend.sources.bag_files.write_bag_atomically`).

What a round trip keeps: stamps, wheel angles, velocities and truth poses exactly (float64, up
to the yaw's quaternion round-off); scan fields to float32 precision; landmark ranges and
bearings to float64 round-off of ``hypot``/``atan2``; ids, robot, initial pose, true landmarks
and metadata through the sidecar.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Point as Point,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Pose as PoseMsg,
)
from rosbags.typesys.stores.ros2_humble import (
    sensor_msgs__msg__JointState as JointState,
)
from rosbags.typesys.stores.ros2_humble import (
    sensor_msgs__msg__LaserScan as LaserScan,
)
from rosbags.typesys.stores.ros2_humble import (
    tf2_msgs__msg__TFMessage as TFMessage,
)
from rosbags.typesys.stores.ros2_humble import (
    visualization_msgs__msg__Marker as Marker,
)
from rosbags.typesys.stores.ros2_humble import (
    visualization_msgs__msg__MarkerArray as MarkerArray,
)

from twinslam.frontend.se2 import Pose2, Twist2D, integrate_twist, log_pose
from twinslam.frontend.sources.bag_files import BagSink, Storage, write_bag_atomically
from twinslam.frontend.sources.bag_messages import (
    CYLINDER_HEIGHT_M,
    TF_STATIC_QOS,
    color_msg,
    delete_all,
    header_msg,
    marker_msg,
    odometry_msg,
    quaternion_msg,
    transform_msg,
)
from twinslam.frontend.sources.bag_sidecar import dump_sidecar, recording_sidecar, sidecar_path
from twinslam.frontend.sources.bag_topics import (
    BASE_FRAME,
    DEFAULT_TOPICS,
    LANDMARK_NS,
    LIDAR_FRAME,
    MAP_FRAME,
    ODOM_FRAME,
    UNIDENTIFIED_NS,
    WHEEL_JOINTS,
)
from twinslam.frontend.types import (
    NS_PER_S,
    LandmarkSample,
    Recording,
    ScanSample,
    TruthSample,
    VelocitySample,
    WheelSample,
)

#: The topic of each role in a recorded bag.
TOPICS: Mapping[str, str] = DEFAULT_TOPICS


def _forward_twists(truth: Sequence[TruthSample]) -> list[Twist2D]:
    """Body-frame velocity from each truth pose to the next, ``log(T_k^-1 T_k+1) / dt``."""
    out: list[Twist2D] = []
    for k, sample in enumerate(truth):
        j = k + 1 if k + 1 < len(truth) else k - 1
        if j < 0:
            out.append(Twist2D(0.0, 0.0, 0.0))
            continue
        a, b = (sample, truth[j]) if j > k else (truth[j], sample)
        dt = (b.stamp_ns - a.stamp_ns) / NS_PER_S
        if dt <= 0:
            out.append(Twist2D(0.0, 0.0, 0.0))
            continue
        xi = log_pose(a.pose.between(b.pose))
        out.append(Twist2D(xi.omega / dt, xi.vx / dt, xi.vy / dt))
    return out


def _landmark_markers(
    sample: LandmarkSample, diameters: Mapping[int, float], default_diameter_m: float
) -> MarkerArray:
    stamp = sample.stamp_ns
    ns = LANDMARK_NS if sample.ids is not None else UNIDENTIFIED_NS
    markers: list[Any] = [delete_all(stamp, BASE_FRAME, ns)]
    x = sample.range_m * np.cos(sample.bearing_rad)
    y = sample.range_m * np.sin(sample.bearing_rad)
    for i in range(len(sample.range_m)):
        marker_id = int(sample.ids[i]) if sample.ids is not None else i
        d = (
            diameters.get(marker_id, default_diameter_m)
            if sample.ids is not None
            else (default_diameter_m)
        )
        markers.append(
            marker_msg(
                stamp,
                BASE_FRAME,
                ns,
                marker_id,
                Marker.CYLINDER,
                pose=PoseMsg(
                    position=Point(x=float(x[i]), y=float(y[i]), z=0.5 * CYLINDER_HEIGHT_M),
                    orientation=quaternion_msg(0.0),
                ),
                scale=(d, d, CYLINDER_HEIGHT_M),
                color=color_msg((0.9, 0.8, 0.1), 0.8),
            )
        )
    return MarkerArray(markers=markers)


def write_recording_bag(
    recording: Recording,
    path: Path | str,
    *,
    storage: Storage = "mcap",
    overwrite: bool = False,
) -> Path:
    """Record ``recording`` as a ROS 2 bag at ``path`` plus its sidecar; returns ``path``.

    See the module docstring for topics, types, frames and layout.  Raises
    :class:`BagWriteError` (nothing written) if the path is taken (without ``overwrite``), its
    folder is missing, its suffix contradicts ``storage``, or writing fails.
    """
    target = Path(path)
    true = recording.true_landmarks
    diameters: dict[int, float] = {}
    default_d = 0.1
    if true is not None and len(true.ids):
        finite = true.radii_m[np.isfinite(true.radii_m)]
        if len(finite):
            default_d = 2.0 * float(np.median(finite))
        diameters = {
            int(i): 2.0 * float(r) if math.isfinite(r) else default_d
            for i, r in zip(true.ids, true.radii_m, strict=True)
        }

    def fill(bag: BagSink) -> Mapping[Path, str]:
        start = recording.start_ns
        mount = recording.robot.lidar_mount
        bag.write(
            TOPICS["tf_static"],
            start,
            TFMessage(transforms=[transform_msg(start, BASE_FRAME, LIDAR_FRAME, mount)]),
            TF_STATIC_QOS,
        )
        truth = recording.of_type(TruthSample)
        truth_twists = dict(zip((id(s) for s in truth), _forward_twists(truth), strict=True))
        last_wheel: WheelSample | None = None
        odom_pose = Pose2.identity()
        last_velocity: VelocitySample | None = None
        for sample in recording.samples:
            stamp = sample.stamp_ns
            if isinstance(sample, WheelSample):
                vel = [0.0, 0.0]
                if last_wheel is not None and stamp > last_wheel.stamp_ns:
                    dt = (stamp - last_wheel.stamp_ns) / NS_PER_S
                    vel = [
                        (sample.left_rad - last_wheel.left_rad) / dt,
                        (sample.right_rad - last_wheel.right_rad) / dt,
                    ]
                last_wheel = sample
                bag.write(
                    TOPICS["wheels"],
                    stamp,
                    JointState(
                        header=header_msg(stamp, ""),
                        name=list(WHEEL_JOINTS),
                        position=np.array([sample.left_rad, sample.right_rad]),
                        velocity=np.array(vel),
                        effort=np.zeros(0),
                    ),
                )
            elif isinstance(sample, VelocitySample):
                if last_velocity is not None:
                    dt = (stamp - last_velocity.stamp_ns) / NS_PER_S
                    odom_pose = odom_pose @ integrate_twist(
                        Twist2D(last_velocity.w_rad_s, last_velocity.v_m_s).scaled(dt)
                    )
                last_velocity = sample
                bag.write(
                    TOPICS["odometry"],
                    stamp,
                    odometry_msg(
                        stamp, ODOM_FRAME, BASE_FRAME, odom_pose, sample.v_m_s, sample.w_rad_s
                    ),
                )
            elif isinstance(sample, ScanSample):
                n = len(sample.ranges)
                bag.write(
                    TOPICS["scan"],
                    stamp,
                    LaserScan(
                        header=header_msg(stamp, LIDAR_FRAME),
                        angle_min=sample.angle_min,
                        angle_max=sample.angle_min + max(n - 1, 0) * sample.angle_increment,
                        angle_increment=sample.angle_increment,
                        time_increment=0.0,
                        scan_time=0.0,
                        range_min=sample.range_min,
                        range_max=sample.range_max,
                        ranges=np.asarray(sample.ranges, dtype=np.float32),
                        intensities=np.zeros(0, dtype=np.float32),
                    ),
                )
            elif isinstance(sample, LandmarkSample):
                bag.write(
                    TOPICS["landmarks"], stamp, _landmark_markers(sample, diameters, default_d)
                )
            elif isinstance(sample, TruthSample):
                xi = truth_twists[id(sample)]
                bag.write(
                    TOPICS["truth"],
                    stamp,
                    odometry_msg(stamp, MAP_FRAME, BASE_FRAME, sample.pose, xi.vx, xi.omega),
                )
        used = {role: topic for role, topic in TOPICS.items() if topic in bag.counts}
        doc = recording_sidecar(recording, topics=used, message_counts=bag.counts)
        return {sidecar_path(target): dump_sidecar(doc)}

    return write_bag_atomically(target, storage, fill, overwrite=overwrite)


__all__ = ["TOPICS", "write_recording_bag"]

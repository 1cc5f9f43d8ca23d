"""ROS 2 Humble messages built from twinslam's types, for the bag writers.

One place turns a planar pose into a ``geometry_msgs`` pose, transform or odometry message
(through :func:`twinslam.frontend.se2.yaw_to_quaternion`), a stamp in nanoseconds into a
``builtin_interfaces/Time``, and fills every field of a ``visualization_msgs/Marker``.  Used by
:mod:`twinslam.frontend.sources.bag_writer` (recordings) and :mod:`twinslam.compare.export`
(result bags).  The quality-of-service profiles are those a ROS 2 publisher offers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys.stores.ros2_humble import (
    builtin_interfaces__msg__Duration as Duration,
)
from rosbags.typesys.stores.ros2_humble import (
    builtin_interfaces__msg__Time as Time,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Point as Point,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Pose as PoseMsg,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__PoseWithCovariance as PoseWithCovariance,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Quaternion as Quaternion,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Transform as Transform,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__TransformStamped as TransformStamped,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Twist as Twist,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__TwistWithCovariance as TwistWithCovariance,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__Vector3 as Vector3,
)
from rosbags.typesys.stores.ros2_humble import (
    nav_msgs__msg__Odometry as Odometry,
)
from rosbags.typesys.stores.ros2_humble import (
    sensor_msgs__msg__CompressedImage as CompressedImage,
)
from rosbags.typesys.stores.ros2_humble import (
    std_msgs__msg__ColorRGBA as ColorRGBA,
)
from rosbags.typesys.stores.ros2_humble import (
    std_msgs__msg__Header as Header,
)
from rosbags.typesys.stores.ros2_humble import (
    visualization_msgs__msg__Marker as Marker,
)
from rosbags.typesys.stores.ros2_humble import (
    visualization_msgs__msg__MeshFile as MeshFile,
)

from twinslam.frontend.se2 import Pose2, yaw_to_quaternion
from twinslam.frontend.types import NS_PER_S

_UNSPECIFIED = QosTime(0, 0)
#: What tf2_ros' StaticBroadcasterQoS offers: reliable, transient-local, keep-last 1.
TF_STATIC_QOS = Qos(
    history=QosHistory.KEEP_LAST,
    depth=1,
    reliability=QosReliability.RELIABLE,
    durability=QosDurability.TRANSIENT_LOCAL,
    deadline=_UNSPECIFIED,
    lifespan=_UNSPECIFIED,
    liveliness=QosLiveliness.AUTOMATIC,
    liveliness_lease_duration=_UNSPECIFIED,
    avoid_ros_namespace_conventions=False,
)
#: The default publisher QoS of rclcpp (reliable, volatile, keep-last 10).
DEFAULT_QOS = TF_STATIC_QOS._replace(depth=10, durability=QosDurability.VOLATILE)

#: Height of the landmark cylinders drawn [m] (display only).
CYLINDER_HEIGHT_M = 0.25



def time_msg(stamp_ns: int) -> Time:
    """Integer nanoseconds as ``builtin_interfaces/Time`` (seconds and nanoseconds)."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def header_msg(stamp_ns: int, frame: str) -> Header:
    """A ``std_msgs/Header`` at ``stamp_ns`` in ``frame``."""
    return Header(stamp=time_msg(stamp_ns), frame_id=frame)


def quaternion_msg(theta: float) -> Quaternion:
    """The rotation by ``theta`` about z as a quaternion (the one yaw-to-quaternion)."""
    x, y, z, w = yaw_to_quaternion(theta)
    return Quaternion(x=x, y=y, z=z, w=w)


def pose_msg(pose: Pose2, z: float = 0.0) -> PoseMsg:
    """A planar pose as a 3-D ``geometry_msgs/Pose`` at height ``z``."""
    return PoseMsg(position=Point(x=pose.x, y=pose.y, z=z), orientation=quaternion_msg(pose.theta))


def transform_msg(stamp_ns: int, parent: str, child: str, pose: Pose2) -> TransformStamped:
    """``T_parent_child = pose`` as a ``geometry_msgs/TransformStamped``."""
    return TransformStamped(
        header=header_msg(stamp_ns, parent),
        child_frame_id=child,
        transform=Transform(
            translation=Vector3(x=pose.x, y=pose.y, z=0.0), rotation=quaternion_msg(pose.theta)
        ),
    )


def odometry_msg(
    stamp_ns: int, frame: str, child: str, pose: Pose2, v_m_s: float, w_rad_s: float
) -> Odometry:
    """Odometry of ``child`` in ``frame``: the pose and the body-frame twist ``(v, w)``
    (covariances zero: not known)."""
    return Odometry(
        header=header_msg(stamp_ns, frame),
        child_frame_id=child,
        pose=PoseWithCovariance(pose=pose_msg(pose), covariance=np.zeros(36)),
        twist=TwistWithCovariance(
            twist=Twist(
                linear=Vector3(x=v_m_s, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=w_rad_s)
            ),
            covariance=np.zeros(36),
        ),
    )


def color_msg(rgb: tuple[float, float, float], alpha: float = 1.0) -> ColorRGBA:
    """An RGBA colour (components in [0, 1])."""
    return ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)


def marker_msg(
    stamp_ns: int,
    frame: str,
    ns: str,
    marker_id: int,
    kind: int,
    *,
    action: int = Marker.ADD,
    pose: PoseMsg | None = None,
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0),
    color: ColorRGBA | None = None,
    points: Sequence[Point] = (),
) -> Marker:
    """A ``visualization_msgs/Marker`` with every field filled (lifetime 0: forever)."""
    return Marker(
        header=header_msg(stamp_ns, frame),
        ns=ns,
        id=int(marker_id),
        type=kind,
        action=action,
        pose=pose or pose_msg(Pose2.identity()),
        scale=Vector3(x=scale[0], y=scale[1], z=scale[2]),
        color=color or color_msg((1.0, 1.0, 1.0)),
        lifetime=Duration(sec=0, nanosec=0),
        frame_locked=False,
        points=list(points),
        colors=[],
        texture_resource="",
        texture=CompressedImage(
            header=header_msg(0, ""), format="", data=np.zeros(0, dtype=np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=MeshFile(filename="", data=np.zeros(0, dtype=np.uint8)),
        mesh_use_embedded_materials=False,
    )


def delete_all(stamp_ns: int, frame: str, ns: str) -> Marker:
    """A DELETEALL marker: clears the markers of ``ns`` before a new set."""
    return marker_msg(stamp_ns, frame, ns, 0, Marker.CUBE, action=Marker.DELETEALL)


__all__ = [
    "CYLINDER_HEIGHT_M",
    "DEFAULT_QOS",
    "TF_STATIC_QOS",
    "color_msg",
    "delete_all",
    "header_msg",
    "marker_msg",
    "odometry_msg",
    "pose_msg",
    "quaternion_msg",
    "time_msg",
    "transform_msg",
]

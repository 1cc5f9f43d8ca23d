"""The bag contract: which topics and message types twinslam reads and writes, and what for.

A bag (ROS 2 MCAP or sqlite3, a rosbag2 folder or a single storage file, or a ROS 1 ``.bag``)
is read by :func:`twinslam.frontend.sources.bag_reader.read_bag` into a
:class:`~twinslam.frontend.types.Recording`; a Recording is written as a ROS 2 bag by
:func:`twinslam.frontend.sources.bag_writer.write_recording_bag` with the same topics, so that a
written bag reads back as the same samples.  Each *role* below has a default topic; the topic
names are fields of :class:`BagOptions` (``--scan-topic`` and ``--odom-topic`` on the command
line set ``scan_topic`` and ``odom_topic``).

=====================  ======================================  ==================================
role, default topic    message type                            becomes
=====================  ======================================  ==================================
scan ``/scan``         sensor_msgs/msg/LaserScan               :class:`ScanSample` (ranges as
                                                               float64 copies of the float32s)
wheels                 sensor_msgs/msg/JointState              :class:`WheelSample`: positions
``/joint_states``                                              [rad] of the wheel joints
                                                               ``wheel_left_joint`` and
                                                               ``wheel_right_joint``; when no
                                                               message has positions, velocities
                                                               integrated by the trapezoid rule
odometry ``/odom``     nav_msgs/msg/Odometry                   :class:`VelocitySample` from the
                                                               twist in the child frame
                                                               (``v = linear.x``,
                                                               ``w = angular.z``); when every
                                                               twist is zero, from differenced
                                                               poses ``log(T_k^-1 T_k+1) / dt``.
                                                               Used only when there are no wheels.
landmarks              visualization_msgs/msg/MarkerArray      :class:`LandmarkSample`: each ADD
``/fake_sensor``                                               CYLINDER marker in a robot frame,
                                                               ``r = hypot(x, y)``,
                                                               ``b = atan2(y, x)``; namespace
                                                               ``landmark``: id = marker id,
                                                               namespace ``unidentified``: no ids
truth                  nav_msgs/msg/Odometry,                  :class:`TruthSample` (planar
``/ground_truth``      geometry_msgs/msg/PoseStamped or        projection: x, y, yaw)
                       geometry_msgs/msg/PoseWithCovariance-
                       Stamped
tf_static              tf2_msgs/msg/TFMessage                  the lidar mount
``/tf_static``                                                 ``T_base_footprint_base_scan``
=====================  ======================================  ==================================

Further roles, found by type where the default name is absent
(:mod:`twinslam.frontend.sources.bag_roles`): two ``std_msgs/Float64`` or ``Float32``
wheel-speed topics (``wheel_pair``: integrated in ``BagOptions.wheel_units`` with
``wheel_signs``), ``geometry_msgs/Twist`` or ``TwistStamped`` on ``/cmd_vel`` (``twist``, a
commanded velocity), ``odom -> base_link`` on ``/tf`` (``tf``), and ground truth from a pose
topic or a TF frame pair (``truth_frames``).  A bag needs at least one role of
:data:`MEASUREMENT_ROLES`.  Motion comes from the first of :data:`MOTION_PRIORITY` the bag
has (``BagOptions.motion`` chooses one), scan matching of the scans included
(:mod:`twinslam.frontend.sources.bag_motion_plan`).

Frames follow REP 105: ``map -> odom -> base_footprint -> base_scan``.  Landmark markers are
read in ``base_footprint`` or ``base_link`` (or with an empty frame id) and in the scan's frame
(moved to the base through the lidar mount); cylinders in other frames are ignored and counted.
The lidar mount is the transform from ``base_footprint`` (or ``base_link``) to the scans' frame
on ``/tf_static``, whichever way the tree hangs.

Time: samples are ordered by their header stamps, never by record times (a bag's record times
are the recorder's wall clock); a topic whose header stamps are all zero falls back to record
times.  Within one topic, messages are stably sorted by stamp and a repeated stamp keeps its
first message; out-of-order and duplicated stamps and gaps longer than :data:`GAP_FACTOR`
median periods are counted and reported in ``recording.metadata["warnings"]``.  Across topics,
samples at one stamp are ordered motion, truth, landmarks, scans (:data:`KIND_ORDER`).

The robot description (wheel geometry for joint states) comes from a robot YAML
(:func:`twinslam.frontend.sources.bag_robot.load_robot_yaml`, ``--robot-yaml``), else from the
sidecar ``<bag>.twinslam.yaml`` (:mod:`twinslam.frontend.sources.bag_sidecar`); the lidar mount
from ``/tf_static`` overrides both.  The user's guide to all of this is ``docs/bags.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from twinslam.frontend.checks import require_choice, require_positive
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.scan_matching import ScanMatchConfig
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import (
    LandmarkSample,
    ScanSample,
    TruthSample,
    VelocitySample,
    WheelSample,
)

# frames (REP 105) ----------------------------------------------------------------------------

MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_footprint"
LIDAR_FRAME = "base_scan"
#: Frames taken as the robot base for landmark markers (planar robots: base_link over footprint).
ROBOT_BASE_FRAMES = ("base_footprint", "base_link")
WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")
#: Marker namespace of landmark cylinders whose marker id is the landmark id ...
LANDMARK_NS = "landmark"
#: ... and of cylinders without a known id (the marker id is then only an index).
UNIDENTIFIED_NS = "unidentified"

# message types ---------------------------------------------------------------------------------

LASER_SCAN = "sensor_msgs/msg/LaserScan"
JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
FLOAT64 = "std_msgs/msg/Float64"
FLOAT32 = "std_msgs/msg/Float32"

#: visualization_msgs/Marker type and action codes that the reader looks at.
MARKER_CYLINDER = 3
MARKER_ADD = 0
MARKER_DELETE = 2
MARKER_DELETEALL = 3

# roles -----------------------------------------------------------------------------------------

#: The default topic of each role: what :func:`write_recording_bag` writes and what a TurtleBot3
#: publishes.
DEFAULT_TOPICS: Mapping[str, str] = {
    "scan": "/scan",
    "wheels": "/joint_states",
    "odometry": "/odom",
    "landmarks": "/fake_sensor",
    "truth": "/ground_truth",
    "tf_static": "/tf_static",
}
TF_STATIC_TOPIC = DEFAULT_TOPICS["tf_static"]

#: The message types accepted for each role (a topic of another type is refused).
EXPECTED_TYPES: Mapping[str, tuple[str, ...]] = {
    "scan": (LASER_SCAN,),
    "wheels": (JOINT_STATE,),
    "odometry": (ODOMETRY,),
    "landmarks": (MARKER_ARRAY,),
    "truth": (ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED, TRANSFORM_STAMPED, TF_MESSAGE),
    "tf_static": (TF_MESSAGE,),
    "wheel_pair": (FLOAT64, FLOAT32),
    "twist": (TWIST, TWIST_STAMPED),
    "tf": (TF_MESSAGE,),
}
#: What each role is for, in words (messages and ``twinslam bag-info``).
ROLE_TEXT: Mapping[str, str] = {
    "scan": "lidar scans",
    "wheels": "motion (wheel angles)",
    "odometry": "motion (velocities from odometry)",
    "landmarks": "landmark observations",
    "truth": "ground truth",
    "tf_static": "static transforms (lidar mount)",
    "wheel_pair": "motion (wheel speeds)",
    "twist": "motion (commanded velocity)",
    "tf": "motion (transforms odom -> base)",
}
#: Default topics of the roles that bags twinslam writes do not carry.
OTHER_TOPICS: Mapping[str, str] = {"twist": "/cmd_vel", "tf": "/tf"}
#: The motion sources ``BagOptions.motion`` chooses from (``auto``: the first of
#: :data:`MOTION_PRIORITY` the bag has).
MOTIONS = ("auto", "wheels", "odom", "twist", "tf", "scan")
#: ``auto``: measured motion before commanded motion; scan matching before a commanded twist.
MOTION_PRIORITY = ("wheels", "odom", "tf", "scan", "twist")
#: Units of scalar wheel-speed topics and their factor to [rad/s] (``m/s`` also divides by the
#: wheel radius).
WHEEL_UNITS: Mapping[str, float] = {"rad/s": 1.0, "rev/s": 2.0 * math.pi, "m/s": 1.0}
#: Words in a topic's name that mark a pose topic as ground truth (a motion-capture system).
TRUTH_WORDS = ("ground_truth", "groundtruth", "vrpn", "mocap", "vicon", "optitrack", "qualisys")
#: Roles of which a bag needs at least one.
MEASUREMENT_ROLES = frozenset(
    {"scan", "wheels", "odometry", "landmarks", "wheel_pair", "twist", "tf"}
)

#: A gap is an interval longer than this many median periods of its topic.
GAP_FACTOR = 5.0

#: Order of sample kinds at equal stamps: motion first (so the motion up to a stamp is known
#: before a measurement at it), then truth, landmark observations and scans (as the simulator).
KIND_ORDER: Mapping[type, int] = {
    WheelSample: 0,
    VelocitySample: 0,
    TruthSample: 1,
    LandmarkSample: 2,
    ScanSample: 3,
}


@dataclass(frozen=True, slots=True)
class BagOptions:
    """Which topics to read and how (defaults: :data:`DEFAULT_TOPICS`).

    ``truth_topic=None`` reads no ground truth.  ``robot_yaml`` is a robot description file
    (see :func:`~twinslam.frontend.sources.bag_robot.load_robot_yaml`); its wheel joint names,
    when it gives them, replace the default ``left_wheel_joint`` and ``right_wheel_joint``.
    ``lidar_range_max_m`` clamps each scan's ``range_max`` to the sensor's real limit when the
    driver reports more.
    """

    scan_topic: str = DEFAULT_TOPICS["scan"]
    joint_topic: str = DEFAULT_TOPICS["wheels"]
    odom_topic: str = DEFAULT_TOPICS["odometry"]
    landmark_topic: str = DEFAULT_TOPICS["landmarks"]
    truth_topic: str | None = DEFAULT_TOPICS["truth"]
    robot_yaml: Path | None = None
    left_wheel_joint: str = WHEEL_JOINTS[0]
    right_wheel_joint: str = WHEEL_JOINTS[1]
    lidar_range_max_m: float | None = None
    tf_static_topic: str = TF_STATIC_TOPIC
    truth_frames: tuple[str, str] | None = None
    wheel_topics: tuple[str, str] | None = None
    wheel_units: Literal["rad/s", "rev/s", "m/s"] = "rad/s"
    wheel_signs: tuple[int, int] = (1, 1)
    twist_topic: str = OTHER_TOPICS["twist"]
    tf_topic: str = OTHER_TOPICS["tf"]
    odom_frames: tuple[str, str] = (ODOM_FRAME, "base_link")
    motion: Literal["auto", "wheels", "odom", "twist", "tf", "scan"] = "auto"
    lidar_mount: Pose2 | None = None
    allow_partial: bool = False
    allow_stationary: bool = False
    scan_matching: ScanMatchConfig = field(default_factory=ScanMatchConfig)

    def __post_init__(self) -> None:
        if self.lidar_range_max_m is not None:
            require_positive("BagOptions", lidar_range_max_m=self.lidar_range_max_m)
        require_choice("source", "motion", self.motion, MOTIONS)
        require_choice("source", "wheel_units", self.wheel_units, tuple(WHEEL_UNITS))
        if any(sign not in (1, -1) for sign in self.wheel_signs):
            raise ConfigError(f"wheel_signs: each is 1 or -1, got {list(self.wheel_signs)}")
        if self.wheel_topics is not None and self.wheel_topics[0] == self.wheel_topics[1]:
            raise ConfigError(
                f"wheel_topics: two different topics, got {self.wheel_topics[0]} twice"
            )

    def topics(self) -> dict[str, str | None]:
        """Role -> topic asked for (``None``: the role is not read)."""
        return {
            "scan": self.scan_topic,
            "wheels": self.joint_topic,
            "odometry": self.odom_topic,
            "landmarks": self.landmark_topic,
            "truth": self.truth_topic,
            "tf_static": self.tf_static_topic,
        }

    def wheel_rad_per_unit(self, wheel_radius_m: float) -> float:
        """Factor from the wheel-speed topics' unit to [rad/s] of wheel rotation."""
        if self.wheel_units == "m/s":
            return 1.0 / wheel_radius_m
        return WHEEL_UNITS[self.wheel_units]


__all__ = [
    "BASE_FRAME",
    "DEFAULT_TOPICS",
    "EXPECTED_TYPES",
    "GAP_FACTOR",
    "KIND_ORDER",
    "LANDMARK_NS",
    "LIDAR_FRAME",
    "MAP_FRAME",
    "MOTIONS",
    "MOTION_PRIORITY",
    "ODOM_FRAME",
    "OTHER_TOPICS",
    "ROBOT_BASE_FRAMES",
    "ROLE_TEXT",
    "TF_STATIC_TOPIC",
    "TRUTH_WORDS",
    "UNIDENTIFIED_NS",
    "WHEEL_JOINTS",
    "WHEEL_UNITS",
    "BagOptions",
]

"""ROS bags in and out: the one import for reading a bag and writing a Recording as one.

:func:`read_bag` turns a ROS 2 bag (MCAP or sqlite3, a bag folder or a single storage file) or a
ROS 1 bag into a :class:`~twinslam.frontend.types.Recording`; :func:`bag_info` lists what a bag
holds and what the reader would use it for; :func:`write_recording_bag` writes a Recording as a
ROS 2 bag that :func:`read_bag` reads back as the same samples.  The topics, message types and
frames that are read and written, and what each is for, are the contract in
:mod:`twinslam.frontend.sources.bag_topics` (the user's page: ``docs/bags.md``).

The work is done by one module per idea, all re-exported here:

- :mod:`~twinslam.frontend.sources.bag_topics`: the contract (topics, types, frames, roles)
  and :class:`BagOptions`;
- :mod:`~twinslam.frontend.sources.bag_robot`: the robot description from a robot YAML and
  the lidar mount from ``/tf_static``;
- :mod:`~twinslam.frontend.sources.bag_sidecar`: the ``<bag>.twinslam.yaml`` beside a bag;
- :mod:`~twinslam.frontend.sources.bag_index`: opening a bag, which topic serves which role,
  :func:`bag_info`;
- :mod:`~twinslam.frontend.sources.bag_decode`: messages to samples, one topic at a time;
- :mod:`~twinslam.frontend.sources.bag_reader`: :func:`read_bag`;
- :mod:`~twinslam.frontend.sources.bag_messages`, :mod:`~twinslam.frontend.sources.bag_files`
  and :mod:`~twinslam.frontend.sources.bag_writer`: messages from our types, atomic bag
  writing, :func:`write_recording_bag`.
"""

from __future__ import annotations

from twinslam.frontend.sources.bag_files import BagWriteError, Storage
from twinslam.frontend.sources.bag_index import BagInfo, TopicSummary, bag_info
from twinslam.frontend.sources.bag_reader import read_bag
from twinslam.frontend.sources.bag_robot import RobotYaml, lidar_mount_from_tf, load_robot_yaml
from twinslam.frontend.sources.bag_sidecar import (
    SIDECAR_FORMAT,
    SIDECAR_SUFFIX,
    SIDECAR_VERSION,
    Sidecar,
    dump_sidecar,
    find_sidecar,
    load_sidecar,
    plain,
    recording_sidecar,
    sidecar_path,
)
from twinslam.frontend.sources.bag_topics import (
    BASE_FRAME,
    GAP_FACTOR,
    JOINT_STATE,
    KIND_ORDER,
    LANDMARK_NS,
    LASER_SCAN,
    LIDAR_FRAME,
    MAP_FRAME,
    MARKER_ARRAY,
    ODOM_FRAME,
    ODOMETRY,
    POSE_COV_STAMPED,
    POSE_STAMPED,
    ROBOT_BASE_FRAMES,
    TF_MESSAGE,
    TF_STATIC_TOPIC,
    UNIDENTIFIED_NS,
    WHEEL_JOINTS,
    BagOptions,
)
from twinslam.frontend.sources.bag_writer import write_recording_bag

__all__ = [
    "BASE_FRAME",
    "GAP_FACTOR",
    "JOINT_STATE",
    "KIND_ORDER",
    "LANDMARK_NS",
    "LASER_SCAN",
    "LIDAR_FRAME",
    "MAP_FRAME",
    "MARKER_ARRAY",
    "ODOMETRY",
    "ODOM_FRAME",
    "POSE_COV_STAMPED",
    "POSE_STAMPED",
    "ROBOT_BASE_FRAMES",
    "SIDECAR_FORMAT",
    "SIDECAR_SUFFIX",
    "SIDECAR_VERSION",
    "TF_MESSAGE",
    "TF_STATIC_TOPIC",
    "UNIDENTIFIED_NS",
    "WHEEL_JOINTS",
    "BagInfo",
    "BagOptions",
    "BagWriteError",
    "RobotYaml",
    "Sidecar",
    "Storage",
    "TopicSummary",
    "bag_info",
    "dump_sidecar",
    "find_sidecar",
    "lidar_mount_from_tf",
    "load_robot_yaml",
    "load_sidecar",
    "plain",
    "read_bag",
    "recording_sidecar",
    "sidecar_path",
    "write_recording_bag",
]

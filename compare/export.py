"""The result bag: what the estimators did, as a ROS 2 bag for Foxglove or RViz.

:func:`write_result_bag` writes ``/tf`` (``map -> <name>/odom -> <name>/base_footprint`` per
estimator), ``/<name>/path`` (nav_msgs/Path, growing every ``path_period_s``, at most
:data:`MAX_PATH_UPDATES` times, and complete at the end), ``/<name>/landmarks``
(visualization_msgs/MarkerArray: a CYLINDER per mapped landmark plus its 95 % covariance ellipse
as a LINE_STRIP, :func:`twinslam.compare.geometry.ellipse_points`) and, when given,
``/ground_truth/path`` and ``/ground_truth/landmarks``.  The writing is atomic: the bag is
written under a temporary name in the target folder and renamed into place only when complete;
on any error nothing is left behind.

The *recording* writer (a Recording as a bag that ``read_bag`` reads back) lives beside the
reader, in :mod:`twinslam.frontend.sources.bag_writer`; it is re-exported here as
:func:`write_recording_bag`.
"""

from __future__ import annotations

import bisect
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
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
    geometry_msgs__msg__PoseStamped as PoseStamped,
)
from rosbags.typesys.stores.ros2_humble import (
    geometry_msgs__msg__TransformStamped as TransformStamped,
)
from rosbags.typesys.stores.ros2_humble import (
    nav_msgs__msg__Path as PathMsg,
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

from twinslam.compare.geometry import CHI2_95_2DOF, ellipse_points
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.sources.bag_files import (
    BagSink,
    BagWriteError,
    Storage,
    write_bag_atomically,
)
from twinslam.frontend.sources.bag_messages import (
    CYLINDER_HEIGHT_M,
    TF_STATIC_QOS,
    color_msg,
    delete_all,
    header_msg,
    marker_msg,
    pose_msg,
    quaternion_msg,
    transform_msg,
)
from twinslam.frontend.sources.bag_topics import BASE_FRAME, MAP_FRAME, ODOM_FRAME
from twinslam.frontend.sources.bag_writer import write_recording_bag
from twinslam.frontend.types import NS_PER_S, Estimate, FloatArray, TrajectoryPoint, TruthSample

#: The error of both bag writers (one class: the recording writer's, from frontend.sources).
ExportError = BagWriteError

#: Most growing (partial) path messages per path in a result bag.
MAX_PATH_UPDATES = 20

_ROS_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_PALETTE: Sequence[tuple[float, float, float]] = (
    (0.1, 0.7, 0.2),  # green
    (0.15, 0.4, 0.9),  # blue
    (0.9, 0.5, 0.1),  # orange
    (0.6, 0.2, 0.8),  # purple
    (0.1, 0.7, 0.8),  # teal
)
_TRUTH_COLOR = (0.85, 0.1, 0.1)


@dataclass(frozen=True)
class ResultTrack:
    """What one estimator produced, for :func:`write_result_bag`.

    ``trajectory``: map-frame poses ``T_map_base`` with covariances; ``odom_poses``:
    ``(stamp_ns, T_odom_base)`` of the dead reckoning the estimator corrected (then
    ``T_map_odom = T_map_base T_odom_base^-1`` per stamp); ``final``: the last estimate (its
    landmarks and, without ``odom_poses``, its ``map_to_odom``).
    """

    trajectory: list[TrajectoryPoint]
    odom_poses: list[tuple[int, Pose2]] | None = None
    final: Estimate | None = None






def _odom_at(odom: Sequence[tuple[int, Pose2]], stamps: Sequence[int], stamp_ns: int) -> Pose2:
    """The latest odom pose at or before ``stamp_ns`` (the first one before it starts)."""
    k = bisect.bisect_right(stamps, stamp_ns) - 1
    return odom[max(k, 0)][1]


def _paths(bag: BagSink, topic: str, points: Sequence[tuple[int, Pose2]], period_ns: int) -> None:
    """A growing path every ``period_ns`` (at most :data:`MAX_PATH_UPDATES` of them: each is a
    whole path, so their total size grows with the square of the length) and the complete path
    at the last stamp."""
    if not points:
        return
    span = points[-1][0] - points[0][0]
    period = max(period_ns, -(-span // MAX_PATH_UPDATES))
    poses = [PoseStamped(header=header_msg(s, MAP_FRAME), pose=pose_msg(p)) for s, p in points]

    def message(k: int) -> PathMsg:
        return PathMsg(header=header_msg(points[k][0], MAP_FRAME), poses=poses[: k + 1])

    next_ns = points[0][0]
    for k, (stamp, _) in enumerate(points[:-1]):
        if stamp >= next_ns:
            bag.write(topic, stamp, message(k))
            next_ns = stamp + period
    bag.write(topic, points[-1][0], message(len(points) - 1))


def _landmark_array(
    stamp_ns: int,
    ns: str,
    ids: Sequence[int],
    positions: FloatArray,
    diameters: Sequence[float],
    covs: FloatArray | None,
    rgb: tuple[float, float, float],
) -> MarkerArray:
    markers: list[Any] = [delete_all(stamp_ns, MAP_FRAME, ns)]
    for k, lid in enumerate(ids):
        x, y = float(positions[k, 0]), float(positions[k, 1])
        d = diameters[k]
        markers.append(
            marker_msg(
                stamp_ns,
                MAP_FRAME,
                ns,
                int(lid),
                Marker.CYLINDER,
                pose=PoseMsg(
                    position=Point(x=x, y=y, z=0.5 * CYLINDER_HEIGHT_M),
                    orientation=quaternion_msg(0.0),
                ),
                scale=(d, d, CYLINDER_HEIGHT_M),
                color=color_msg(rgb, 0.8),
            )
        )
        if covs is None:
            continue
        try:
            ring = ellipse_points(positions[k], covs[k])
        except ValueError:
            continue  # an unusable covariance draws no ellipse; the cylinder stays
        markers.append(
            marker_msg(
                stamp_ns,
                MAP_FRAME,
                f"{ns}/covariance_95",
                int(lid),
                Marker.LINE_STRIP,
                scale=(0.01, 0.0, 0.0),
                color=color_msg(rgb),
                points=[Point(x=float(px), y=float(py), z=0.0) for px, py in ring],
            )
        )
    return MarkerArray(markers=markers)


def write_result_bag(
    path: Path | str,
    tracks: Mapping[str, ResultTrack],
    *,
    landmarks: TrueLandmarks | None = None,
    truth: Sequence[TruthSample] | None = None,
    storage: Storage = "mcap",
    path_period_s: float = 1.0,
    landmark_diameter_m: float = 0.1,
    overwrite: bool = False,
) -> Path:
    """Write estimators' results as a bag Foxglove opens directly; returns ``path``.

    Per estimator ``name`` (a ROS name: letters, digits, underscores): ``/tf`` with
    ``map -> name/odom`` and ``name/odom -> name/base_footprint`` at every trajectory stamp
    (``T_map_odom = T_map_base T_odom_base^-1`` from ``odom_poses``; without them the final
    estimate's ``map_to_odom``, or the identity, and ``T_odom_base = T_map_odom^-1 T_map_base``);
    ``/name/path``; ``/name/landmarks`` at the final estimate's stamp (cylinders of
    ``landmark_diameter_m``, or the true diameter where the id is a true landmark's, plus 95 %
    covariance ellipses).  ``truth`` adds ``/ground_truth/path`` and ``map ->
    ground_truth/base_footprint`` on ``/tf``; ``landmarks`` adds ``/ground_truth/landmarks``.
    """
    if not (math.isfinite(path_period_s) and path_period_s > 0):
        raise ExportError(f"{path}: path_period_s must be positive, got {path_period_s!r}")
    for name in tracks:
        if not _ROS_NAME.match(name) or name == "ground_truth":
            raise ExportError(
                f"{path}: estimator name {name!r} cannot be a frame prefix (letters, digits and "
                "underscores, starting with a letter; 'ground_truth' is reserved)"
            )
    true_d: dict[int, float] = {}
    if landmarks is not None:
        true_d = {
            int(i): 2.0 * float(r)
            for i, r in zip(landmarks.ids, landmarks.radii_m, strict=True)
            if math.isfinite(r)
        }
    period_ns = round(path_period_s * NS_PER_S)

    def fill(bag: BagSink) -> Mapping[Path, str]:
        frames: list[tuple[int, TransformStamped]] = []
        for k, (name, track) in enumerate(tracks.items()):
            rgb = _PALETTE[k % len(_PALETTE)]
            odom = track.odom_poses
            odom_stamps = [s for s, _ in odom] if odom else []
            fixed = track.final.map_to_odom if track.final is not None else Pose2.identity()
            for point in track.trajectory:
                if odom:
                    t_odom_base = _odom_at(odom, odom_stamps, point.stamp_ns)
                    t_map_odom = point.pose @ t_odom_base.inverse()
                else:
                    t_map_odom = fixed
                    t_odom_base = fixed.inverse() @ point.pose
                s = point.stamp_ns
                odom_frame, base_frame = f"{name}/{ODOM_FRAME}", f"{name}/{BASE_FRAME}"
                frames.append((s, transform_msg(s, MAP_FRAME, odom_frame, t_map_odom)))
                frames.append((s, transform_msg(s, odom_frame, base_frame, t_odom_base)))
            _paths(
                bag, f"/{name}/path", [(p.stamp_ns, p.pose) for p in track.trajectory], period_ns
            )
            final = track.final
            if final is not None:
                ids = [int(i) for i in final.landmark_ids]
                bag.write(
                    f"/{name}/landmarks",
                    final.stamp_ns,
                    _landmark_array(
                        final.stamp_ns,
                        f"{name}/landmarks",
                        ids,
                        np.asarray(final.landmarks, dtype=np.float64).reshape(-1, 2),
                        [true_d.get(i, landmark_diameter_m) for i in ids],
                        np.asarray(final.landmark_covs, dtype=np.float64).reshape(-1, 2, 2),
                        rgb,
                    ),
                )
        if truth:
            for sample in truth:
                frames.append(
                    (
                        sample.stamp_ns,
                        transform_msg(
                            sample.stamp_ns, MAP_FRAME, f"ground_truth/{BASE_FRAME}", sample.pose
                        ),
                    )
                )
            _paths(bag, "/ground_truth/path", [(s.stamp_ns, s.pose) for s in truth], period_ns)
        if landmarks is not None and len(landmarks.ids):
            ids = [int(i) for i in landmarks.ids]
            stamp = max(
                [p.stamp_ns for t in tracks.values() for p in t.trajectory[-1:]]
                + [s.stamp_ns for s in (truth or [])[-1:]]
                + [0]
            )
            bag.write(
                "/ground_truth/landmarks",
                stamp,
                _landmark_array(
                    stamp,
                    "ground_truth/landmarks",
                    ids,
                    np.asarray(landmarks.positions, dtype=np.float64).reshape(-1, 2),
                    [true_d.get(i, landmark_diameter_m) for i in ids],
                    None,
                    _TRUTH_COLOR,
                ),
            )
        frames.sort(key=lambda f: f[0])
        k = 0
        while k < len(frames):  # one TFMessage per stamp, all frames of that stamp
            j = k
            while j < len(frames) and frames[j][0] == frames[k][0]:
                j += 1
            bag.write("/tf", frames[k][0], TFMessage(transforms=[t for _, t in frames[k:j]]))
            k = j
        return {}

    return write_bag_atomically(path, storage, fill, overwrite=overwrite)


__all__ = [
    "CHI2_95_2DOF",
    "MAX_PATH_UPDATES",
    "TF_STATIC_QOS",
    "ExportError",
    "ResultTrack",
    "Storage",
    "ellipse_points",
    "write_recording_bag",
    "write_result_bag",
]

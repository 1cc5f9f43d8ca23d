"""Reading a bag into a Recording: :func:`read_bag`.

The reader opens the bag through rosbags' ``AnyReader`` (ROS 2 MCAP or sqlite3, a bag folder or
a single storage file, and ROS 1 bags), plans which topic serves which role
(:mod:`twinslam.frontend.sources.bag_index`), reads the messages of those topics once, and
decodes each topic into samples (:mod:`twinslam.frontend.sources.bag_decode`).  The topics,
types, frames and time rules are the contract of :mod:`twinslam.frontend.sources.bag_topics`.

Robot description: from ``BagOptions.robot_yaml`` (see
:func:`~twinslam.frontend.sources.bag_robot.load_robot_yaml`), else from the sidecar
``<bag>.twinslam.yaml`` (:mod:`twinslam.frontend.sources.bag_sidecar`), else TurtleBot3 Burger
defaults with a warning; the lidar mount from ``/tf_static`` overrides both.  Joint states need
the wheel geometry: without a robot YAML or sidecar they are refused with a
:class:`SourceError`.

Errors: every problem a user can cause (a missing, truncated or damaged file, no usable topic, a
topic of an unexpected type, no robot description where one is needed) is one
:class:`SourceError` naming the file and the problem.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinslam.frontend.errors import SourceError
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.sources.bag_decode import (
    Report,
    Stream,
    landmark_samples,
    marker_stamp,
    order,
    scan_samples,
    stamp_ns,
    truth_samples,
)
from twinslam.frontend.sources.bag_index import (
    guard,
    open_bag,
    storage_name,
    topic_types,
)
from twinslam.frontend.sources.bag_motion import tf_poses, truth_from_tf
from twinslam.frontend.sources.bag_motion_plan import check_motion, motion_samples
from twinslam.frontend.sources.bag_robot import (
    RobotYaml,
    lidar_mount_from_tf,
    load_robot_yaml,
    same_pose,
    tf_tree,
)
from twinslam.frontend.sources.bag_roles import MOTION_ROLE_NAMES, Plan, plan_roles
from twinslam.frontend.sources.bag_sidecar import Sidecar, find_sidecar, load_sidecar, sidecar_path
from twinslam.frontend.sources.bag_topics import (
    EXPECTED_TYPES,
    KIND_ORDER,
    LIDAR_FRAME,
    MARKER_ARRAY,
    MEASUREMENT_ROLES,
    ROBOT_BASE_FRAMES,
    ROLE_TEXT,
    TF_MESSAGE,
    BagOptions,
)
from twinslam.frontend.types import Recording, Sample, ScanSample, TruthSample

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class _Messages:
    """What one pass over the bag gave: topic types and counts, the plan, raw messages."""

    types: dict[str, str | None]
    counts: dict[str, int]
    plan: Plan
    streams: dict[str, Stream]


def read_bag(path: Path | str, options: BagOptions | None = None) -> Recording:
    """Read a ROS 2 (MCAP, sqlite3; folder or file) or ROS 1 bag into a Recording.

    ``metadata`` carries the sidecar's metadata (world, seed, noise, ...) when there is one, plus
    ``"warnings"`` (list of str: everything unusual that was handled) and ``"bag"`` (path,
    storage, topics used per role, samples per topic).
    """
    options = options or BagOptions()
    p = Path(path)
    report = Report()
    side_file = find_sidecar(p) or sidecar_path(p)
    sidecar = load_sidecar(side_file) if side_file.is_file() else None
    robot_yaml = load_robot_yaml(options.robot_yaml) if options.robot_yaml else None
    if robot_yaml is not None:
        options = _with_joint_names(options, robot_yaml)
    bag = _read_messages(p, options, report)
    if sidecar is not None:
        _check_sidecar(sidecar, bag.counts, report)
    roles, streams = bag.plan.roles, bag.streams

    # robot description and lidar mount -----------------------------------------------------
    robot: RobotDescription | None = None
    if robot_yaml is not None:
        robot = robot_yaml.robot
    elif sidecar is not None:
        robot = sidecar.robot
    if robot is None and bag.plan.motion == "wheels":
        raise SourceError(
            f"{p}: {roles['wheels']} gives wheel angles, but no robot description is known to "
            "turn them into motion: pass a robot YAML (--robot-yaml robot.yaml with wheel_radius "
            f"and track_width) or keep the sidecar {side_file.name} beside the bag"
        )
    if robot is None:
        robot = RobotDescription()
        report.warn(
            "no robot description (no robot YAML, no sidecar): TurtleBot3 Burger defaults; "
            "the wheel geometry is not used by odometry-only motion"
        )
    lidar_frame = LIDAR_FRAME
    scan_items: list[tuple[int, Any]] = []
    if "scan" in roles:
        scan_items = order(streams[roles["scan"]], report)
        frames = {m.header.frame_id.lstrip("/") for _, m in scan_items}
        if len(frames) == 1:
            lidar_frame = frames.pop()
        elif len(frames) > 1:
            report.warn(f"{roles['scan']}: scans in several frames {sorted(frames)}")
    described = robot_yaml is not None or sidecar is not None
    robot = _lidar_mount(robot, lidar_frame, bag, options, described, report)

    # samples ---------------------------------------------------------------------------------
    samples: list[Sample] = []
    if "scan" in roles:
        samples.extend(scan_samples(scan_items, options, roles["scan"], report))
    scans = [s for s in samples if isinstance(s, ScanSample)]
    motion = motion_samples(
        bag.plan, streams, bag.types, options, robot, described, scans, report, p
    )
    roles = {k: v for k, v in roles.items() if k not in MOTION_ROLE_NAMES}
    if motion.role is not None and motion.role != "scan" and motion.topic is not None:
        roles[motion.role] = motion.topic
    check_motion(p, motion, robot, bag.plan, options, report)
    samples.extend(motion.samples)
    if "landmarks" in roles:
        items = order(streams[roles["landmarks"]], report)
        samples.extend(
            landmark_samples(items, lidar_frame, robot.lidar_mount, roles["landmarks"], report)
        )
    truth: list[TruthSample] = []
    if "truth" in roles:
        items = order(streams[roles["truth"]], report)
        if options.truth_frames is not None:
            parent, child = options.truth_frames
            truth = truth_from_tf(tf_poses(items, parent, (child,)))
            if not truth:
                raise SourceError(
                    f"{p}: {roles['truth']} has no transform {parent} -> {child} "
                    "(--truth-frames PARENT,CHILD names the motion-capture frames)"
                )
        else:
            truth = truth_samples(items, bag.types[roles["truth"]] or "")
        samples.extend(truth)
    samples.sort(key=lambda s: (s.stamp_ns, KIND_ORDER[type(s)]))

    if sidecar is not None:
        initial_pose = sidecar.initial_pose
    elif truth:
        initial_pose = truth[0].pose
    else:
        initial_pose = Pose2.identity()
    metadata: dict[str, Any] = dict(sidecar.metadata) if sidecar is not None else {}
    for key, value in motion.metadata.items():
        metadata.setdefault(key, value)
    warnings = [*list(metadata.get("warnings") or []), *report.warnings]
    metadata["warnings"] = warnings
    metadata["bag"] = {
        "path": str(p),
        "storage": storage_name(p),
        "topics": dict(roles),
        "motion": motion.role,
        "samples": {k: v for k, v in report.counts.items() if ":" not in k},
        "scan_beams": {k: v for k, v in report.counts.items() if ":" in k},
        "sidecar": str(sidecar.path) if sidecar is not None else None,
    }
    name = (sidecar.name if sidecar is not None else "") or p.stem
    return Recording(
        name=name,
        robot=robot,
        samples=tuple(samples),
        initial_pose=initial_pose,
        true_landmarks=sidecar.true_landmarks if sidecar is not None else None,
        metadata=metadata,
    )


def _with_joint_names(options: BagOptions, robot_yaml: RobotYaml) -> BagOptions:
    """``options`` with the robot YAML's wheel joint names where the options keep defaults."""
    if robot_yaml.ignored_keys:
        logger.info(
            "%s: keys not used for the robot description: %s",
            options.robot_yaml,
            ", ".join(robot_yaml.ignored_keys),
        )
    defaults = BagOptions()
    if options.left_wheel_joint == defaults.left_wheel_joint and robot_yaml.left_joint:
        options = dataclasses.replace(options, left_wheel_joint=robot_yaml.left_joint)
    if options.right_wheel_joint == defaults.right_wheel_joint and robot_yaml.right_joint:
        options = dataclasses.replace(options, right_wheel_joint=robot_yaml.right_joint)
    return options


def _read_messages(p: Path, options: BagOptions, report: Report) -> _Messages:
    """One pass over the bag: the plan (refusing wrong types, absent explicit topics and bags
    without any measurement topic) and the raw messages of the planned topics."""
    with open_bag(p) as reader:
        with guard(p, "read the bag's index"):
            types = topic_types(reader)
            counts = {name: info.msgcount for name, info in reader.topics.items()}
        plan = plan_roles(types, options)
        if "scan" in plan.ambiguous:
            raise SourceError(
                f"{p}: several LaserScan topics; choose one: {plan.choose_text('scan')}"
            )
        for role, (topic, msgtype) in plan.wrong_types.items():
            raise SourceError(
                f"{p}: topic {topic} has type {msgtype}, expected "
                f"{' or '.join(EXPECTED_TYPES[role])} for {ROLE_TEXT[role]}"
            )
        for role, topic in plan.missing_explicit.items():
            raise SourceError(
                f"{p}: topic {topic} (asked for as {ROLE_TEXT[role]}) is not in the bag "
                f"(topics: {', '.join(sorted(types)) or 'none'})"
            )
        if not MEASUREMENT_ROLES & {*plan.roles, *plan.motion_topics}:
            listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(types.items())) or "none"
            raise SourceError(
                f"{p}: no usable topics: no scans, wheel states, odometry or landmark markers "
                f"under the topic names {options.scan_topic}, {options.joint_topic}, "
                f"{options.odom_topic}, {options.landmark_topic} (topics in the bag: {listing})"
            )
        for note in plan.notes:
            report.warn(note)
        used = {*plan.roles.values(), *plan.motion_topics.values()}
        if plan.wheel_pair is not None:
            used |= set(plan.wheel_pair)
        if options.truth_frames is not None and "truth" in plan.roles:
            used.add(plan.roles["truth"])
        streams = {topic: Stream(topic) for topic in used if topic in types}
        wanted = [c for c in reader.connections if c.topic in streams]
        read: dict[int, int] = {}
        try:
            with guard(p, "read the bag's messages"):
                for conn, record_ns, raw in reader.messages(connections=wanted):
                    msg: Any = reader.deserialize(raw, conn.msgtype)
                    if conn.msgtype == MARKER_ARRAY:
                        stamp = marker_stamp(msg)
                    elif conn.msgtype == TF_MESSAGE or not hasattr(msg, "header"):
                        stamp = record_ns
                    else:
                        stamp = stamp_ns(msg.header.stamp)
                    streams[conn.topic].items.append((stamp, int(record_ns), msg))
                    read[conn.id] = read.get(conn.id, 0) + 1
        except SourceError as exc:
            if not options.allow_partial:
                raise
            report.warn(f"{exc} (--allow-partial: the messages read before it are used)")
        _check_counts(p, wanted, read, options.allow_partial, report)
    return _Messages(types, counts, plan, streams)


def _check_counts(
    p: Path, connections: list[Any], read: Mapping[int, int], allow: bool, report: Report
) -> None:
    """Compare the messages read per topic with the counts of the bag's index or summary: a
    shortfall is an error, or a warning with ``allow_partial``."""
    short: dict[str, tuple[int, int]] = {}
    for conn in connections:
        expected, got = int(conn.msgcount), read.get(conn.id, 0)
        if got < expected:
            had = short.get(conn.topic, (0, 0))
            short[conn.topic] = (had[0] + got, had[1] + expected)
    if not short:
        return
    text = ", ".join(f"{t}: {g} of {e} messages" for t, (g, e) in sorted(short.items()))
    if not allow:
        raise SourceError(
            f"{p}: read fewer messages than the bag's index holds ({text}); the bag is "
            "truncated or damaged (--allow-partial uses what could be read)"
        )
    report.warn(f"{p}: partial bag: read {text} (--allow-partial)")


def _check_sidecar(sidecar: Sidecar, counts: Mapping[str, int], report: Report) -> None:
    """Warn when the sidecar's message counts are not the bag's (it may be another bag's)."""
    stale = {
        t: (n, counts.get(t, 0)) for t, n in sidecar.message_counts.items() if counts.get(t, 0) != n
    }
    if stale:
        report.warn(
            f"{sidecar.path}: message counts differ from the bag's "
            f"({', '.join(f'{t}: {a} vs {b}' for t, (a, b) in sorted(stale.items()))}); "
            "the sidecar may belong to another recording"
        )


def _lidar_mount(
    robot: RobotDescription,
    lidar_frame: str,
    bag: _Messages,
    options: BagOptions,
    described: bool,
    report: Report,
) -> RobotDescription:
    """``robot`` with the lidar mount of the bag's static transforms, where they give one.

    ``described``: the robot came from a robot YAML or a sidecar (not defaults), so a mount
    from ``/tf_static`` that differs from it is worth a warning.
    """
    roles = bag.plan.roles
    if options.lidar_mount is not None:
        return dataclasses.replace(robot, lidar_mount=options.lidar_mount)
    if "tf_static" in roles:
        tree = tf_tree((s, m) for s, _, m in bag.streams[roles["tf_static"]].items)
        found = lidar_mount_from_tf(tree, lidar_frame)
        if found is not None:
            mount, base = found
            if same_pose(mount, robot.lidar_mount):
                mount = robot.lidar_mount  # the same up to the quaternion's round-off: keep
            elif described:
                report.warn(
                    f"lidar mount from {roles['tf_static']} ({base} -> {lidar_frame}) {mount} "
                    f"overrides the robot description's {robot.lidar_mount}"
                )
            return dataclasses.replace(robot, lidar_mount=mount)
        if "scan" in roles:
            report.warn(
                f"{roles['tf_static']}: no transform from {'/'.join(ROBOT_BASE_FRAMES)} to the "
                f"scan frame {lidar_frame}; lidar mount {robot.lidar_mount} kept"
            )
    elif "scan" in roles and not described:
        report.warn(
            f"no {options.tf_static_topic}: lidar mount {robot.lidar_mount} (TurtleBot3 "
            "default) used; measure the lidar's pose on the robot and pass --lidar-mount X,Y,YAW"
        )
    return robot


__all__ = ["read_bag"]

"""Decoding of bag messages into samples, one topic at a time, with what was odd about them.

Each ``*_samples`` function takes one topic's ``(stamp_ns, message)`` pairs, already ordered by
:func:`order`, and returns the samples of the topic contract
(:mod:`twinslam.frontend.sources.bag_topics`); whatever it had to drop, clamp or guess is
counted and worded in a :class:`Report`.  Real bags are messy: scans with varying beam counts
keep their own counts; ``range_max`` can be clamped to the sensor's real limit
(``BagOptions.lidar_range_max_m``); 0, NaN, inf or out-of-interval ranges stay in the scan as
no-returns (consumers drop them) and are counted; malformed scans and markers are dropped and
counted.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twinslam.frontend.errors import SourceError
from twinslam.frontend.se2 import Pose2, log_pose, quaternion_to_yaw
from twinslam.frontend.sources.bag_topics import (
    GAP_FACTOR,
    MARKER_ADD,
    MARKER_CYLINDER,
    MARKER_DELETE,
    MARKER_DELETEALL,
    POSE_STAMPED,
    ROBOT_BASE_FRAMES,
    TRANSFORM_STAMPED,
    UNIDENTIFIED_NS,
    BagOptions,
)
from twinslam.frontend.types import (
    NS_PER_S,
    LandmarkSample,
    ScanSample,
    TruthSample,
    VelocitySample,
    WheelSample,
)

logger = logging.getLogger(__name__)

#: Twists below this magnitude count as "not filled in" when deciding to difference poses.
ZERO_TWIST = 1e-12


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` (or ROS 1 time) in integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def planar_pose(translation: Any, rotation: Any) -> Pose2:
    """The planar projection ``(x, y, yaw)`` of a 3-D translation and quaternion."""
    yaw = quaternion_to_yaw(
        float(rotation.x), float(rotation.y), float(rotation.z), float(rotation.w)
    )
    return Pose2(float(translation.x), float(translation.y), yaw)


@dataclass(slots=True)
class Stream:
    """The raw messages of one topic: (header stamp, record time, message) in record order."""

    topic: str
    items: list[tuple[int, int, Any]] = field(default_factory=list)


@dataclass(slots=True)
class Report:
    """Warnings (logged and kept for ``metadata["warnings"]``) and counts of one read."""

    warnings: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def warn(self, text: str) -> None:
        logger.warning("%s", text)
        self.warnings.append(text)


def order(stream: Stream, report: Report) -> list[tuple[int, Any]]:
    """Stamp-sorted, de-duplicated ``(stamp_ns, message)``; oddities counted in ``report``."""
    items = stream.items
    if not items:
        return []
    if all(s == 0 for s, _, _ in items):
        report.warn(f"{stream.topic}: header stamps are all zero; ordered by record time")
        items = [(t, t, m) for _, t, m in items]
    out_of_order = 0
    running = None
    for s, _, _ in items:
        if running is not None and s < running:
            out_of_order += 1
        running = s if running is None else max(running, s)
    ordered = sorted(items, key=lambda it: it[0])  # stable: record order breaks ties
    kept: list[tuple[int, Any]] = []
    duplicates = 0
    for s, _, m in ordered:
        if kept and kept[-1][0] == s:
            duplicates += 1
            continue
        kept.append((s, m))
    if out_of_order:
        report.warn(f"{stream.topic}: {out_of_order} message(s) out of stamp order, sorted")
    if duplicates:
        report.warn(
            f"{stream.topic}: {duplicates} message(s) repeat an earlier stamp, dropped "
            "(the first message of each stamp is kept)"
        )
    if len(kept) >= 3:
        stamps = np.array([s for s, _ in kept], dtype=np.int64)
        dt = np.diff(stamps)
        median = float(np.median(dt))
        if median > 0:
            gaps = np.flatnonzero(dt > GAP_FACTOR * median)
            if len(gaps):
                k = int(gaps[np.argmax(dt[gaps])])
                report.warn(
                    f"{stream.topic}: {len(gaps)} gap(s) longer than {GAP_FACTOR:g} x the median "
                    f"period {median / 1e6:.1f} ms; longest {dt[k] / NS_PER_S:.3f} s after "
                    f"stamp {stamps[k] / NS_PER_S:.3f} s"
                )
    report.counts[stream.topic] = len(kept)
    return kept


def scan_samples(
    items: list[tuple[int, Any]], options: BagOptions, topic: str, report: Report
) -> list[ScanSample]:
    """LaserScan messages -> scans (ranges as float64); malformed scans dropped, ``range_max``
    clamped to ``options.lidar_range_max_m``, no-return beams and beam counts counted."""
    out: list[ScanSample] = []
    malformed = clamped = beams = no_return = 0
    beam_counts: Counter[int] = Counter()
    limit = options.lidar_range_max_m
    for stamp, msg in items:
        ranges = np.asarray(msg.ranges, dtype=np.float64)
        a0, inc = float(msg.angle_min), float(msg.angle_increment)
        rmin, rmax = float(msg.range_min), float(msg.range_max)
        ok = (
            len(ranges) > 0
            and math.isfinite(a0)
            and math.isfinite(inc)
            and (inc != 0.0 or len(ranges) == 1)
            and math.isfinite(rmin)
            and not math.isnan(rmax)
            and rmax > rmin >= 0.0
        )
        if not ok:
            malformed += 1
            continue
        if limit is not None and rmax > limit:
            rmax = limit
            clamped += 1
        beam_counts[len(ranges)] += 1
        beams += len(ranges)
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(ranges) & (ranges >= rmin) & (ranges <= rmax) & (ranges > 0)
        no_return += int(len(ranges) - np.count_nonzero(valid))
        out.append(ScanSample(stamp, a0, inc, rmin, rmax, ranges))
    if malformed:
        report.warn(
            f"{topic}: {malformed} scan(s) dropped as malformed (no beams, non-finite angles, "
            "zero angle increment or range_max <= range_min)"
        )
    if clamped:
        report.warn(
            f"{topic}: range_max of {clamped} scan(s) clamped to the sensor limit {limit:g} m"
        )
    if len(beam_counts) > 1:
        report.warn(
            f"{topic}: beam count varies between scans ({min(beam_counts)}..{max(beam_counts)}); "
            "each scan keeps its own"
        )
    report.counts[f"{topic}:no_return_beams"] = no_return
    report.counts[f"{topic}:beams"] = beams
    return out


def wheel_samples(
    items: list[tuple[int, Any]], options: BagOptions, topic: str, report: Report
) -> list[WheelSample]:
    """JointState messages -> cumulative wheel angles of the two wheel joints: positions where
    messages give them, else velocities integrated by the trapezoid rule from 0 rad."""
    left_name, right_name = options.left_wheel_joint, options.right_wheel_joint
    positions: list[tuple[int, float, float]] = []
    velocities: list[tuple[int, float, float]] = []
    names_seen: set[str] = set()
    unnamed = 0
    for stamp, msg in items:
        names = list(msg.name)
        names_seen.update(names)
        if left_name not in names or right_name not in names:
            unnamed += 1
            continue
        il, ir = names.index(left_name), names.index(right_name)
        pos, vel = np.asarray(msg.position), np.asarray(msg.velocity)
        if len(pos) == len(names) and np.isfinite(pos[[il, ir]]).all():
            positions.append((stamp, float(pos[il]), float(pos[ir])))
        elif len(vel) == len(names) and np.isfinite(vel[[il, ir]]).all():
            velocities.append((stamp, float(vel[il]), float(vel[ir])))
        else:
            unnamed += 1
    if not positions and not velocities:
        found = ", ".join(sorted(names_seen)) or "none"
        raise SourceError(
            f"{topic}: no message gives positions or velocities of the joints "
            f"'{left_name}' and '{right_name}' (joints found: {found})"
        )
    if unnamed:
        report.warn(
            f"{topic}: {unnamed} message(s) without finite values for '{left_name}' and "
            f"'{right_name}', dropped"
        )
    if positions:
        if velocities:
            report.warn(
                f"{topic}: {len(velocities)} message(s) with velocities only, dropped "
                "(the others give wheel positions)"
            )
        return [WheelSample(s, left, right) for s, left, right in positions]
    report.warn(
        f"{topic}: no wheel positions; wheel angles integrated from joint velocities "
        "(trapezoid rule, starting at 0 rad)"
    )
    out: list[WheelSample] = []
    left = right = 0.0
    prev: tuple[int, float, float] | None = None
    for s, wl, wr in velocities:
        if prev is not None:
            dt = (s - prev[0]) / NS_PER_S
            left += 0.5 * (prev[1] + wl) * dt
            right += 0.5 * (prev[2] + wr) * dt
        out.append(WheelSample(s, left, right))
        prev = (s, wl, wr)
    return out


def velocity_samples(
    items: list[tuple[int, Any]], topic: str, report: Report
) -> list[VelocitySample]:
    """Odometry messages -> velocities: the twist ``(linear.x, angular.z)`` in the child frame;
    when every twist is zero but the pose moves, ``log(T_k^-1 T_k+1) / dt`` of the poses."""
    twists = [(s, float(m.twist.twist.linear.x), float(m.twist.twist.angular.z)) for s, m in items]
    lateral = max((abs(float(m.twist.twist.linear.y)) for _, m in items), default=0.0)
    filled = any(abs(v) > ZERO_TWIST or abs(w) > ZERO_TWIST for _, v, w in twists)
    poses = [(s, planar_pose(m.pose.pose.position, m.pose.pose.orientation)) for s, m in items]
    moved = any(p.distance_to(poses[0][1]) > 0 or p.theta != poses[0][1].theta for _, p in poses)
    if filled or not moved:
        if lateral > 1e-3:
            report.warn(
                f"{topic}: twists have a sideways velocity up to {lateral:.3g} m/s, ignored "
                "(a differential drive moves along its x axis)"
            )
        return [VelocitySample(s, v, w) for s, v, w in twists]
    report.warn(f"{topic}: twists are all zero; velocities from differenced poses")
    out: list[VelocitySample] = []
    for (s0, p0), (s1, p1) in itertools.pairwise(poses):
        dt = (s1 - s0) / NS_PER_S
        xi = log_pose(p0.between(p1))
        out.append(VelocitySample(s0, xi.vx / dt, xi.omega / dt))
    out.append(VelocitySample(poses[-1][0], 0.0, 0.0))
    return out


def truth_samples(items: list[tuple[int, Any]], msgtype: str) -> list[TruthSample]:
    """Odometry, PoseStamped, PoseWithCovarianceStamped or TransformStamped messages -> planar
    truth poses."""
    out: list[TruthSample] = []
    for s, m in items:
        if msgtype == TRANSFORM_STAMPED:
            out.append(TruthSample(s, planar_pose(m.transform.translation, m.transform.rotation)))
            continue
        pose = m.pose if msgtype == POSE_STAMPED else m.pose.pose
        out.append(TruthSample(s, planar_pose(pose.position, pose.orientation)))
    return out


def marker_stamp(msg: Any) -> int:
    """A MarkerArray's stamp: its first non-DELETEALL marker's header stamp."""
    stamps = [stamp_ns(m.header.stamp) for m in msg.markers if m.action != MARKER_DELETEALL]
    if not stamps:
        stamps = [stamp_ns(m.header.stamp) for m in msg.markers]
    return stamps[0] if stamps else 0


def landmark_samples(
    items: list[tuple[int, Any]],
    lidar_frame: str,
    lidar_mount: Pose2,
    topic: str,
    report: Report,
) -> list[LandmarkSample]:
    """MarkerArray messages -> range-bearing observations in the base frame: every ADD
    CYLINDER in a robot base frame or in ``lidar_frame`` (moved to the base by
    ``lidar_mount``), ``r = hypot(x, y)``, ``b = atan2(y, x)``; ids are the marker ids unless a
    marker of the array is in the ``unidentified`` namespace."""
    out: list[LandmarkSample] = []
    ignored_types = foreign_frames = 0
    frames: set[str] = set()
    for stamp, msg in items:
        ids: list[int] = []
        xy: list[tuple[float, float]] = []
        anonymous = any(m.ns == UNIDENTIFIED_NS for m in msg.markers)
        for marker in msg.markers:
            if marker.action in (MARKER_DELETE, MARKER_DELETEALL):
                continue
            if marker.type != MARKER_CYLINDER or marker.action != MARKER_ADD:
                ignored_types += 1
                continue
            frame = marker.header.frame_id.lstrip("/")
            p = (float(marker.pose.position.x), float(marker.pose.position.y))
            if frame == lidar_frame and frame not in ROBOT_BASE_FRAMES:
                q = lidar_mount.apply(np.array(p))
                p = (float(q[0]), float(q[1]))
            elif frame not in (*ROBOT_BASE_FRAMES, ""):
                foreign_frames += 1
                frames.add(frame)
                continue
            ids.append(int(marker.id))
            xy.append(p)
        pts = np.array(xy, dtype=np.float64).reshape(-1, 2)
        out.append(
            LandmarkSample(
                stamp,
                None if anonymous else np.array(ids, dtype=np.int64),
                np.hypot(pts[:, 0], pts[:, 1]),
                np.arctan2(pts[:, 1], pts[:, 0]),
            )
        )
    if ignored_types:
        report.warn(f"{topic}: {ignored_types} marker(s) that are not ADD CYLINDERs, ignored")
    if foreign_frames:
        report.warn(
            f"{topic}: {foreign_frames} cylinder(s) in frames that are not robot frames "
            f"({', '.join(sorted(frames))}), ignored"
        )
    return out

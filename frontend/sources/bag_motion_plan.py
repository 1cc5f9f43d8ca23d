"""The motion source of a bag: decode the plan's first usable motion role, check it moves.

:func:`motion_samples` tries the roles of :attr:`Plan.motion_order` in turn (one, when
``BagOptions.motion`` names it): joint states, a wheel-speed pair (needs a robot description
for the wheel radius; without one it is skipped, saying so, and ``twinslam calibrate`` fits
one), odometry, ``/tf`` ``odom -> base`` (skipped when the topic has no such transforms),
scan-matching odometry of the scans (:mod:`twinslam.frontend.scan_matching`), a commanded
twist (with a warning and :data:`~twinslam.frontend.sources.bag_motion.COMMANDED_NOISE`).

:func:`check_motion`: no motion source, or one that moves the robot less than
:data:`STATIONARY_M` and turns it less than :data:`STATIONARY_RAD` over the whole recording
(less than a lidar's range resolution and a beam's angle), is an error naming the fix, unless
``BagOptions.allow_stationary`` says the robot stood still on purpose.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twinslam.frontend.config import to_dict
from twinslam.frontend.errors import SourceError
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.scan_matching import ScanOdometry
from twinslam.frontend.se2 import Pose2, log_pose
from twinslam.frontend.sources.bag_decode import (
    Report,
    Stream,
    order,
    velocity_samples,
    wheel_samples,
)
from twinslam.frontend.sources.bag_motion import (
    COMMANDED_NOISE,
    tf_poses,
    travelled,
    twist_samples,
    velocities_from_poses,
    wheel_pair_samples,
)
from twinslam.frontend.sources.bag_roles import FLAGS, Plan
from twinslam.frontend.sources.bag_topics import ROBOT_BASE_FRAMES, BagOptions
from twinslam.frontend.types import NS_PER_S, FloatArray, ScanSample, VelocitySample, WheelSample

#: A robot that moves less than this over a whole recording [m] ...
STATIONARY_M = 0.01
#: ... and turns less than this [rad] did not move (a lidar's range resolution, a beam's angle).
STATIONARY_RAD = math.radians(1.0)


@dataclass(frozen=True, slots=True)
class Motion:
    """The motion source used: its role, topic, samples and the metadata it brings."""

    role: str | None
    topic: str | None
    samples: list[WheelSample] | list[VelocitySample]
    metadata: dict[str, Any] = field(default_factory=dict)


def motion_samples(
    plan: Plan,
    streams: Mapping[str, Stream],
    types: Mapping[str, str | None],
    options: BagOptions,
    robot: RobotDescription,
    described: bool,
    scans: Sequence[ScanSample],
    report: Report,
    path: Path,
) -> Motion:
    """The first usable motion source of ``plan`` (module docstring)."""
    explicit = options.motion != "auto"
    for role in plan.motion_order:
        topic = plan.motion_topics.get(role)
        if role == "wheels":
            assert topic is not None
            items = order(streams[topic], report)
            return Motion(role, topic, wheel_samples(items, options, topic, report))
        if role == "wheel_pair":
            pair = plan.wheel_pair
            assert pair is not None
            if not described:
                why = (
                    f"wheel speeds on {pair[0]}, {pair[1]} need the wheel radius and track: "
                    "pass --robot-yaml (twinslam calibrate --bag ... writes one)"
                )
                if explicit:
                    raise SourceError(f"{path}: {why}")
                report.warn(f"{why}; not used")
                continue
            left = order(streams[pair[0]], report)
            right = order(streams[pair[1]], report)
            return Motion(role, topic, wheel_pair_samples(left, right, options, robot))
        if role == "odometry":
            assert topic is not None
            items = order(streams[topic], report)
            return Motion(role, topic, velocity_samples(items, topic, report))
        if role == "tf":
            assert topic is not None
            parent, child = options.odom_frames
            poses = tf_poses(order(streams[topic], report), parent, (child, *ROBOT_BASE_FRAMES))
            if not poses:
                why = f"{topic} has no transform {parent} -> {child}"
                if explicit:
                    raise SourceError(f"{path}: {why} (for --motion tf)")
                report.warn(f"{why}: not used as motion")
                continue
            return Motion(role, topic, velocities_from_poses(poses))
        if role == "twist":
            assert topic is not None
            items = order(streams[topic], report)
            report.warn(
                f"motion from the commanded velocity on {topic}: commanded, not measured "
                "motion (the drive's own error is not in it); its noise model is inflated"
            )
            return Motion(
                role,
                topic,
                twist_samples(items, types[topic] or ""),
                {"velocity_noise": to_dict(COMMANDED_NOISE)},
            )
        if role == "scan":
            scan_topic = plan.roles.get("scan")
            samples = _scan_samples(scans, robot.lidar_mount, options, report, scan_topic)
            return Motion(role, scan_topic, samples)
    return Motion(None, None, [])


def _scan_samples(
    scans: Sequence[ScanSample],
    mount: Pose2,
    options: BagOptions,
    report: Report,
    topic: str | None,
) -> list[VelocitySample]:
    """Scan-matching odometry as base-frame velocities with measured covariances.

    The lidar increment ``D_L`` becomes the base increment ``D_B = M D_L M^-1`` (``M`` the
    lidar mount); its covariance is carried through the numerical Jacobian of that map.
    """
    odometry = ScanOdometry(options.scan_matching)
    out: list[VelocitySample] = []
    previous: ScanSample | None = None
    inv = mount.inverse()
    for scan in scans:
        step = odometry.step(scan)
        if step is not None and previous is not None:
            dl, cov_l, _ = step
            dt = (scan.stamp_ns - previous.stamp_ns) / NS_PER_S
            if dt > 0:
                db = mount @ dl @ inv
                jac = _conjugation_jacobian(dl, mount)
                cov = jac @ cov_l @ jac.T
                xi = log_pose(db)
                out.append(VelocitySample(previous.stamp_ns, xi.vx / dt, xi.omega / dt, cov / dt))
        previous = scan
    if previous is not None:
        out.append(VelocitySample(previous.stamp_ns, 0.0, 0.0))
    failed = sum(odometry.failures.values())
    if failed:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(odometry.failures.items()))
        report.warn(
            f"{topic}: scan matching failed on {failed} of {len(scans)} scans ({reasons}); "
            "those increments keep the previous one with an inflated covariance"
        )
    return out


def _conjugation_jacobian(dl: Pose2, mount: Pose2) -> FloatArray:
    """d[x, y, theta](M D M^-1) / d[x, y, theta](D), by central differences."""
    inv = mount.inverse()
    jac = np.zeros((3, 3))
    h = 1e-6
    base = np.array([dl.x, dl.y, dl.theta])
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        plus = mount @ Pose2(*(base + e)) @ inv
        minus = mount @ Pose2(*(base - e)) @ inv
        jac[:, k] = (plus.as_array() - minus.as_array()) / (2 * h)
    return jac


def check_motion(
    path: Path,
    motion: Motion,
    robot: RobotDescription,
    plan: Plan,
    options: BagOptions,
    report: Report,
) -> None:
    """Refuse a recording without motion or with a robot that never moves (module docstring)."""
    if options.allow_stationary:
        if not motion.samples:
            report.warn("no motion source: the robot is taken to stand still (--allow-stationary)")
        return
    if not motion.samples:
        hints = [plan.choose_text(r) for r in plan.ambiguous if r in FLAGS and r != "truth"]
        fix = (
            f"choose one: {'; '.join(hints)}"
            if hints
            else "map a topic with --odom-topic, --wheel-topics LEFT,RIGHT, --twist-topic or "
            "--joint-topic, or record the scans for --motion scan"
        )
        raise SourceError(
            f"{path}: no motion source (no joint states, wheel speeds, odometry, /tf odom -> "
            f"base, twist or scans); {fix}; --allow-stationary if the robot stood still"
        )
    distance, rotation = travelled(motion.samples, robot)
    if distance < STATIONARY_M and rotation < STATIONARY_RAD:
        raise SourceError(
            f"{path}: the motion source {motion.topic} moves the robot {distance:.4f} m and "
            f"turns it {math.degrees(rotation):.2f} deg over the whole recording: it did not "
            "move; choose another with --motion (scan matching: --motion scan), check the "
            "wheel units and signs, or pass --allow-stationary if it stood still"
        )


__all__ = ["STATIONARY_M", "STATIONARY_RAD", "Motion", "check_motion", "motion_samples"]

"""The data of a wheel calibration from a bag: scan-matched intervals and the wheels' raw
increments over them (:func:`calibration_intervals`), fitted by
:func:`twinslam.frontend.wheel_calibration.fit_wheels`.

The scans are read as for ``--motion scan`` (scan-matching odometry of the base, with the
match's covariance); the two wheel-speed topics (``BagOptions.wheel_topics`` or the pair found
by type) are integrated in their own unit and sign (rad/s and signs ``1, 1`` taken as given),
and their cumulative values interpolated at the scan stamps.  Intervals whose scan match failed
(its standard deviation is that of ``scan_matching.failed_std``) are left out.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinslam.frontend.errors import SourceError
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.sources.bag_index import guard, open_bag, topic_types
from twinslam.frontend.sources.bag_motion import wheel_pair_samples
from twinslam.frontend.sources.bag_reader import read_bag
from twinslam.frontend.sources.bag_roles import plan_roles
from twinslam.frontend.sources.bag_topics import BagOptions
from twinslam.frontend.types import NS_PER_S, FloatArray, VelocitySample


@dataclass(frozen=True, slots=True)
class Intervals:
    """Per scan interval: raw wheel increments, scan-matched distance and rotation with their
    standard deviations; the wheel topics used."""

    u_left: FloatArray
    u_right: FloatArray
    distance_m: FloatArray
    rotation_rad: FloatArray
    distance_std_m: FloatArray
    rotation_std_rad: FloatArray
    topics: tuple[str, str]


def calibration_intervals(path: Path | str, options: BagOptions) -> Intervals:
    """The intervals of the bag at ``path`` (module docstring)."""
    p = Path(path)
    with open_bag(p) as reader:
        with guard(p, "read the bag's index"):
            plan = plan_roles(topic_types(reader), options)
        pair = plan.wheel_pair
        if pair is None:
            raise SourceError(
                f"{p}: no pair of wheel-speed topics (std_msgs Float64/Float32) to calibrate: "
                "name them with --wheel-topics LEFT,RIGHT"
            )
        items: dict[str, list[tuple[int, Any]]] = {pair[0]: [], pair[1]: []}
        conns = [c for c in reader.connections if c.topic in items]
        with guard(p, "read the wheel speeds"):
            for conn, record_ns, raw in reader.messages(connections=conns):
                items[conn.topic].append((int(record_ns), reader.deserialize(raw, conn.msgtype)))
    raw_options = BagOptions(wheel_units="rad/s", wheel_signs=(1, 1))
    wheels = wheel_pair_samples(items[pair[0]], items[pair[1]], raw_options, RobotDescription())
    scan_options = dataclasses.replace(options, motion="scan", wheel_topics=pair)
    recording = read_bag(p, scan_options)
    velocities = recording.of_type(VelocitySample)
    if len(velocities) < 2 or not wheels:
        raise SourceError(f"{p}: too few scans or wheel messages to calibrate the wheels")
    t_w = np.array([w.stamp_ns for w in wheels], dtype=np.float64)
    left = np.array([w.left_rad for w in wheels])
    right = np.array([w.right_rad for w in wheels])
    t_s = np.array([v.stamp_ns for v in velocities], dtype=np.float64)
    cum_l, cum_r = np.interp(t_s, t_w, left), np.interp(t_s, t_w, right)
    failed = options.scan_matching.failed_std
    rows: list[tuple[float, ...]] = []
    for k in range(len(velocities) - 1):
        v = velocities[k]
        dt = (velocities[k + 1].stamp_ns - v.stamp_ns) / NS_PER_S
        if v.cov_per_s is None or dt <= 0:
            continue
        std_s = math.sqrt(v.cov_per_s[0, 0] * dt)
        std_a = math.sqrt(v.cov_per_s[2, 2] * dt)
        if std_a >= 0.5 * failed[2]:
            continue  # a failed match
        rows.append(
            (
                cum_l[k + 1] - cum_l[k],
                cum_r[k + 1] - cum_r[k],
                v.v_m_s * dt,
                v.w_rad_s * dt,
                std_s,
                std_a,
            )
        )
    data = np.array(rows, dtype=np.float64).reshape(-1, 6)
    ul, ur, dist, rot, dist_std, rot_std = (data[:, i] for i in range(6))
    return Intervals(ul, ur, dist, rot, dist_std, rot_std, pair)


__all__ = ["Intervals", "calibration_intervals"]

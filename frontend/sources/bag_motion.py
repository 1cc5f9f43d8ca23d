"""Motion and truth from the topics other than joint states and odometry.

Each function takes one topic's ``(stamp_ns, message)`` pairs, ordered by
:func:`~twinslam.frontend.sources.bag_decode.order`, and returns samples of the topic contract:

- :func:`wheel_pair_samples`: two scalar wheel-speed topics (``std_msgs/Float64`` or
  ``Float32``) -> cumulative wheel angles.  Each speed, times its sign and the unit's factor to
  [rad/s] (``BagOptions.wheel_units``: ``rad/s``, ``rev/s`` = 2 pi rad/s, or ``m/s`` divided by
  the wheel radius), is held until the wheel's next message; both are integrated on the union of
  their stamps (zero-order hold, the way a motor driver reports the speed it keeps).
- :func:`twist_samples`: ``geometry_msgs/Twist`` (record times) or ``TwistStamped`` (header
  stamps) -> body velocities ``(linear.x, angular.z)``.  A commanded velocity is what the robot
  was told, not what it did; the reader says so and gives it :data:`COMMANDED_NOISE`.
- :func:`tf_poses`: the planar poses ``T_parent_child`` of one frame pair on a ``/tf`` topic
  (motion from ``odom -> base_link``, truth from a motion-capture pair such as
  ``world -> jackal``);  :func:`velocities_from_poses` differences them,
  ``v, w = log(T_k^-1 T_k+1) / dt``.
- :func:`travelled`: how far a motion source moves the robot over the whole recording, for the
  check that it moves at all.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from twinslam.frontend.noise import VelocityNoise
from twinslam.frontend.odometry import VelocityOdometry
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, log_pose
from twinslam.frontend.sources.bag_decode import planar_pose, stamp_ns
from twinslam.frontend.sources.bag_topics import TWIST_STAMPED, BagOptions
from twinslam.frontend.types import NS_PER_S, TruthSample, VelocitySample, WheelSample

#: The noise of a commanded velocity as a model of the executed one: a drive reaches a command
#: late and only roughly (acceleration limits, slip, the controller's error), so the errors are
#: several times those of a measured twist (Thrun, Burgard & Fox, *Probabilistic Robotics*,
#: 2005, table 5.3: ``sigma_v = a1 |v| + a2 |w| + floor``, ``sigma_w = a3 |v| + a4 |w| +
#: floor``).
COMMANDED_NOISE = VelocityNoise(
    a1=0.3, a2=0.05, a3=0.2, a4=0.3, v_floor_m_s=0.02, w_floor_rad_s=0.05, lateral_std_m_s=0.02
)


def wheel_pair_samples(
    left: Sequence[tuple[int, Any]],
    right: Sequence[tuple[int, Any]],
    options: BagOptions,
    robot: RobotDescription,
) -> list[WheelSample]:
    """Cumulative wheel angles [rad] from two wheel-speed topics (module docstring)."""
    factor = options.wheel_rad_per_unit(robot.wheel_radius_m)
    sl, sr = (float(s) * factor for s in options.wheel_signs)
    events = sorted(
        [(t, 0, float(m.data) * sl) for t, m in left]
        + [(t, 1, float(m.data) * sr) for t, m in right]
    )
    if not events:
        return []
    rate = [0.0, 0.0]
    angle = [0.0, 0.0]
    out: list[WheelSample] = []
    prev_t = events[0][0]
    for t, side, value in events:
        dt = (t - prev_t) / NS_PER_S
        angle[0] += rate[0] * dt
        angle[1] += rate[1] * dt
        prev_t = t
        rate[side] = value if np.isfinite(value) else 0.0
        if out and out[-1].stamp_ns == t:
            out[-1] = WheelSample(t, angle[0], angle[1])
        else:
            out.append(WheelSample(t, angle[0], angle[1]))
    return out


def twist_samples(items: Sequence[tuple[int, Any]], msgtype: str) -> list[VelocitySample]:
    """Twist or TwistStamped messages -> body velocities ``(linear.x, angular.z)``."""
    out: list[VelocitySample] = []
    for s, m in items:
        t = m.twist if msgtype == TWIST_STAMPED else m
        out.append(VelocitySample(s, float(t.linear.x), float(t.angular.z)))
    return out


def tf_poses(
    items: Sequence[tuple[int, Any]], parent: str, children: Sequence[str]
) -> list[tuple[int, Pose2]]:
    """``(stamp_ns, T_parent_child)`` of every transform on a TF topic from ``parent`` to one
    of ``children`` (the first child that occurs), ordered by header stamp, repeats dropped."""
    found: dict[str, list[tuple[int, Pose2]]] = {}
    for _, msg in items:
        for t in msg.transforms:
            if t.header.frame_id.lstrip("/") != parent:
                continue
            child = t.child_frame_id.lstrip("/")
            if child in children:
                pose = planar_pose(t.transform.translation, t.transform.rotation)
                found.setdefault(child, []).append((stamp_ns(t.header.stamp), pose))
    for child in children:
        if child in found:
            poses = sorted(found[child], key=lambda sp: sp[0])
            return [sp for k, sp in enumerate(poses) if k == 0 or sp[0] != poses[k - 1][0]]
    return []


def truth_from_tf(poses: Sequence[tuple[int, Pose2]]) -> list[TruthSample]:
    return [TruthSample(s, p) for s, p in poses]


def velocities_from_poses(poses: Sequence[tuple[int, Pose2]]) -> list[VelocitySample]:
    """``v, w = log(T_k^-1 T_k+1) / dt`` held from each stamp to the next (last: zero)."""
    out: list[VelocitySample] = []
    for (s0, p0), (s1, p1) in itertools.pairwise(poses):
        dt = (s1 - s0) / NS_PER_S
        xi = log_pose(p0.between(p1))
        out.append(VelocitySample(s0, xi.vx / dt, xi.omega / dt))
    if poses:
        out.append(VelocitySample(poses[-1][0], 0.0, 0.0))
    return out


def travelled(
    samples: Sequence[WheelSample] | Sequence[VelocitySample], robot: RobotDescription
) -> tuple[float, float]:
    """Path length [m] and total rotation [rad] of dead reckoning on ``samples``."""
    distance = rotation = 0.0
    if samples and isinstance(samples[0], WheelSample):
        r, b = robot.wheel_radius_m, robot.track_width_m
        for a, c in itertools.pairwise(samples):
            assert isinstance(a, WheelSample)
            assert isinstance(c, WheelSample)
            dl, dr = c.left_rad - a.left_rad, c.right_rad - a.right_rad
            distance += abs(r * (dl + dr) / 2.0)
            rotation += abs(r * (dr - dl) / b)
        return distance, rotation
    odometry = VelocityOdometry(VelocityNoise())
    for v in samples:
        assert isinstance(v, VelocitySample)
        step = odometry.step(v)
        if step is not None:
            distance += float(np.hypot(step.delta.x, step.delta.y))
            rotation += abs(step.delta.theta)
    return distance, rotation


__all__ = [
    "COMMANDED_NOISE",
    "tf_poses",
    "travelled",
    "truth_from_tf",
    "twist_samples",
    "velocities_from_poses",
    "wheel_pair_samples",
]

"""The robot description of a bag: a robot YAML file and the lidar mount on ``/tf_static``.

:func:`load_robot_yaml` reads a ROS 2 parameter file in the style of a TurtleBot3
``diff_params.yaml`` or a diff_drive_controller configuration (wheel radius, track width,
encoder resolution, collision radius, wheel joint names);  :func:`lidar_mount_from_tf` finds
``T_base_lidar`` in a bag's static transforms, whichever way its tree hangs.  Joint states need
the wheel geometry: a bag with them is read only with a robot YAML or the sidecar the writer
puts beside it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinslam.frontend.config import build, load_yaml
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.sources.bag_decode import planar_pose
from twinslam.frontend.sources.bag_topics import ROBOT_BASE_FRAMES

# --------------------------------------------------------------------------------------------
# robot description from a ROS 2 parameter file
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RobotYaml:
    """What a robot YAML gave: the description, wheel joint names if named, ignored keys."""

    robot: RobotDescription
    left_joint: str | None
    right_joint: str | None
    ignored_keys: tuple[str, ...]


def _flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


_ROBOT_KEYS: Mapping[str, tuple[str, ...]] = {
    "wheel_radius_m": ("wheel_radius_m", "wheel_radius", "wheels.radius"),
    "track_width_m": ("track_width_m", "track_width", "wheel_separation", "wheels.separation"),
    "ticks_per_rev": ("ticks_per_rev", "encoder_ticks_per_rev"),
    "collision_radius_m": ("collision_radius_m", "collision_radius", "robot_radius"),
    "lidar_mount": ("lidar_mount",),
}
_KNOWN_UNUSED = (
    "motor_cmd_max",
    "motor_cmd_per_rad_sec",
    "wheel_separation_multiplier",
    "wheel_radius_multiplier",
    "left_wheel_radius_multiplier",
    "right_wheel_radius_multiplier",
)


def load_robot_yaml(path: Path | str) -> RobotYaml:
    """A robot description from a YAML file in the style of a TurtleBot3 ``diff_params.yaml``.

    Accepted layouts: a flat mapping, or ROS 2 parameter files ``{node: {ros__parameters: ...}}``
    (all nodes' parameters are merged, nested mappings flattened to ``a.b``).  Keys (first found
    wins): ``wheel_radius`` | ``wheels.radius`` [m]; ``track_width`` | ``wheel_separation`` |
    ``wheels.separation`` [m]; ``encoder_ticks_per_rad`` (ticks per revolution =
    ``round(2 pi x)``) | ``ticks_per_rev``; ``collision_radius`` | ``robot_radius`` [m];
    ``lidar_mount: [x, y, theta]``; ``left_wheel_names`` / ``right_wheel_names`` (as
    diff_drive_controller names them) select the joints.  ``wheel_separation_multiplier`` and
    ``wheel_radius_multiplier`` scale the geometry as diff_drive_controller does.  Other keys are
    ignored and listed in :attr:`RobotYaml.ignored_keys`.
    """
    p = Path(path)
    data = load_yaml(p)
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{p}: expected a mapping of robot parameters")
    params: dict[str, Any] = {}
    nodes = [v for v in data.values() if isinstance(v, dict) and "ros__parameters" in v]
    if nodes:
        for node in nodes:
            section = node["ros__parameters"]
            if not isinstance(section, dict):
                raise ConfigError(f"{p}: 'ros__parameters' must be a mapping")
            for k, v in _flatten(section).items():
                params.setdefault(k, v)
    else:
        params = _flatten(data)

    used: set[str] = set()

    def pick(aliases: Iterable[str]) -> Any:
        for alias in aliases:
            if alias in params:
                used.add(alias)
                return params[alias]
        return None

    values: dict[str, Any] = {}
    for fname, aliases in _ROBOT_KEYS.items():
        v = pick(aliases)
        if v is not None:
            values[fname] = v
    ticks_per_rad = pick(("encoder_ticks_per_rad",))
    if "ticks_per_rev" not in values and ticks_per_rad is not None:
        if isinstance(ticks_per_rad, bool) or not isinstance(ticks_per_rad, (int, float)):
            raise ConfigError(f"{p}: encoder_ticks_per_rad: expected a number")
        values["ticks_per_rev"] = round(2.0 * math.pi * float(ticks_per_rad))
    missing = [n for n in ("wheel_radius_m", "track_width_m") if n not in values]
    if missing:
        names = {
            "wheel_radius_m": "wheel_radius",
            "track_width_m": "track_width (or wheel_separation)",
        }
        raise ConfigError(
            f"{p}: the robot description needs {' and '.join(names[m] for m in missing)}"
        )
    for multiplier, target in (
        ("wheel_separation_multiplier", "track_width_m"),
        ("wheel_radius_multiplier", "wheel_radius_m"),
    ):
        factor = params.get(multiplier)
        if factor is not None:
            used.add(multiplier)
            if isinstance(factor, bool) or not isinstance(factor, (int, float)):
                raise ConfigError(f"{p}: {multiplier}: expected a number, got {factor!r}")
            base = values[target]
            if isinstance(base, bool) or not isinstance(base, (int, float)):
                raise ConfigError(f"{p}: {target}: expected a number, got {base!r}")
            values[target] = float(base) * float(factor)
    robot = build(RobotDescription, values, str(p))

    def joint(key: str) -> str | None:
        v = params.get(key)
        if v is None:
            return None
        used.add(key)
        if isinstance(v, list) and v and isinstance(v[0], str):
            return v[0]
        if isinstance(v, str):
            return v
        raise ConfigError(f"{p}: {key}: expected a joint name or a list of names, got {v!r}")

    left = joint("left_wheel_names") or joint("left_wheel_joint")
    right = joint("right_wheel_names") or joint("right_wheel_joint")
    ignored = tuple(sorted(k for k in params if k not in used and k not in _KNOWN_UNUSED))
    return RobotYaml(robot, left, right, ignored)



# --------------------------------------------------------------------------------------------
# lidar mount from static transforms
# --------------------------------------------------------------------------------------------


def tf_tree(items: Iterable[tuple[int, Any]]) -> dict[str, tuple[str, Pose2]]:
    """child -> (parent, planar T_parent_child) from static transforms."""
    tree: dict[str, tuple[str, Pose2]] = {}
    for _, msg in items:
        for t in msg.transforms:
            child = t.child_frame_id.lstrip("/")
            parent = t.header.frame_id.lstrip("/")
            tree[child] = (parent, planar_pose(t.transform.translation, t.transform.rotation))
    return tree


def _to_root(tree: Mapping[str, tuple[str, Pose2]], frame: str) -> tuple[str, Pose2]:
    pose = Pose2.identity()
    seen = {frame}
    while frame in tree:
        parent, t = tree[frame]
        pose = t @ pose
        frame = parent
        if frame in seen:  # a cycle: stop
            break
        seen.add(frame)
    return frame, pose


def same_pose(a: Pose2, b: Pose2, tol: float = 1e-9) -> bool:
    return (
        abs(a.x - b.x) <= tol
        and abs(a.y - b.y) <= tol
        and abs(wrap_angle(a.theta - b.theta)) <= tol
    )


def lidar_mount_from_tf(
    tree: Mapping[str, tuple[str, Pose2]], lidar_frame: str
) -> tuple[Pose2, str] | None:
    """``T_base_lidar`` (and the base frame used) from a static tf tree, or ``None``.

    Both frames are walked to the tree's root and ``T_base_lidar = T_root_base^-1 T_root_lidar``,
    so the tree may hang either way (``base_link -> base_footprint`` as well as the reverse).
    """
    root_l, t_root_lidar = _to_root(tree, lidar_frame)
    for base in ROBOT_BASE_FRAMES:
        if base == lidar_frame:
            continue
        root_b, t_root_base = _to_root(tree, base)
        if root_b == root_l and (base in tree or base == root_b) and lidar_frame != root_l:
            return t_root_base.inverse() @ t_root_lidar, base
    return None


__all__ = ["RobotYaml", "lidar_mount_from_tf", "load_robot_yaml", "same_pose", "tf_tree"]

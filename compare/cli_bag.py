"""The bag options of ``twinslam run`` beyond ``--scan-topic``, ``--odom-topic`` and
``--robot-yaml``: every role of a bag mapped to a topic, the motion source, the lidar mount and
the two overrides of the reader's refusals.  Each flag sets the ``source:`` field of the same
name (with ``_`` for ``-``), so it is saved in the run's ``config.yaml``."""

from __future__ import annotations

import argparse
from typing import Any

from twinslam.compare.sources import BAG_FLAG_FIELDS

#: flag -> source field of the options that take one topic
_TOPICS = {
    "--joint-topic": "sensor_msgs/JointState wheel joints",
    "--landmark-topic": "visualization_msgs/MarkerArray landmark cylinders",
    "--truth-topic": "ground truth: PoseStamped, PoseWithCovarianceStamped, Odometry, "
    "TransformStamped, or a TF topic with --truth-frames",
    "--twist-topic": "geometry_msgs/Twist or TwistStamped commanded velocity",
}
#: the source fields these flags set (``_check_conflicts``: they apply to --bag only)
FIELDS = BAG_FLAG_FIELDS


def _pair(kind: type) -> Any:
    def parse(text: str) -> list[Any]:
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != 2 or not all(parts):
            raise argparse.ArgumentTypeError(f"expected two values A,B, got {text!r}")
        try:
            return [kind(p) for p in parts]
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected two {kind.__name__}s, got {text!r}"
            ) from None

    return parse


def _mount(text: str) -> list[float]:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected x,y,yaw (m, m, rad), got {text!r}")
    return values


def add_bag_options(run: argparse.ArgumentParser) -> None:
    """Add the bag flags to the ``run`` parser."""
    for flag, what in _TOPICS.items():
        run.add_argument(flag, help=f"bag: {what}")
    run.add_argument(
        "--truth-frames",
        type=_pair(str),
        metavar="PARENT,CHILD",
        help="bag: the frames of a ground-truth transform on a TF topic (with --truth-topic /tf)",
    )
    run.add_argument(
        "--wheel-topics",
        type=_pair(str),
        metavar="LEFT,RIGHT",
        help="bag: two std_msgs Float64/Float32 wheel-speed topics",
    )
    run.add_argument("--wheel-units", choices=("rad/s", "rev/s", "m/s"), help="bag: their unit")
    run.add_argument(
        "--wheel-signs", type=_pair(int), metavar="SL,SR", help="bag: 1 or -1 per wheel"
    )
    run.add_argument(
        "--motion",
        choices=("auto", "wheels", "odom", "twist", "tf", "scan"),
        help="bag: the motion source (auto: the best the bag has)",
    )
    run.add_argument(
        "--lidar-mount",
        type=_mount,
        metavar="X,Y,YAW",
        help="bag: the lidar's pose on the robot [m, m, rad] (instead of /tf_static)",
    )
    run.add_argument(
        "--allow-partial",
        action="store_true",
        default=None,
        help="bag: read a truncated or damaged bag as far as it goes (with a warning)",
    )
    run.add_argument(
        "--allow-stationary",
        action="store_true",
        default=None,
        help="bag: accept a robot that does not move (or a bag without motion)",
    )


def bag_flags(a: argparse.Namespace) -> dict[str, Any]:
    """The ``source:`` fields the bag flags give (``None`` for those not given)."""
    return {name: getattr(a, name) for name in FIELDS}


def given_flags(a: argparse.Namespace) -> list[str]:
    """The bag flags that were given, as typed (for the --bag-only check)."""
    return [f"--{n.replace('_', '-')}" for n in FIELDS if getattr(a, n, None) is not None]

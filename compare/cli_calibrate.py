"""``twinslam calibrate``: wheel scales and track of a bag's wheel-speed pair, fitted to its
scan-matching odometry (:mod:`twinslam.frontend.wheel_calibration`), written as a robot YAML
that ``twinslam run --robot-yaml`` reads."""

from __future__ import annotations

import argparse
import math
import shlex
from pathlib import Path

from twinslam.compare.cli_bag import _mount, _pair
from twinslam.frontend.errors import InputError


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cal = sub.add_parser(
        "calibrate",
        help="fit the wheel radius and track of a bag's wheel speeds to its scan matching",
    )
    cal.add_argument("--bag", type=Path, required=True, help="a bag with scans and wheel speeds")
    cal.add_argument("--out", type=Path, required=True, help="the robot YAML to write")
    cal.add_argument("--scan-topic", help="the LaserScan topic (default: found by type)")
    cal.add_argument(
        "--wheel-topics",
        type=_pair(str),
        metavar="LEFT,RIGHT",
        help="the two wheel-speed topics (default: found by type)",
    )
    cal.add_argument(
        "--wheel-units",
        choices=("rad/s", "rev/s", "m/s"),
        default="rad/s",
        help="the wheel speeds' unit, for the radius (default rad/s)",
    )
    cal.add_argument(
        "--lidar-mount",
        type=_mount,
        metavar="X,Y,YAW",
        help="the lidar's pose on the robot [m, m, rad] (instead of /tf_static)",
    )


def command(a: argparse.Namespace) -> int:
    from twinslam.frontend.se2 import Pose2
    from twinslam.frontend.sources.bag_calibration import calibration_intervals
    from twinslam.frontend.sources.bag_topics import WHEEL_UNITS, BagOptions
    from twinslam.frontend.wheel_calibration import fit_wheels

    if a.out.is_dir():
        raise InputError(f"--out {a.out}: is a folder, expected a robot YAML file name")
    if not a.out.resolve().parent.is_dir():
        raise InputError(f"--out {a.out}: its folder does not exist")
    given: dict[str, object] = {"allow_stationary": False}
    if a.scan_topic:
        given["scan_topic"] = a.scan_topic
    if a.wheel_topics:
        given["wheel_topics"] = tuple(a.wheel_topics)
    if a.lidar_mount:
        given["lidar_mount"] = Pose2(*a.lidar_mount)
    options = BagOptions(**given)  # type: ignore[arg-type]
    iv = calibration_intervals(a.bag, options)
    fit = fit_wheels(
        iv.u_left,
        iv.u_right,
        iv.distance_m,
        iv.rotation_rad,
        iv.distance_std_m,
        iv.rotation_std_rad,
    )
    per_unit = 1.0 if a.wheel_units == "m/s" else WHEEL_UNITS[a.wheel_units]
    radius, radius_std = fit.radius_m(per_unit)
    signs = ",".join(str(s) for s in fit.signs)
    text = (
        f"# fitted by twinslam calibrate to the scan matching of {a.bag} ({fit.intervals} "
        f"intervals; wheel speeds in {a.wheel_units}, signs {signs})\n"
        f"# wheel radius {radius:.5f} +- {radius_std:.5f} m, track {fit.track_m:.4f} +- "
        f"{fit.track_std_m:.4f} m; scales left {fit.left_scale:.5f} +- {fit.left_std:.5f}, "
        f"right {fit.right_scale:.5f} +- {fit.right_std:.5f} m per unit\n"
        f"wheel_radius: {radius:.6f}\ntrack_width: {fit.track_m:.6f}\n"
    )
    if a.wheel_units == "m/s":
        text = text.replace(
            "wheel_radius:", "# m/s: the radius is a scale, not a size\nwheel_radius:"
        )
    tmp = a.out.with_name(f".{a.out.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(a.out)
    print(
        f"wheel scales: left {fit.left_scale:.5f} +- {fit.left_std:.5f}, right "
        f"{fit.right_scale:.5f} +- {fit.right_std:.5f} m per {a.wheel_units.split('/')[0]}"
    )
    print(
        f"wheel radius {radius:.5f} +- {radius_std:.5f} m, track {fit.track_m:.4f} +- "
        f"{fit.track_std_m:.4f} m over {fit.intervals} intervals (RMS residuals "
        f"{fit.rms_distance_m:.4f} m, {math.degrees(fit.rms_rotation_rad):.3f} deg)"
    )
    print(f"robot YAML: {a.out.resolve()}")
    words = [
        "twinslam",
        "run",
        "--bag",
        shlex.quote(str(a.bag)),
        "--wheel-topics",
        shlex.quote(",".join(iv.topics)),
        "--wheel-units",
        a.wheel_units,
        "--wheel-signs",
        signs,
        "--robot-yaml",
        shlex.quote(str(a.out)),
        "--motion",
        "wheels",
    ]
    if a.lidar_mount:
        words.append("--lidar-mount=" + ",".join(f"{v:g}" for v in a.lidar_mount))
    print("command: " + " ".join(words))
    return 0

"""``twinslam run``: every back end on one source (a world, a run configuration, a bag, or
MR.CLAM datasets, one robot or all), a report per run and, for several robots, a summary.

The run's configuration is built from the source's recommended overlay, ``--config`` and the
flags (:func:`config_for`); conflicting options are refused before anything is loaded
(:func:`check_conflicts`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from twinslam.compare.cli_bag import add_bag_options, bag_flags, given_flags
from twinslam.compare.cli_options import overwrite_option, progress_option, seed
from twinslam.compare.cli_summary import (
    drift_lines,
    noise_lines,
    shorten,
    summary,
    write_robot_summary,
)
from twinslam.frontend.errors import ConfigError, TwinslamError

if TYPE_CHECKING:
    from twinslam.compare.config import RunConfig
    from twinslam.compare.report import Evaluation

#: The choices of ``--sensor``: ``twinslam.frontend.pipeline.SENSORS``, written out so that
#: ``--help`` imports no numpy (tests/test_corners.py checks that the two agree)
SENSOR_CHOICES: Final = ("fake", "lidar", "corners", "lidar+corners")


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    run = sub.add_parser("run", help="run every back end on one source and write a report")
    src = run.add_mutually_exclusive_group(required=True)
    src.add_argument("--world", help="simulate a shipped world (name) or a scenario YAML file")
    src.add_argument("--config", type=Path, help="a run configuration (e.g. OUT/config.yaml)")
    src.add_argument("--bag", type=Path, help="a ROS 2 bag (folder or file) or ROS 1 .bag")
    src.add_argument(
        "--mrclam",
        type=Path,
        nargs="+",
        help="MR.CLAM dataset folders (with --robot; several: each one's robots and a summary)",
    )
    run.add_argument("--robot", help="MR.CLAM robot number, or 'all'")
    run.add_argument(
        "--duration",
        type=float,
        help="use the first this many seconds of the source (a world is simulated that long)",
    )
    run.add_argument(
        "--sensor",
        choices=SENSOR_CHOICES,
        help="landmark source: fake sensor, lidar cylinders, lidar corners and door edges, or both",
    )
    run.add_argument(
        "--association",
        choices=("known", "nearest", "mahalanobis", "jcbb"),
        help="data association policy",
    )
    run.add_argument("--seed", type=seed, help="random seed of the simulation")
    run.add_argument("--out", type=Path, help="result folder (default results/<source>)")
    run.add_argument(
        "--shared-association",
        action="store_true",
        default=None,
        help="the graph uses the EKF's association decisions",
    )
    run.add_argument("--alignment", choices=("none", "se2", "se3"), help="trajectory alignment")
    run.add_argument("--no-batch", action="store_true", help="skip the graph's batch solution")
    run.add_argument(
        "--compass",
        action="store_true",
        help="structural compass: heading updates from the walls in every scan (Manhattan world)",
    )
    run.add_argument("--export-bag", type=Path, help="also write a result bag (MCAP)")
    overwrite_option(run, "an existing --export-bag file")
    run.add_argument("--scan-topic", help="bag: LaserScan topic")
    run.add_argument("--odom-topic", help="bag: the nav_msgs/Odometry topic")
    run.add_argument("--robot-yaml", type=Path, help="bag: robot description YAML")
    add_bag_options(run)
    progress_option(run)


def command(a: argparse.Namespace) -> int:
    from twinslam.compare.results import check_output_folder

    _check_conflicts(a)
    runs = _robots(a)
    several = a.mrclam is not None and len(a.mrclam) > 1  # a folder per dataset, and a summary
    every_robot = a.robot == "all" or several  # one folder per robot and a summary
    jobs: list[tuple[RunConfig, Path]] = []
    for folder, robot in runs:
        config = _config_for(a, robot, folder)
        out = a.out if a.out is not None else _default_out(config)
        if a.out is not None and several:
            assert folder is not None
            out = out / folder.name
        if every_robot:
            out = out / f"robot{robot}" if a.out is not None else _default_out(config)
        check_output_folder(out)
        jobs.append((config, out))
    evaluations = [
        (robot, run_one(config, out, a))
        for (_, robot), (config, out) in zip(runs, jobs, strict=True)
    ]
    if every_robot:
        assert a.mrclam is not None
        for dataset in a.mrclam:
            where = a.out if a.out is not None else Path("results") / f"{dataset.name}-all"
            mine = [e for e, (f, _) in zip(evaluations, runs, strict=True) if f == dataset]
            write_robot_summary(mine, where / dataset.name if several and a.out else where)
        if several:
            print("== every dataset")
            write_robot_summary(
                evaluations,
                a.out if a.out is not None else Path("results") / "mrclam-all",
                datasets=[f.name if f is not None else "" for f, _ in runs],
            )
    problems = [
        why
        for (_, evaluation), (config, out) in zip(evaluations, jobs, strict=True)
        if (why := slam_failed(config, evaluation, out)) is not None
    ]
    if problems:
        raise BackendsFailed("; ".join(problems) + " (the report holds what was estimated)")
    return 0


def _check_conflicts(a: argparse.Namespace) -> None:
    """Refuse option combinations that cannot work, before anything is loaded."""
    if a.robot is not None and a.mrclam is None:
        raise ConfigError("--robot applies to --mrclam only (for a bag use --robot-yaml)")
    if a.mrclam is not None and a.robot is None:
        raise ConfigError("--mrclam needs --robot N (or --robot all)")
    bag_only = [
        f"--{n.replace('_', '-')}"
        for n in ("scan_topic", "odom_topic", "robot_yaml")
        if getattr(a, n) is not None
    ] + given_flags(a)
    if bag_only and a.bag is None:
        raise ConfigError(f"{bag_only[0]} applies to --bag only")
    simulated = a.bag is None and a.mrclam is None
    if a.association == "known" and a.sensor not in (None, "fake") and not simulated:
        raise ConfigError(
            f"--association known needs landmark ids, which --sensor {a.sensor} gives only in "
            "simulation (use a world, --sensor fake or another policy)"
        )
    if a.sensor not in (None, "fake") and a.mrclam is not None:
        raise ConfigError(f"--sensor {a.sensor}: an MR.CLAM dataset has no lidar scans")
    if a.compass and a.mrclam is not None:
        raise ConfigError("--compass needs lidar scans, which an MR.CLAM dataset does not have")
    if a.export_bag is not None:
        from twinslam.compare.results import check_new_file

        check_new_file(a.export_bag, "--export-bag", overwrite=a.overwrite)
        if a.robot == "all" or (a.mrclam is not None and len(a.mrclam) > 1):
            raise ConfigError("--export-bag writes one run: give one --robot number and folder")


def _robots(a: argparse.Namespace) -> list[tuple[Path | None, int | None]]:
    """The runs asked for: ``(MR.CLAM folder, robot)`` for each robot of each folder given
    (``(None, None)``: one run of another source)."""
    if a.mrclam is None:
        return [(None, None)]
    folders: list[Path] = list(a.mrclam)
    if len({f.resolve() for f in folders}) != len(folders):
        raise ConfigError("--mrclam: a dataset folder is given twice")
    if a.robot == "all":
        from twinslam.frontend.sources.mrclam import mrclam_robots

        return [(f, n) for f in folders for n in mrclam_robots(f)]
    try:
        robot = int(a.robot)
    except ValueError:
        raise ConfigError(f"--robot: expected a robot number or 'all', got {a.robot!r}") from None
    if len(folders) > 1:  # refused before any run, not after the first folder's
        from twinslam.frontend.sources.mrclam import mrclam_robots

        for f in folders:
            if robot not in mrclam_robots(f):
                raise ConfigError(f"--robot {robot}: {f} has no Robot{robot} files")
    return [(f, robot) for f in folders]


def _config_for(a: argparse.Namespace, robot: int | None, folder: Path | None = None) -> RunConfig:
    """The run's configuration: the source's recommended overlay, then ``--config``, then the
    flags (each layer wins over the one before, :func:`config_from_mapping`)."""
    from twinslam.compare.config import NODE, config_from_mapping
    from twinslam.frontend.config import load_parameters, merge

    values: dict[str, Any] = (
        dict(load_parameters(a.config, NODE)) if a.config is not None else {}
    )
    flags: dict[str, Any] = {}
    if a.world is not None:
        world = str(Path(a.world).resolve()) if a.world.endswith((".yaml", ".yml")) else a.world
        flags["source"] = {"world": world}
    elif a.bag is not None:
        flags["source"] = {
            "bag": str(a.bag.resolve()),
            "scan_topic": a.scan_topic,
            "odom_topic": a.odom_topic,
            "robot_yaml": str(a.robot_yaml.resolve()) if a.robot_yaml else None,
            **bag_flags(a),
        }
    elif a.mrclam is not None:
        assert folder is not None
        flags["source"] = {"mrclam": str(folder.resolve()), "robot": robot}
    if "source" in flags:
        values.pop("source", None)  # a source flag replaces the file's source as a whole
        flags["source"]["duration_s"] = a.duration
    elif a.duration is not None:
        flags["source"] = {"duration_s": a.duration}
    if a.sensor is not None:
        flags["sensor"] = a.sensor
    if a.association is not None:
        flags["association"] = {"policy": a.association}
    if a.seed is not None:
        flags["seed"] = a.seed
    if a.shared_association:
        flags["shared_association"] = True
    if a.no_batch:
        flags["batch"] = False
    if a.alignment is not None:
        flags["metrics"] = {"alignment": a.alignment}
    values = merge(values, flags)
    where = str(a.config) if a.config is not None else "command line"
    config = config_from_mapping(values, where)
    if a.compass and config.compass is None:
        from dataclasses import replace

        from twinslam.compare.sources import adapter
        from twinslam.frontend.lines import CompassConfig

        # where the source knows the map's wall directions (a simulated arena) they are the
        # reference; elsewhere the first wall seen sets it (and its error stays as a bias)
        reference = adapter(config).compass_reference_rad
        config = replace(config, compass=CompassConfig(reference_rad=reference))
    return config


def _default_out(config: RunConfig) -> Path:
    from twinslam.compare.sources import adapter

    return Path("results") / adapter(config).run_name


def run_one(config: RunConfig, out: Path, a: argparse.Namespace) -> Evaluation:
    """One run into ``out`` (:func:`~twinslam.compare.results.execute`), its result bag if
    ``a.export_bag`` asks for one, and what it prints: the summary table, the warnings, and the
    drift and innovation-noise lines."""
    from twinslam.compare.results import execute

    started = time.perf_counter()
    folder, evaluation = execute(config, out, progress=a.progress)
    if getattr(a, "export_bag", None) is not None:
        _export(evaluation, a.export_bag, overwrite=a.overwrite)
    print(summary(evaluation))
    for line in evaluation.metrics()["clutter"]:
        print(f"twinslam: warning: {line}", file=sys.stderr)
    from twinslam.compare.drift_events import unexplained

    linearisation = evaluation.labels.get("ekf_linearisation")
    if linearisation is not None:
        print(f"ekf linearisation: {linearisation} (ekf.jacobians)")
    for line in unexplained(evaluation):
        print(line)
    for line in drift_lines(evaluation) + noise_lines(evaluation):
        print(line)
    for name, error in evaluation.run.failures.items():
        print(f"twinslam: {name} failed and was dropped: {shorten(error)}", file=sys.stderr)
    for name, er in evaluation.run.estimators.items():
        stops = int(er.diagnostics.get("jcbb_time_stops", 0))
        if stops:
            print(
                f"twinslam: warning: {name}: {stops} joint search(es) cut short by the wall-clock "
                "safety stop association.jcbb_max_time_s: this result depends on the machine's "
                "speed",
                file=sys.stderr,
            )
    print(f"report: {folder.report.resolve()}  ({time.perf_counter() - started:.1f} s)")
    return evaluation


def slam_failed(config: RunConfig, evaluation: Evaluation, out: Path) -> str | None:
    """Why the run cannot stand as a SLAM result: every SLAM back end it asked for failed."""
    slam = [name for name in config.backends if name != "odometry"]
    failed = evaluation.run.failures
    if slam and all(name in failed for name in slam):
        return f"{out}: every SLAM back end failed ({', '.join(slam)})"
    return None


class BackendsFailed(TwinslamError):
    """Every SLAM back end of a run failed: the result folder is written, the exit code is 2."""


def _export(evaluation: Evaluation, path: Path, *, overwrite: bool) -> None:
    from twinslam.compare.results import export_result_bag

    export_result_bag(evaluation, path, overwrite=overwrite)
    print(f"result bag: {path.resolve()}")

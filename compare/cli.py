"""The ``twinslam`` command line: parses options and calls library functions, nothing else.

Commands::

    twinslam run (--world NAME | --config FILE | --bag PATH | --mrclam DIR... --robot N|all) ...
    twinslam simulate --world NAME [--seed N] [--out run.mcap] [--storage mcap|sqlite3]
    twinslam bag-info PATH
    twinslam calibrate --bag PATH --out robot.yaml [--wheel-units rev/s]
    twinslam demo [--out DIR]
    twinslam study STUDY.yaml [--scheduler ADDRESS] [--workers N] [--out DIR] [--resume]
    twinslam --version

Heavy libraries are imported inside the commands, so ``--help`` stays fast.  Every error the
project raises on purpose (:class:`TwinslamError`) is printed as one line on stderr and gives
exit code 2; conflicting options are refused before any work starts.  Logging is configured
here and nowhere else.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from twinslam.compare import __version__, cli_ablation, cli_calibrate, cli_study
from twinslam.compare.cli_bag import add_bag_options, bag_flags, given_flags
from twinslam.frontend.errors import ConfigError, TwinslamError

if TYPE_CHECKING:
    from twinslam.compare.config import RunConfig
    from twinslam.compare.report import Evaluation

log = logging.getLogger("twinslam")

EXIT_ERROR = 2

#: What ``twinslam demo`` runs: both back ends on one simulated world with lidar cylinders.
#: ``twinslam.frontend.pipeline.SENSORS``, written out so that ``--help`` imports no numpy
#: (tests/test_corners.py checks that the two agree)
SENSOR_CHOICES: Final = ("fake", "lidar", "corners", "lidar+corners")
DEMO_WORLD = "landmark_field"
DEMO_SENSOR: Final = "lidar"
DEMO_ASSOCIATION: Final = "mahalanobis"


def _seed(text: str) -> int:
    """A seed of numpy's generator: a whole number >= 0 (argparse turns the error into a usage
    line and exit code 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="twinslam",
        description="Planar landmark SLAM: an EKF reference and a GTSAM factor graph on the same "
        "data, with side-by-side accuracy reports.",
    )
    parser.add_argument("--version", action="version", version=f"twinslam {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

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
    run.add_argument("--seed", type=_seed, help="random seed of the simulation")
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
    _overwrite_option(run, "an existing --export-bag file")
    run.add_argument("--scan-topic", help="bag: LaserScan topic")
    run.add_argument("--odom-topic", help="bag: the nav_msgs/Odometry topic")
    run.add_argument("--robot-yaml", type=Path, help="bag: robot description YAML")
    add_bag_options(run)
    _progress_option(run)

    sim = sub.add_parser("simulate", help="simulate a world; optionally record it as a ROS 2 bag")
    sim.add_argument("--world", required=True, help="shipped world name or scenario YAML file")
    sim.add_argument("--seed", type=_seed, default=0)
    sim.add_argument("--duration", type=float, help="simulate only this many seconds")
    sim.add_argument("--out", type=Path, help="write the recording as a bag (e.g. run.mcap)")
    sim.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    _overwrite_option(sim, "an existing --out bag")

    cli_calibrate.add_parser(sub)
    info = sub.add_parser("bag-info", help="list a bag's topics and what the reader would use")
    info.add_argument("path", type=Path)

    demo = sub.add_parser(
        "demo",
        help=f"the embedded default run ({DEMO_WORLD}, {DEMO_SENSOR}, {DEMO_ASSOCIATION}, "
        "both back ends)",
    )
    demo.add_argument("--out", type=Path, default=Path("results/demo"), help="result folder")
    demo.add_argument("--seed", type=_seed, default=0)
    _progress_option(demo)
    cli_ablation.add_parser(sub, _seed, _progress_option)
    cli_study.add_parser(sub)
    return parser


def _overwrite_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--overwrite", action="store_true", help=f"replace {what}")


def _progress_option(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None)
    g.add_argument("--no-progress", dest="progress", action="store_false")


def _configure_logging(verbose: int) -> None:
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("twinslam: %(levelname)s: %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    for noisy in ("matplotlib", "PIL", "evo"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))


# --------------------------------------------------------------------------------------------
# run
# --------------------------------------------------------------------------------------------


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


def _summary(evaluation: Evaluation) -> str:
    m = evaluation.metrics()
    lines = [
        f"{'estimator':<12} {'ATE RMSE [m]':>13} {'final pos [m]':>14} {'landmarks':>10} "
        f"{'NEES mean':>10} {'NEES median':>12} {'right %':>8} {'runtime [s]':>12}"
    ]

    def f(v: Any, spec: str) -> str:
        return "null" if v is None else format(v, spec)

    for name, e in m["estimators"].items():
        if e["error"] == "not run":
            continue
        if e["error"]:
            lines.append(f"{name:<12} failed: {_shorten(str(e['error']))}")
            continue
        lines.append(
            f"{name:<12} {f(e['ate_rmse_m'], '.4f'):>13}"
            f" {f(e['final_position_error_m'], '.4f'):>14}"
            f" {f(e['landmarks']['estimated'], 'd'):>10} {f(e['nees_mean'], '.2f'):>10}"
            f" {f(e['nees_median'], '.2f'):>12} {f(_percent(e), '.1f'):>8}"
            f" {f(e['runtime_s'], '.2f'):>12}"
        )
    p = m["parity"]
    if p["a"] is not None:
        lines.append(
            f"parity ekf-graph: final position {f(p['final_position_diff_m'], '.4f')} m, "
            f"heading {f(p['final_heading_diff_rad'], '.4f')} rad, "
            f"landmarks RMS {f(p['landmark_diff_rms_m'], '.4f')} m"
        )
    return "\n".join(lines)


def _shorten(text: str, width: int = 160) -> str:
    """One line of at most ``width`` characters (metrics.json keeps the whole message)."""
    line = " ".join(text.split())
    return line if len(line) <= width else line[: width - 3] + "..."


def _percent(e: dict[str, Any]) -> float | None:
    """Assignments to the right landmark in percent (``None`` without true identities)."""
    right = e["association"]["right_fraction"]
    return None if right is None else 100.0 * right


def _drift_lines(evaluation: Evaluation) -> list[str]:
    """One line per estimator with landmark-free stretches: the drift table in brief."""
    from twinslam.compare.evaluation import LABELS

    lines = []
    for name, e in evaluation.estimators.items():
        if e.drift is None or not e.drift.stretches:
            continue
        d = e.drift.summary()
        line = (
            f"drift: {LABELS.get(name, name)}: error growth median "
            f"{d['growth_per_m_median']:+.3f} m/m over {d['landmark_free_stretches']} "
            f"landmark-free stretches ({d['landmark_free_m']:.1f} m)"
        )
        if d["nees_mean_landmark_free"] is not None:
            line += f", pose NEES {d['nees_mean_landmark_free']:.2f} in them"
        if d["loop_closures"]:
            line += (
                f"; {d['loop_closures']} loop closures corrected "
                f"{d['correction_mean_m']:+.3f} m on average"
            )
        lines.append(line)
    return lines


def _noise_lines(evaluation: Evaluation) -> list[str]:
    """Per back end and landmark kind: the noise its innovations show against the configured."""
    from twinslam.compare.evaluation import LABELS

    lines = []
    for name, e in evaluation.estimators.items():
        if e.run is None:
            continue
        for kind, n in e.run.innovation_noise.items():

            def std(v: float | None, spec: str) -> str:
                return "-" if v is None else format(v, spec)

            lines.append(
                f"noise from innovations: {LABELS.get(name, name)}, {kind} ({n['matches']} "
                f"matches): range σ {std(n['range_std_m'], '.4f')} m (configured "
                f"{n['configured_range_std_m']:.4f}), bearing σ "
                f"{std(n['bearing_std_rad'], '.4f')} rad (configured "
                f"{n['configured_bearing_std_rad']:.4f})"
            )
    return lines


def _run_one(config: RunConfig, out: Path, a: argparse.Namespace) -> Evaluation:
    from twinslam.compare.results import execute

    started = time.perf_counter()
    folder, evaluation = execute(config, out, progress=a.progress)
    if getattr(a, "export_bag", None) is not None:
        _export(evaluation, a.export_bag, overwrite=a.overwrite)
    print(_summary(evaluation))
    for line in evaluation.metrics()["clutter"]:
        print(f"twinslam: warning: {line}", file=sys.stderr)
    from twinslam.compare.drift_events import unexplained

    linearisation = evaluation.labels.get("ekf_linearisation")
    if linearisation is not None:
        print(f"ekf linearisation: {linearisation} (ekf.jacobians)")
    for line in unexplained(evaluation):
        print(line)
    for line in _drift_lines(evaluation) + _noise_lines(evaluation):
        print(line)
    for name, error in evaluation.run.failures.items():
        print(f"twinslam: {name} failed and was dropped: {_shorten(error)}", file=sys.stderr)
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


def _slam_failed(config: RunConfig, evaluation: Evaluation, out: Path) -> str | None:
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


def cmd_run(a: argparse.Namespace) -> int:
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
        (robot, _run_one(config, out, a))
        for (_, robot), (config, out) in zip(runs, jobs, strict=True)
    ]
    if every_robot:
        assert a.mrclam is not None
        for dataset in a.mrclam:
            where = a.out if a.out is not None else Path("results") / f"{dataset.name}-all"
            mine = [e for e, (f, _) in zip(evaluations, runs, strict=True) if f == dataset]
            _write_robot_summary(mine, where / dataset.name if several and a.out else where)
        if several:
            print("== every dataset")
            _write_robot_summary(
                evaluations,
                a.out if a.out is not None else Path("results") / "mrclam-all",
                datasets=[f.name if f is not None else "" for f, _ in runs],
            )
    problems = [
        why
        for (_, evaluation), (config, out) in zip(evaluations, jobs, strict=True)
        if (why := _slam_failed(config, evaluation, out)) is not None
    ]
    if problems:
        raise BackendsFailed("; ".join(problems) + " (the report holds what was estimated)")
    return 0


def _write_robot_summary(
    evaluations: list[tuple[int | None, Evaluation]],
    where: Path,
    datasets: list[str] | None = None,
) -> None:
    """The per-robot table of a ``--robot all`` run, printed and written (atomically) as
    ``summary.md`` and ``summary.json`` in ``where``; with ``datasets`` (the dataset of each
    evaluation) a dataset column, and the summary over robots per dataset and overall."""
    import json

    rows: list[dict[str, Any]] = []
    names = datasets if datasets is not None else [None] * len(evaluations)
    for dataset, (robot, evaluation) in zip(names, evaluations, strict=True):
        for name, e in evaluation.metrics()["estimators"].items():
            if e["error"] == "not run":
                continue
            rows.append(
                {
                    **({"dataset": dataset} if datasets is not None else {}),
                    "robot": robot,
                    "estimator": name,
                    "ate_rmse_m": e["ate_rmse_m"],
                    "final_position_error_m": e["final_position_error_m"],
                    "landmarks_estimated": e["landmarks"]["estimated"],
                    "landmark_rmse_m": e["landmarks"]["rmse_m"],
                    "nees_mean": e["nees_mean"],
                    "nees_median": e["nees_median"],
                    "right_percent": _percent(e),
                    "runtime_s": e["runtime_s"],
                    "episodes": len(e["episodes"]) if "episodes" in e else None,
                    "error": e["error"],
                }
            )

    def f(v: Any, spec: str) -> str:
        return "—" if v is None else format(v, spec)

    lead = "| dataset " if datasets is not None else ""
    lines = [
        f"{lead}| robot | estimator | ATE RMSE [m] | final position [m] | landmarks "
        "| landmark RMSE [m] | NEES mean | NEES median | right % | episodes | runtime [s] |",
        "|---" * (11 + (datasets is not None)) + "|",
    ]
    for r in rows:
        first = f"| {r['dataset']} " if datasets is not None else ""
        lines.append(
            f"{first}| {r['robot']} | {r['estimator']} | {f(r['ate_rmse_m'], '.3f')} "
            f"| {f(r['final_position_error_m'], '.3f')} | {f(r['landmarks_estimated'], 'd')} "
            f"| {f(r['landmark_rmse_m'], '.3f')} | {f(r['nees_mean'], '.2f')} "
            f"| {f(r['nees_median'], '.2f')} | {f(r['right_percent'], '.1f')} "
            f"| {f(r['episodes'], 'd')} | {f(r['runtime_s'], '.2f')} |"
        )
    if datasets is not None:
        for dataset in dict.fromkeys(datasets):
            mine = [r for r in rows if r["dataset"] == dataset]
            lines += ["", f"{dataset}:", *_over_robots(mine)]
        lines += ["", "every dataset:"]
    lines += ["", *_over_robots(rows)]
    table = "\n".join(lines) + "\n"
    print(table, end="")
    where.mkdir(parents=True, exist_ok=True)
    for name, text in (("summary.md", table), ("summary.json", json.dumps(rows, indent=1))):
        tmp = where / f".{name}.tmp"
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(where / name)
    print(f"summary: {(where / 'summary.md').resolve()}")


def _over_robots(rows: list[dict[str, Any]]) -> list[str]:
    """The summary over robots per estimator (Markdown): the median and worst ATE, the range of
    the landmark counts and of the median NEES, the median and worst share of right
    assignments."""
    from statistics import median

    def finite(key: str, mine: list[dict[str, Any]]) -> list[float]:
        return [float(r[key]) for r in mine if r[key] is not None]

    def spread(values: list[float], spec: str) -> str:
        return f"{format(min(values), spec)}-{format(max(values), spec)}" if values else "—"

    out = [
        "| estimator | robots | ATE RMSE [m] median / worst | landmarks | NEES median "
        "| right % median / worst |",
        "|---|---|---|---|---|---|",
    ]
    for name in dict.fromkeys(r["estimator"] for r in rows):
        mine = [r for r in rows if r["estimator"] == name and r["error"] is None]
        if not mine:
            continue
        ate, right = finite("ate_rmse_m", mine), finite("right_percent", mine)
        ate_s = f"{median(ate):.3f} / {max(ate):.3f}" if ate else "—"
        right_s = f"{median(right):.1f} / {min(right):.1f}" if right else "—"
        counts = spread(finite("landmarks_estimated", mine), ".0f")
        nees = spread(finite("nees_median", mine), ".2f")
        out.append(f"| {name} | {len(mine)} | {ate_s} | {counts} | {nees} | {right_s} |")
    return out


def cmd_demo(a: argparse.Namespace) -> int:
    from dataclasses import replace

    from twinslam.compare.config import RunConfig, SourceConfig
    from twinslam.compare.results import check_output_folder

    check_output_folder(a.out)
    base = RunConfig()
    config = replace(
        base,
        source=SourceConfig(world=DEMO_WORLD),
        sensor=DEMO_SENSOR,
        association=replace(base.association, policy=DEMO_ASSOCIATION),
        seed=a.seed,
    )
    print(
        f"twinslam demo: world {DEMO_WORLD}, seed {a.seed}, {DEMO_SENSOR} cylinders, "
        f"{DEMO_ASSOCIATION} association; odometry, EKF, iSAM2 graph and its batch solution"
    )
    a.export_bag = None
    evaluation = _run_one(config, a.out, a)
    why = _slam_failed(config, evaluation, a.out)
    if why is not None:
        raise BackendsFailed(why + " (the report holds what was estimated)")
    return 0


# --------------------------------------------------------------------------------------------
# simulate, bag-info
# --------------------------------------------------------------------------------------------


def cmd_simulate(a: argparse.Namespace) -> int:
    from collections import Counter

    from twinslam.sim.run import simulate

    if a.duration is not None and not a.duration > 0:
        raise ConfigError(f"--duration must be positive, got {a.duration}")
    if a.out is not None:
        from twinslam.compare.results import check_new_file

        check_new_file(a.out, "--out", overwrite=a.overwrite)
    recording = simulate(a.world, a.seed, duration_s=a.duration)
    counts = Counter(type(s).__name__ for s in recording.samples)
    span_s = (recording.end_ns - recording.start_ns) / 1e9
    kinds = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    print(f"simulated {recording.name} (seed {a.seed}): {span_s:.1f} s, {kinds}")
    if a.out is not None:
        from twinslam.compare.export import write_recording_bag

        write_recording_bag(recording, a.out, storage=a.storage, overwrite=a.overwrite)
        print(f"bag: {a.out.resolve()}")
    return 0


def cmd_bag_info(a: argparse.Namespace) -> int:
    from twinslam.frontend.sources.rosbag import bag_info

    print(bag_info(a.path))
    return 0


COMMANDS = {
    "run": cmd_run,
    "simulate": cmd_simulate,
    "bag-info": cmd_bag_info,
    "demo": cmd_demo,
    "calibrate": cli_calibrate.command,
    "ablation": cli_ablation.command,
    "study": cli_study.command,
}


class _Terminated(BaseException):
    """SIGTERM, raised where the process is so that cleanup runs (``finally`` blocks)."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """The ``twinslam`` command.  Exit codes: 0 done, 2 an error (one line on stderr), 130
    interrupted (Ctrl-C), 143 terminated (SIGTERM); an interrupted or terminated run writes
    nothing and leaves an earlier result folder as it was."""
    import signal
    import threading

    parser = _parser()
    a = parser.parse_args(argv)
    if a.command is None:
        parser.print_help()
        return 0
    _configure_logging(a.verbose)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        return COMMANDS[a.command](a)
    except TwinslamError as exc:
        print(f"twinslam: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("twinslam: interrupted: nothing was written", file=sys.stderr)
        return 130
    except _Terminated:
        print("twinslam: terminated: nothing was written", file=sys.stderr)
        return 143
    except BrokenPipeError:  # output piped into a reader that stopped (e.g. `| head`)
        sys.stderr.close()
        return 0
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())

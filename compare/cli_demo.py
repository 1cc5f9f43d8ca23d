"""``twinslam demo``: the embedded default run, both back ends on one simulated world with lidar
cylinders, written like any ``twinslam run``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Final

from twinslam.compare.cli_options import progress_option, seed
from twinslam.compare.cli_run import BackendsFailed, run_one, slam_failed

#: What ``twinslam demo`` runs: both back ends on one simulated world with lidar cylinders.
DEMO_WORLD = "landmark_field"
DEMO_SENSOR: Final = "lidar"
DEMO_ASSOCIATION: Final = "mahalanobis"


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    demo = sub.add_parser(
        "demo",
        help=f"the embedded default run ({DEMO_WORLD}, {DEMO_SENSOR}, {DEMO_ASSOCIATION}, "
        "both back ends)",
    )
    demo.add_argument("--out", type=Path, default=Path("results/demo"), help="result folder")
    demo.add_argument("--seed", type=seed, default=0)
    progress_option(demo)


def command(a: argparse.Namespace) -> int:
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
    evaluation = run_one(config, a.out, a)
    why = slam_failed(config, evaluation, a.out)
    if why is not None:
        raise BackendsFailed(why + " (the report holds what was estimated)")
    return 0

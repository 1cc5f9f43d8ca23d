"""``twinslam ablation``: propagation only, + landmarks, + landmarks and compass on one
recording, for the EKF and the graph (:mod:`twinslam.compare.ablation`), in one report."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any


def add_parser(sub: Any, seed: Any, progress: Any) -> None:
    """The subcommand's options (``seed``: the CLI's seed type; ``progress``: its progress
    option)."""
    p = sub.add_parser(
        "ablation",
        help="propagation only / + landmarks / + landmarks and compass on one simulated "
        "recording, EKF and graph, one report",
    )
    p.add_argument("--world", default="corridor", help="a shipped world or a scenario YAML file")
    p.add_argument("--seed", type=seed, default=0, help="random seed of the simulation")
    p.add_argument(
        "--out", type=Path, help="result folder (default results/ablation-<world>-seed<N>)"
    )
    p.add_argument(
        "--scanner",
        choices=("360", "sick180"),
        default="360",
        help="the world's own lidar, or a SICK LMS200-like 180-degree scanner at 0.5 degrees",
    )
    p.add_argument("--duration", type=float, help="simulate only the first this many seconds")
    p.add_argument(
        "--ekf-jacobians",
        choices=("current", "first_estimates", "observability_constrained"),
        default="current",
        help="the EKF's linearisation: textbook (current), FEJ or OC-EKF (EkfConfig.jacobians)",
    )
    progress(p)


def command(a: argparse.Namespace) -> int:
    from twinslam.compare.ablation import run_ablation
    from twinslam.compare.ablation_report import write_ablation
    from twinslam.compare.results import check_output_folder
    from twinslam.frontend.checks import require_positive
    from twinslam.frontend.errors import ConfigError

    world_name = Path(a.world).stem
    out = a.out or Path("results") / f"ablation-{world_name}-seed{a.seed}"
    check_output_folder(out)
    if a.duration is not None:
        require_positive("--duration", error=ConfigError, duration=a.duration)
    source = None
    if a.scanner != "360":
        source = str((out / "scenario.yaml").resolve())
    ablation = run_ablation(
        a.world, a.seed, scanner=a.scanner, duration_s=a.duration, source_world=source,
        ekf_jacobians=a.ekf_jacobians, progress=a.progress,
    )
    cmd = "twinslam " + " ".join(
        shlex.quote(x) for x in ["ablation", "--world", a.world, "--seed", str(a.seed),
                                 "--scanner", a.scanner]
        + (["--duration", str(a.duration)] if a.duration is not None else [])
        + (["--ekf-jacobians", a.ekf_jacobians] if a.ekf_jacobians != "current" else [])
    )
    page = write_ablation(ablation, out, command=cmd)
    for r in ablation.rows:
        ate = "-" if r.ate_m is None else f"{r.ate_m:.3f} m"
        print(f"{r.variant:12s} {r.estimator:12s} ATE {ate:>9s}  mapped {r.mapped}/{r.true} "
              f"duplicates {r.duplicates} missed {r.missed}")
    print(f"report: {page}")
    return 0

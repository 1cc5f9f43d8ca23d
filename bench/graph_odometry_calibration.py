"""The graph's odometry calibration on MR.CLAM: off, in iSAM2 and the batch smoother, or in the
batch smoother only, with the recommended configuration otherwise unchanged.

Usage::

    python bench/graph_odometry_calibration.py --data DIR [DIR ...] [--robots 1 2 3 4 5]
        [--associations known jcbb] [--variants off online batch] [--scale-std 0.05]
        [--bias-std 0.02] [--range-scale-std S] [--workers 1] [--json FILE]

One pass per dataset, robot, association and variant, each in a fresh process (as
``bench/mrclam_report.py``'s back-end section, whose figures these are: ATE of the batch
solution at the Vicon stamps where the dataset has them, landmarks, map RMSE after the rigid
2-D fit, share of assignments right, runtime as a multiple of real time of the front end plus
the online graph), and beside them the online graph's ATE and the estimated odometry scale
``k`` and turn-rate bias ``b`` with their marginal standard deviations (iSAM2's and the batch
smoother's).  The priors (``--scale-std``, ``--bias-std``) are the spread expected between
robots, the same for every robot (:mod:`twinslam.frontend.odometry_calibration`).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mrclam_report import ate_of, backend_result, errors_of, run_configuration

from twinslam.compare.runner import load_recording, run_config

VARIANTS = ("off", "online", "batch")


def one_pass(
    data: Path,
    robot: int,
    association: str,
    variant: str,
    scale_std: float,
    bias_std: float,
    range_scale_std: float | None = None,
) -> dict[str, Any]:
    """One graph pass and its figures (run in a fresh process)."""
    graph: dict[str, Any] = {}
    if variant != "off":
        graph = {
            "odometry_calibration": {"scale_std": scale_std, "turn_rate_bias_std": bias_std},
            "odometry_calibration_online": variant == "online",
        }
    if range_scale_std is not None:
        graph["batch_range_scale_std"] = range_scale_std
    config = run_configuration(
        data, robot, None, association={"policy": association}, backends=["graph"], batch=True,
        graph=graph,
    )
    rec = load_recording(config)
    result = run_config(config, recording=rec, progress=False)
    figures = asdict(backend_result("graph", association, result, rec, config.metrics))
    online = result.estimators["graph"]
    errors = errors_of(result.truth, online.trajectory, config.metrics)
    figures["online_ate_m"] = ate_of(errors)
    batch = result.estimators.get("graph_batch")
    figures["online"] = dict(online.diagnostics)
    figures["batch"] = dict(batch.extra) if batch is not None else {}
    figures["graph_s"] = online.runtime_s
    figures["frontend_s"] = result.frontend_s
    figures.update(
        dataset=data.name, robot=robot, variant=variant,
        range_scale_std=config.graph.batch_range_scale_std,
    )
    return figures


def _cal(d: dict[str, float]) -> str:
    if "odometry_scale" not in d:
        return "-"
    return (
        f"k {d['odometry_scale']:+.4f}±{d['odometry_scale_std']:.4f} "
        f"b {d['turn_rate_bias_rad_s']:+.4f}±{d['turn_rate_bias_std_rad_s']:.4f}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, nargs="+", required=True)
    parser.add_argument("--robots", type=int, nargs="*", default=[1, 2, 3, 4, 5])
    parser.add_argument("--associations", nargs="*", default=["known", "jcbb"])
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--scale-std", type=float, default=0.05)
    parser.add_argument("--bias-std", type=float, default=0.02)
    parser.add_argument(
        "--range-scale-std", type=float, default=None,
        help="graph.batch_range_scale_std for every pass (default: the recommended one)",
    )
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None, help="append one line per pass")
    args = parser.parse_args()
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(args.workers, mp_context=spawn, max_tasks_per_child=1) as pool:
        futures = [
            pool.submit(
                one_pass, data, n, a, v, args.scale_std, args.bias_std, args.range_scale_std
            )
            for data in args.data
            for a in args.associations
            for n in args.robots
            for v in args.variants
        ]
        for future in futures:
            r = future.result()
            rtf = r["real_time_factor"]
            print(
                f"{r['dataset']} robot {r['robot']} {r['association']:5s} {r['variant']:6s} "
                f"range scale std {r['range_scale_std']} "
                f"ATE batch {r['ate_m']:.3f} online {r['online_ate_m']:.3f} m  "
                f"landmarks {r['landmarks']}  map {r['landmark_rmse_m']:.3f} m  "
                f"right {100 * r['correct_fraction']:.1f} %  x{rtf:.0f} real time "
                f"(graph {r['graph_s']:.1f} s)  online {_cal(r['online'])}  "
                f"batch {_cal(r['batch'])}  "
                f"range scale {r['batch'].get('range_scale', math.nan):+.4f}",
                flush=True,
            )
            if args.json is not None:
                with args.json.open("a") as f:
                    f.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The corridor ablation on several seeds: one markdown table row per seed.

Runs ``twinslam ablation`` (:func:`twinslam.compare.ablation.run_ablation`) for each seed, or
reads the ``metrics.json`` of ablation folders already written (``--from DIR``: folders
``DIR/s<seed>``), and prints per seed: ATE [m] of each variant and estimator, heading RMSE
[deg], landmarks mapped / duplicates / missed and the largest map corner angle error [deg] with
the compass.

    .venv/bin/python bench/ablation_seeds.py --seeds 2 3 4 5 6
    .venv/bin/python bench/ablation_seeds.py --seeds 2 3 4 5 6 --from /tmp/abl
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from twinslam.compare.ablation import run_ablation, table_dict


def _rows(args: argparse.Namespace, seed: int) -> dict[tuple[str, str], dict[str, Any]]:
    if args.from_dir is not None:
        table = json.loads((Path(args.from_dir) / f"s{seed}" / "metrics.json").read_text())
    else:
        table = table_dict(run_ablation(args.world, seed, ekf_jacobians=args.ekf_jacobians,
                                        progress=False))
    return {(r["variant"], r["estimator"]): r for r in table["rows"]}


def _f(v: float | None, digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def _deg(v: float | None) -> str:
    return "—" if v is None else f"{math.degrees(v):.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", default="corridor")
    ap.add_argument("--seeds", type=int, nargs="+", default=[2, 3, 4, 5, 6])
    ap.add_argument("--from", dest="from_dir", help="read DIR/s<seed>/metrics.json instead")
    ap.add_argument("--ekf-jacobians", default="current",
                    choices=("current", "first_estimates", "observability_constrained"))
    args = ap.parse_args()
    print("| seed | ATE [m]: propagation | landmarks EKF / graph / batch | compass EKF / graph "
          "/ batch | heading RMSE [deg]: propagation / landmarks EKF / compass EKF / landmarks "
          "graph / compass graph | compass EKF: mapped / duplicates / missed / corner angle "
          "max [deg] | compass graph: mapped / duplicates / missed / corner angle max [deg] |")
    print("|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        r = _rows(args, seed)
        p, le, lg, lb = (r[("propagation", "odometry")], r[("landmarks", "ekf")],
                         r[("landmarks", "graph")], r[("landmarks", "graph_batch")])
        ce, cg, cb = r[("compass", "ekf")], r[("compass", "graph")], r[("compass", "graph_batch")]

        def mapped(x: dict[str, Any]) -> str:
            return (f"{x['mapped']}/{x['true']} / {x['duplicates']} / {x['missed']} / "
                    f"{_f(x['corner_angle_max_deg'], 2)}")

        print(
            f"| {seed} | {_f(p['ate_m'])} | {_f(le['ate_m'])} / {_f(lg['ate_m'])} / "
            f"{_f(lb['ate_m'])} | {_f(ce['ate_m'])} / {_f(cg['ate_m'])} / {_f(cb['ate_m'])} | "
            f"{_deg(p['heading_rmse_rad'])} / {_deg(le['heading_rmse_rad'])} / "
            f"{_deg(ce['heading_rmse_rad'])} / {_deg(lg['heading_rmse_rad'])} / "
            f"{_deg(cg['heading_rmse_rad'])} | {mapped(ce)} | {mapped(cg)} |"
        )


if __name__ == "__main__":
    main()

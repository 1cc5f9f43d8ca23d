"""The EKF's odometry calibration on MR.CLAM: the estimated scale error ``k`` and turn-rate bias
``b`` of each robot, beside what Vicon says they are where a dataset has robot ground truth.

Usage::

    python bench/ekf_calibration.py [--data DIR [DIR ...]] [--robots 1 2 ...]
                                    [--association known] [--scale-std 0.05]
                                    [--bias-std 0.02] [--params FILE] [--workers 1]

Per dataset and robot, one EKF pass (``twinslam run --mrclam DIR --robot N`` with the EKF alone
and ``ekf.odometry_calibration`` set from ``--scale-std`` / ``--bias-std``, over ``--params``)
prints the final ``k +/- std`` and ``b +/- std`` (:meth:`twinslam.ekf.slam.EkfSlam.calibration`).
Where Vicon poses exist it also prints the reference a ground-truth fit gives (a bench figure,
never a run's input): over consecutive ``--window-s`` windows of the truth span, the distance
and heading change of the velocity odometry (dead reckoning of the logged commands) against
those of Vicon at the same stamps, ``k = sum(d_true d_odom) / sum(d_odom^2) - 1`` (least
squares of ``d_true = (1 + k) d_odom``) and ``b = sum(dtheta_odom - dtheta_true) / sum(T)``
(the model of :mod:`twinslam.frontend.odometry_calibration`).  Path lengths are taken between
poses ``--sample-s`` apart.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from mrclam_report import DEFAULT_DATA, Truth, dead_reckoning, run_configuration

from twinslam.compare.runner import load_recording, run_config
from twinslam.frontend.sources.mrclam import mrclam_robots, read_mrclam
from twinslam.frontend.types import FloatArray


def estimate(
    data: Path, robot: int, association: str, calibration: dict[str, float], params: Path | None
) -> dict[str, float]:
    """The EKF's calibration estimate (its ``metrics.json`` diagnostics) after one pass."""
    config = run_configuration(
        data,
        robot,
        params,
        association={"policy": association},
        backends=["ekf"],
        batch=False,
        ekf={"odometry_calibration": calibration},
    )
    result = run_config(config, recording=load_recording(config), progress=False)
    run_ = result.estimators["ekf"]
    if run_.error is not None:
        raise RuntimeError(f"ekf failed on {data.name} robot {robot}: {run_.error}")
    return dict(run_.diagnostics)


def path_length(xy: FloatArray) -> float:
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


def vicon_reference(
    data: Path, robot: int, params: Path | None, window_s: float, sample_s: float
) -> tuple[float, float] | None:
    """``(k, b)`` of the robot's velocity odometry against Vicon (module docstring), or
    ``None`` without robot ground truth."""
    rec = read_mrclam(data, robot)
    span = rec.metadata["truth_span_ns"]
    if span is None:
        return None
    config = run_configuration(data, robot, params)
    assert config.noise.velocity is not None
    dead = dead_reckoning(rec, config.noise.velocity)
    odom_ns = np.array([p.stamp_ns for p in dead], dtype=np.int64)
    odom = np.array([[p.pose.x, p.pose.y, p.pose.theta] for p in dead])
    odom[:, 2] = np.unwrap(odom[:, 2])
    truth = Truth.of(rec)
    lo, hi = span
    step_ns = round(sample_s * 1e9)
    per = round(window_s / sample_s)
    stamps = np.arange(lo, hi, step_ns, dtype=np.int64)
    t0 = odom_ns[0]
    at = (stamps - t0).astype(np.float64)
    o = np.column_stack([np.interp(at, (odom_ns - t0).astype(np.float64), odom[:, i])
                         for i in range(3)])
    t = truth.at(stamps)
    num = den = turn = time_s = 0.0
    for a in range(0, len(stamps) - per, per):
        w = slice(a, a + per + 1)
        d_o, d_t = path_length(o[w, :2]), path_length(t[w, :2])
        num += d_t * d_o
        den += d_o * d_o
        turn += (o[a + per, 2] - o[a, 2]) - (t[a + per, 2] - t[a, 2])
        time_s += window_s
    return num / den - 1.0, turn / time_s


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", default=[DEFAULT_DATA])
    parser.add_argument("--robots", type=int, nargs="*", default=None)
    parser.add_argument("--association", default="known")
    parser.add_argument("--scale-std", type=float, default=0.05)
    parser.add_argument("--bias-std", type=float, default=0.02)
    parser.add_argument("--params", type=Path, default=None)
    parser.add_argument("--window-s", type=float, default=10.0)
    parser.add_argument("--sample-s", type=float, default=0.5)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    calibration = {"scale_std": args.scale_std, "turn_rate_bias_std": args.bias_std}
    print(f"EKF odometry calibration, prior {calibration}, association {args.association}")
    print(f"{'dataset':16s} {'robot':>5s} {'k':>8s} {'std k':>7s} {'b rad/s':>9s} "
          f"{'std b':>7s} {'Vicon k':>8s} {'Vicon b':>9s}")
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(args.workers, mp_context=spawn, max_tasks_per_child=1) as pool:
        jobs = [
            (data, n, pool.submit(estimate, data, n, args.association, calibration, args.params))
            for data in args.data
            for n in (args.robots or mrclam_robots(data))
        ]
        for data, n, future in jobs:
            d = future.result()
            ref = vicon_reference(data, n, args.params, args.window_s, args.sample_s)
            vk, vb = ("-", "-") if ref is None else (f"{ref[0]:+.4f}", f"{ref[1]:+.5f}")
            print(
                f"{data.name:16s} {n:5d} {d['odometry_scale']:+8.4f} "
                f"{d['odometry_scale_std']:7.4f} {d['turn_rate_bias_rad_s']:+9.5f} "
                f"{d['turn_rate_bias_std_rad_s']:7.5f} {vk:>8s} {vb:>9s}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

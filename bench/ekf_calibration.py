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
never a run's input): the velocity odometry (dead reckoning of the logged commands, re-stamped by
the configured ``conditioning.odometry_latency_s``) and Vicon, both sampled every ``--window-s``
seconds; their body-frame increments between samples give ``k`` by least squares of
``d_true = (1 + k) d_odom`` over the translations and ``b = sum(dtheta_odom - dtheta_true) /
T`` over the span (the model of :mod:`twinslam.frontend.odometry_calibration`).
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


def vicon_reference(
    data: Path, robot: int, params: Path | None, window_s: float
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
    # the logged commands lead the motion by the configured latency: compare like with like
    latency_ns = round(config.conditioning.odometry_latency_s * 1e9)
    odom_ns = np.array([p.stamp_ns for p in dead], dtype=np.int64) + latency_ns
    odom = np.array([[p.pose.x, p.pose.y, p.pose.theta] for p in dead])
    odom[:, 2] = np.unwrap(odom[:, 2])
    lo, hi = span
    stamps = np.arange(max(lo, int(odom_ns[0])), hi, round(window_s * 1e9), dtype=np.int64)
    t0 = odom_ns[0]
    at = (stamps - t0).astype(np.float64)
    o = np.column_stack(
        [np.interp(at, (odom_ns - t0).astype(np.float64), odom[:, i]) for i in range(3)]
    )
    t = Truth.of(rec).at(stamps)
    d_o, d_t = body_increments(o), body_increments(t)
    k = float(np.sum(d_t[:, :2] * d_o[:, :2]) / np.sum(d_o[:, :2] ** 2)) - 1.0
    b = float(np.sum(d_o[:, 2] - d_t[:, 2])) / (window_s * len(d_o))
    return k, b


def body_increments(xyt: FloatArray) -> FloatArray:
    """``(dx, dy, dtheta)`` between consecutive poses, the translation in the frame of the
    first pose of each pair (headings unwrapped)."""
    d = np.diff(xyt, axis=0)
    c, s = np.cos(xyt[:-1, 2]), np.sin(xyt[:-1, 2])
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", default=[DEFAULT_DATA])
    parser.add_argument("--robots", type=int, nargs="*", default=None)
    parser.add_argument("--association", default="known")
    parser.add_argument("--scale-std", type=float, default=0.05)
    parser.add_argument("--bias-std", type=float, default=0.02)
    parser.add_argument("--params", type=Path, default=None)
    parser.add_argument("--window-s", type=float, default=1.0)
    parser.add_argument(
        "--reference-only", action="store_true", help="the Vicon reference alone, no EKF pass"
    )
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    calibration = {"scale_std": args.scale_std, "turn_rate_bias_std": args.bias_std}
    print(f"EKF odometry calibration, prior {calibration}, association {args.association}")
    print(f"{'dataset':16s} {'robot':>5s} {'k':>8s} {'std k':>7s} {'b rad/s':>9s} "
          f"{'std b':>7s} {'Vicon k':>8s} {'Vicon b':>9s}")
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(args.workers, mp_context=spawn, max_tasks_per_child=1) as pool:
        jobs = [
            (
                data,
                n,
                None if args.reference_only
                else pool.submit(estimate, data, n, args.association, calibration, args.params),
            )
            for data in args.data
            for n in (args.robots or mrclam_robots(data))
        ]
        for data, n, future in jobs:
            ref = vicon_reference(data, n, args.params, args.window_s)
            vk, vb = ("-", "-") if ref is None else (f"{ref[0]:+.4f}", f"{ref[1]:+.5f}")
            if future is None:
                est = f"{'-':>8s} {'-':>7s} {'-':>9s} {'-':>7s}"
            else:
                d = future.result()
                est = (
                    f"{d['odometry_scale']:+8.4f} {d['odometry_scale_std']:7.4f} "
                    f"{d['turn_rate_bias_rad_s']:+9.5f} {d['turn_rate_bias_std_rad_s']:7.5f}"
                )
            print(f"{data.name:16s} {n:5d} {est} {vk:>8s} {vb:>9s}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

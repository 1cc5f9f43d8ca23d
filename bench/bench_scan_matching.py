"""Scan-matching odometry on the simulator's scans: drift per distance and ms per scan.

Runs :class:`twinslam.frontend.scan_matching.ScanOdometry` on the 360-beam, 1 cm-noise scans of
the shipped worlds (seeds given on the command line) and prints, per run, the path length of the
truth, the final position error of the composed lidar increments as a percentage of it, the
failed matches and the time per scan.

    .venv/bin/python bench/bench_scan_matching.py [--seeds 0 1 2] [--world landmark_field]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from twinslam.frontend.scan_matching import ScanMatchConfig, ScanOdometry
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import ScanSample
from twinslam.sim.run import simulate


def run(world: str, seed: int, duration_s: float | None) -> dict[str, float]:
    rec = simulate(world, seed, duration_s=duration_s)
    scans = rec.of_type(ScanSample)
    truth = rec.truth()
    t_ns = np.array([s.stamp_ns for s in truth])
    mount = rec.robot.lidar_mount

    def lidar_pose(stamp: int) -> Pose2:
        k = int(np.searchsorted(t_ns, stamp))
        return truth[min(k, len(truth) - 1)].pose @ mount

    odo = ScanOdometry(ScanMatchConfig())
    pose = lidar_pose(scans[0].stamp_ns)
    length = 0.0
    prev_true = pose
    started = time.perf_counter()
    for scan in scans:
        out = odo.step(scan)
        if out is not None:
            pose = pose @ out[0]
        true = lidar_pose(scan.stamp_ns)
        length += prev_true.distance_to(true)
        prev_true = true
    elapsed = time.perf_counter() - started
    err = pose.distance_to(prev_true)
    return {
        "length_m": length,
        "final_error_m": err,
        "drift_percent": 100.0 * err / max(length, 1e-9),
        "heading_error_deg": math.degrees(abs(wrap_angle(pose.theta - prev_true.theta))),
        "failed": float(sum(odo.failures.values())),
        "ms_per_scan": 1e3 * elapsed / len(scans),
        "scans": float(len(scans)),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--world", default="landmark_field")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--duration", type=float, default=None)
    a = ap.parse_args()
    for seed in a.seeds:
        m = run(a.world, seed, a.duration)
        print(
            f"{a.world} seed {seed}: {m['scans']:.0f} scans, path {m['length_m']:.2f} m, "
            f"final error {m['final_error_m']:.3f} m = {m['drift_percent']:.2f} % of distance, "
            f"heading {m['heading_error_deg']:.2f} deg, failed {m['failed']:.0f}, "
            f"{m['ms_per_scan']:.2f} ms/scan"
        )


if __name__ == "__main__":
    main()

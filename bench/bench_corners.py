"""Corner and door-edge detection on simulated scans: precision, recall, accuracy, NEES, time.

For every scan of a simulated run (1 cm range noise by default) the detector
(:class:`twinslam.frontend.corners.CornerDetector`) runs with each segmenter (split-and-merge,
iterative Hough).  A detection placed with the true pose is right when a true feature of its
kind (:func:`twinslam.sim.features.wall_features`) lies within ``--gate`` metres.  A true
feature is *visible* when it is within ``--visible-range`` of the lidar, inside the field of
view, and the ray to it is not blocked short of it by a wall.  Printed per segmenter:
precision (right / detections), recall (visible features detected / visible), RMS position
error of the right detections, mean NEES of their (range, bearing) errors against the
detector's covariance (2 for a covariance that matches the real error), and milliseconds per
scan for segments + features.

    .venv/bin/python bench/bench_corners.py --world corridor --seeds 1 2 --duration 120
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from twinslam.frontend.corners import CornerConfig, CornerDetector
from twinslam.frontend.lines import LineConfig
from twinslam.frontend.se2 import wrap_angles
from twinslam.frontend.types import ScanSample, TruthSample
from twinslam.sim.run import simulate
from twinslam.sim.scenario import SimNoise, load_scenario
from twinslam.sim.world import WorldGeometry


def visible(
    geometry: WorldGeometry,
    origin: np.ndarray,
    heading: float,
    scan: ScanSample,
    points: np.ndarray,
    max_range_m: float,
) -> np.ndarray:
    """Which true features are in view: in range, in the field of view, not occluded."""
    d = np.hypot(*(points - origin).T)
    ang = np.arctan2(points[:, 1] - origin[1], points[:, 0] - origin[0])
    n = len(scan.ranges)
    fov = abs(scan.angle_increment) * n
    rel = (wrap_angles(ang - heading - scan.angle_min)) % (2 * math.pi)
    in_fov = rel <= fov if fov < 2 * math.pi - 1e-6 else np.ones(len(points), dtype=bool)
    hit = geometry.cast_rays(np.repeat(origin[None, :], len(points), axis=0), ang)
    return (d <= max_range_m) & in_fov & (hit >= d - 0.02)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", default="corridor")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--gate", type=float, default=0.1, help="right detection within [m]")
    ap.add_argument("--visible-range", type=float, default=3.5, help="recall counted within [m]")
    ap.add_argument("--range-std", type=float, default=0.01, help="lidar range noise [m]")
    args = ap.parse_args()

    scenario = load_scenario(args.world)
    noise = replace(SimNoise(), lidar_range_std_m=args.range_std)
    geometry = WorldGeometry(scenario.world)
    for segmenter in ("split_merge", "hough"):
        det_n = right = seen = found = 0
        sq: list[float] = []
        nees: list[float] = []
        elapsed = 0.0
        scans = 0
        for seed in args.seeds:
            rec = simulate(scenario, seed, noise=noise, duration_s=args.duration)
            assert rec.true_features is not None
            truth = {s.stamp_ns: s.pose for s in rec.of_type(TruthSample)}
            feats = rec.true_features
            detector = CornerDetector(
                CornerConfig(segmenter=segmenter), LineConfig(), rec.robot
            )
            mount = rec.robot.lidar_mount
            for scan in rec.of_type(ScanSample):
                t0 = time.perf_counter()
                obs = detector.detect(scan).observations
                elapsed += time.perf_counter() - t0
                scans += 1
                pose = truth[scan.stamp_ns]
                lidar = pose @ mount
                vis = visible(geometry, lidar.translation, lidar.theta, scan,
                              feats.positions, args.visible_range)
                kinds = obs.kind_array()
                pts = pose.apply(obs.points()) if len(obs) else np.zeros((0, 2))
                hit_true: set[int] = set()
                for i in range(len(obs)):
                    same = np.flatnonzero(feats.kind_array() == kinds[i])
                    if len(same) == 0:
                        continue
                    d = np.hypot(*(feats.positions[same] - pts[i]).T)
                    j = int(same[int(np.argmin(d))])
                    det_n += 1
                    if float(np.min(d)) <= args.gate:
                        right += 1
                        hit_true.add(j)
                        sq.append(float(np.min(d)) ** 2)
                        local = pose.inverse().apply(feats.positions[j])
                        z = np.array([obs.range_m[i], obs.bearing_rad[i]])
                        h = np.array([np.hypot(*local), math.atan2(local[1], local[0])])
                        y = z - h
                        y[1] = float(wrap_angles(np.array([y[1]]))[0])
                        nees.append(float(y @ np.linalg.solve(obs.cov[i], y)))
                seen += int(vis.sum())
                found += sum(1 for j in np.flatnonzero(vis) if j in hit_true)
        precision = right / det_n if det_n else math.nan
        recall = found / seen if seen else math.nan
        rms = math.sqrt(float(np.mean(sq))) if sq else math.nan
        print(
            f"{segmenter:12s} scans {scans:5d}  detections {det_n:6d}  "
            f"precision {100 * precision:6.2f} %  recall {100 * recall:6.2f} % "
            f"(of {seen} visible within {args.visible_range} m)  RMS {1e3 * rms:6.1f} mm  "
            f"NEES mean {np.mean(nees):6.2f} median {np.median(nees):5.2f}  "
            f"{1e3 * elapsed / max(scans, 1):6.3f} ms/scan"
        )


if __name__ == "__main__":
    main()

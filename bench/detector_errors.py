"""The lidar cylinder detector's errors against the simulator's truth, per sighting and shared
by successive sightings.

For every detection of a simulated run (matched to the nearest true cylinder in the robot's
base frame) the range and bearing errors are normalised by the detector's own standard
deviations (``z``).  Calibrated, independent errors give a mean ``z^2`` of 1 per sighting; the
weighted mean error of one cylinder's sightings within a block of ``--block`` seconds,
normalised by its standard deviation ``1 / sqrt(sum 1 / sigma^2)``, then also has a mean square
of 1.  An error that successive sightings share (a bias of the fit that holds while the geometry
changes slowly) leaves the single-sighting figure near 1 but makes the block figure grow with
the number of sightings in a block: a filter that fuses them as independent becomes
over-confident.  Blocks are also split by how many beam increments the cylinder subtends.

    python bench/detector_errors.py --seeds 1000 1001 1002 1003 [--prior-fit] [--min-points 6]
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict

import numpy as np

from twinslam.frontend.cylinder_config import DetectorConfig
from twinslam.frontend.cylinders import CylinderDetector
from twinslam.frontend.se2 import wrap_angle
from twinslam.frontend.types import FloatArray, ScanSample, TruthSample
from twinslam.sim.run import simulate

#: columns of one sighting: seed, time [s], cylinder, subtended beams, range z, bearing z,
#: 1 / sigma_range^2, 1 / sigma_bearing^2, range error [m], bearing error [rad]
COLUMNS = 10


def sightings(world: str, seed: int, config: DetectorConfig) -> FloatArray:
    """One row per detection of the run (see :data:`COLUMNS`)."""
    rec = simulate(world, seed)
    if rec.true_landmarks is None:
        raise SystemExit(f"{world}: no true landmarks")
    detector = CylinderDetector(config, rec.robot)
    truth = {s.stamp_ns: s.pose for s in rec.samples if isinstance(s, TruthSample)}
    centres = rec.true_landmarks.positions
    radii = rec.true_landmarks.radii_m
    rows: list[list[float]] = []
    for scan in rec.samples:
        if not isinstance(scan, ScanSample) or scan.stamp_ns not in truth:
            continue
        pose = truth[scan.stamp_ns]
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        rel = centres - np.array([pose.x, pose.y])
        bx = c * rel[:, 0] + s * rel[:, 1]
        by = -s * rel[:, 0] + c * rel[:, 1]
        obs = detector.detect(scan).observations
        inc = abs(scan.angle_increment)
        for k in range(len(obs.range_m)):
            px = obs.range_m[k] * math.cos(obs.bearing_rad[k])
            py = obs.range_m[k] * math.sin(obs.bearing_rad[k])
            j = int(np.argmin(np.hypot(bx - px, by - py)))
            dist = math.hypot(bx[j], by[j])
            er = obs.range_m[k] - dist
            eb = wrap_angle(obs.bearing_rad[k] - math.atan2(by[j], bx[j]))
            vr, vb = obs.cov[k, 0, 0], obs.cov[k, 1, 1]
            beams = 2.0 * math.asin(min(radii[j] / dist, 1.0)) / inc
            rows.append(
                [
                    seed,
                    scan.stamp_ns * 1e-9,
                    j,
                    beams,
                    er / math.sqrt(vr),
                    eb / math.sqrt(vb),
                    1.0 / vr,
                    1.0 / vb,
                    er,
                    eb,
                ]
            )
    return np.array(rows, dtype=np.float64).reshape(-1, COLUMNS)


def blocks(rows: FloatArray, block_s: float) -> FloatArray:
    """Per (seed, cylinder, time block) of at least 3 sightings: mean subtended beams, sightings,
    and the normalised weighted mean range and bearing errors."""
    groups: dict[tuple[int, int, int], list[int]] = defaultdict(list)
    for i, row in enumerate(rows):
        groups[(int(row[0]), int(row[2]), int(row[1] // block_s))].append(i)
    out = []
    for idx in groups.values():
        if len(idx) < 3:
            continue
        g = rows[idx]
        zr = np.sum(g[:, 8] * g[:, 6]) / math.sqrt(np.sum(g[:, 6]))
        zb = np.sum(g[:, 9] * g[:, 7]) / math.sqrt(np.sum(g[:, 7]))
        out.append([float(np.mean(g[:, 3])), len(idx), zr, zb])
    return np.array(out, dtype=np.float64).reshape(-1, 4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="landmark_field")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1000, 1001, 1002, 1003])
    parser.add_argument("--block", type=float, default=4.0, help="block length [s]")
    parser.add_argument("--prior-fit", action="store_true", help="detector.radius_prior_fit true")
    parser.add_argument(
        "--min-points", type=int, default=DetectorConfig().min_points, help="detector.min_points"
    )
    a = parser.parse_args()
    config = DetectorConfig(radius_prior_fit=a.prior_fit, min_points=a.min_points)
    rows = np.concatenate([sightings(a.world, s, config) for s in a.seeds])
    b = blocks(rows, a.block)
    print(
        f"{a.world}, seeds {a.seeds}, radius_prior_fit {config.radius_prior_fit}, "
        f"min_points {config.min_points}"
    )
    print(
        f"sightings {len(rows)}: mean z^2 range {np.mean(rows[:, 4] ** 2):.2f}, "
        f"bearing {np.mean(rows[:, 5] ** 2):.2f}; mean range error "
        f"{1000 * np.mean(rows[:, 8]):+.2f} mm"
    )
    print(
        f"{a.block:g} s blocks {len(b)}: mean z^2 range {np.mean(b[:, 2] ** 2):.2f}, "
        f"bearing {np.mean(b[:, 3] ** 2):.2f}"
    )
    print("subtended beams | blocks | sightings/block | range z^2 | mean range z")
    for lo, hi in ((3, 4), (4, 5), (5, 7), (7, 10), (10, 1000)):
        s = (b[:, 0] >= lo) & (b[:, 0] < hi)
        if s.any():
            print(
                f"{lo}-{hi if hi < 1000 else ''} | {int(s.sum())} | {np.mean(b[s, 1]):.1f} | "
                f"{np.mean(b[s, 2] ** 2):.2f} | {np.mean(b[s, 2]):+.2f}"
            )


if __name__ == "__main__":
    main()

"""Cylinder detector benchmark: time per 360-beam scan, and recall / precision / centre error
over whole simulated runs of the ``landmark_field`` world.

Definitions (per scan, ground truth from the simulator):
- eligible: a cylinder whose centre is within 3 m of the lidar and that is the nearest hit of
  at least 4 beams with a valid range; recall = eligible cylinders with a detection within
  0.1 m of the centre / eligible.
- precision = detections within 0.1 m of some cylinder's centre / all detections (a wall,
  corner or arena-edge detection counts against it).
- unoccluded recall: the same over eligible cylinders that no nearer object hides in part
  (the detector drops partial arcs on purpose: their centres are biased).
- centre error: RMS distance of the matched detections from the true centres.
- NEES: mean of ``y^T R^-1 y`` over matched detections, ``y`` the range-bearing error and ``R``
  the detector's covariance (2 is exact calibration).

Run: ``python bench/bench_detector.py``.  Figures go to stdout.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, replace

import numpy as np

from twinslam.compare.metrics import batch_nees
from twinslam.frontend.cylinder_config import DetectorConfig
from twinslam.frontend.cylinders import CylinderDetector
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import FloatArray, Recording, ScanSample, TruthSample
from twinslam.sim.run import simulate
from twinslam.sim.scenario import load_scenario
from twinslam.sim.world import WorldGeometry

ELIGIBLE_RANGE_M = 3.0
ELIGIBLE_BEAMS = 4
MATCH_M = 0.1


@dataclass(frozen=True)
class Figures:
    scans: int
    eligible: int
    found: int
    unoccluded: int
    unoccluded_found: int
    detections: int
    false: int
    centre_rms_m: float
    mean_nees: float

    @property
    def recall(self) -> float:
        return self.found / max(self.eligible, 1)

    @property
    def unoccluded_recall(self) -> float:
        return self.unoccluded_found / max(self.unoccluded, 1)

    @property
    def precision(self) -> float:
        return (self.detections - self.false) / max(self.detections, 1)


def _truth_at(truth: list[TruthSample], stamp_ns: int) -> Pose2:
    stamps = np.array([t.stamp_ns for t in truth])
    i = int(np.clip(np.searchsorted(stamps, stamp_ns), 0, len(truth) - 1))
    if truth[i].stamp_ns != stamp_ns and i > 0:
        # linear interpolation between the two neighbouring truth samples
        a, b = truth[i - 1], truth[i]
        f = (stamp_ns - a.stamp_ns) / (b.stamp_ns - a.stamp_ns)
        d = a.pose.between(b.pose)
        return a.pose @ Pose2(f * d.x, f * d.y, f * d.theta)
    return truth[i].pose


def evaluate(
    recording: Recording, detector: CylinderDetector, geometry: WorldGeometry, every: int = 1
) -> Figures:
    """Recall, precision and centre error of ``detector`` over the scans of ``recording``."""
    assert recording.true_landmarks is not None
    centres = recording.true_landmarks.positions
    truth = recording.truth()
    mount = recording.robot.lidar_mount
    eligible = found = detections = false = unoccluded = unoccluded_found = 0
    sq_errors: list[float] = []
    innovations: list[FloatArray] = []  # measured minus true (range, bearing) per detection
    covs: list[FloatArray] = []
    scans = recording.of_type(ScanSample)[::every]
    for scan in scans:
        base = _truth_at(truth, scan.stamp_ns)
        lidar = base @ mount
        det = detector.detect(scan)
        # which cylinder is the nearest hit of each valid beam
        angles = lidar.theta + scan.angles()
        dirs = np.column_stack([np.cos(angles), np.sin(angles)])
        origins = np.broadcast_to(lidar.translation, dirs.shape).copy()
        t_cyl = geometry.cast_circles(origins, dirs)
        t_wall = geometry.cast_segments(origins, dirs).min(axis=1)
        nearest = np.argmin(t_cyl, axis=1)
        t_near = t_cyl[np.arange(len(dirs)), nearest]
        t_any = np.minimum(t_near, t_wall)
        valid = (t_near < t_wall) & (t_near >= scan.range_min) & (t_near <= scan.range_max)
        n_beams = len(dirs)
        beams = np.bincount(nearest[valid], minlength=len(centres))
        dist = np.hypot(*(centres - lidar.translation).T)
        is_eligible = (beams >= ELIGIBLE_BEAMS) & (dist <= ELIGIBLE_RANGE_M)
        world: FloatArray = base.apply(det.centers_base) if len(det) else np.zeros((0, 2))
        for j in np.flatnonzero(is_eligible).tolist():
            eligible += 1
            hit = len(world) > 0 and np.min(np.hypot(*(world - centres[j]).T)) < MATCH_M
            found += hit
            # occluded: a beam next to the cylinder's returns hits something nearer
            own = np.flatnonzero(valid & (nearest == j))
            beside = np.setdiff1d(np.concatenate([(own - 1) % n_beams, (own + 1) % n_beams]), own)
            if not (t_any[beside] < t_near[own].min() - 0.05).any():
                unoccluded += 1
                unoccluded_found += hit
        detections += len(world)
        for i, w in enumerate(world):
            d = np.hypot(*(centres - w).T)
            j = int(np.argmin(d))
            if d[j] >= MATCH_M:
                false += 1
                continue
            sq_errors.append(float(d[j] ** 2))
            true_base = base.inverse().apply(centres[j])
            y = np.array(
                [
                    det.observations.range_m[i] - math.hypot(*true_base),
                    wrap_angle(
                        float(det.observations.bearing_rad[i])
                        - math.atan2(true_base[1], true_base[0])
                    ),
                ]
            )
            innovations.append(y)
            covs.append(det.observations.cov[i])
    return Figures(
        len(scans),
        eligible,
        found,
        unoccluded,
        unoccluded_found,
        detections,
        false,
        math.sqrt(statistics.fmean(sq_errors)) if sq_errors else math.nan,
        statistics.fmean(batch_nees(np.array(innovations), np.array(covs)).tolist())
        if covs
        else math.nan,
    )


def time_per_scan(detector: CylinderDetector, scans: list[ScanSample]) -> float:
    """Median wall time [s] of one ``detect`` call over ``scans`` (after a warm-up pass)."""
    for scan in scans[:20]:
        detector.detect(scan)
    times = []
    for scan in scans:
        t0 = time.perf_counter()
        detector.detect(scan)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    scenario = load_scenario("landmark_field")
    geometry = WorldGeometry(scenario.world)
    config = DetectorConfig()
    seeds = (0, 1, 2)
    print("Cylinder detector on simulated landmark_field runs (default sim noise: 1 cm range)")
    print(f"config: {config}")
    rows = []
    recordings = [simulate(scenario, seed=s) for s in seeds]
    detector = CylinderDetector(config, recordings[0].robot)
    for seed, rec in zip(seeds, recordings, strict=True):
        rows.append((seed, evaluate(rec, detector, geometry)))
    header = (
        "seed  scans  eligible  recall   unoccluded recall  detections  precision  "
        "centre RMS [m]  NEES"
    )
    print(header)
    for seed, f in rows:
        print(
            f"{seed:>4}  {f.scans:>5}  {f.eligible:>8}  {f.recall:>7.2%}  "
            f"{f.unoccluded_recall:>8.2%} of {f.unoccluded:>5}  {f.detections:>10}  "
            f"{f.precision:>9.2%}  {f.centre_rms_m:>14.4f}  {f.mean_nees:>5.2f}"
        )
    print(
        "(unoccluded: no beam beside the cylinder's returns hits anything nearer; the detector "
        "drops partial arcs by design)"
    )
    drops: dict[str, int] = {}
    for rec in recordings:
        for scan in rec.of_type(ScanSample):
            for key, value in detector.detect(scan).dropped.as_dict().items():
                drops[key] = drops.get(key, 0) + value
    print("dropped over the three runs (beams, then clusters by first failed test):")
    print("  " + ", ".join(f"{k} {v}" for k, v in drops.items()))
    scans = [s for rec in recordings for s in rec.of_type(ScanSample)]
    median_s = time_per_scan(detector, scans)
    print(
        f"detect() median time per {len(scans[0].ranges)}-beam scan over {len(scans)} scans: "
        f"{median_s * 1e3:.3f} ms (target < 1 ms)"
    )
    free = CylinderDetector(replace(config, radius_from_beam_width=False), recordings[0].robot)
    f = evaluate(recordings[0], free, geometry)
    print(
        f"for comparison, centre and radius of the free Hyper fit (radius_from_beam_width=False), "
        f"seed {seeds[0]}: recall {f.recall:.2%}, precision {f.precision:.2%}, "
        f"centre RMS {f.centre_rms_m:.4f} m, NEES {f.mean_nees:.2f}, "
        f"{time_per_scan(free, scans) * 1e3:.3f} ms per scan"
    )


if __name__ == "__main__":
    main()

"""Scan-matching odometry by three registrations on the simulator's scans, against its truth.

- ``icp``: :class:`twinslam.frontend.scan_matching.ScanOdometry` (point-to-line ICP on scipy's
  cKDTree, keyframed);
- ``small_gicp``: ``small_gicp.align`` (GICP) of each scan to the same keyframes, the planar
  points lifted to three layers ``z = -0.1, 0, 0.1`` m so that walls are surfaces;
- ``kiss_icp``: ``kiss_icp.KissICP`` with its own local map, the points at ``z = 0``.

For every method and seed it prints the final position error of the composed lidar motion as a
percentage of the true path length and the time per scan::

    .venv/bin/pip install small_gicp kiss-icp
    .venv/bin/python bench/bench_scan_libraries.py [--seeds 0 1 3] [--duration 80]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np

from twinslam.frontend.scan_matching import ScanMatchConfig, ScanOdometry, scan_points
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import FloatArray, ScanSample
from twinslam.sim.run import simulate

Step = Callable[[ScanSample], Pose2]  # the lidar's pose relative to the first scan


def _icp() -> Step:
    odo = ScanOdometry(ScanMatchConfig())
    pose = [Pose2.identity()]

    def step(scan: ScanSample) -> Pose2:
        out = odo.step(scan)
        if out is not None:
            pose[0] = pose[0] @ out[0]
        return pose[0]

    return step


def _lift(points: FloatArray, layers: tuple[float, ...]) -> FloatArray:
    out: FloatArray = np.vstack(
        [np.column_stack((points, np.full(len(points), z))) for z in layers]
    )
    return out


def _planar(t: FloatArray) -> Pose2:
    return Pose2(float(t[0, 3]), float(t[1, 3]), math.atan2(t[1, 0], t[0, 0]))


def _matrix(p: Pose2) -> FloatArray:
    c, s = math.cos(p.theta), math.sin(p.theta)
    m: FloatArray = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[0, 3], m[1, 3] = p.x, p.y
    return m


def _small_gicp() -> Step:
    import small_gicp

    cfg = ScanMatchConfig()
    state: dict[str, object] = {
        "key": None,
        "key_pose": Pose2.identity(),
        "rel": Pose2.identity(),
        "inc": Pose2.identity(),
    }

    def step(scan: ScanSample) -> Pose2:
        pts = _lift(scan_points(scan), (-0.1, 0.0, 0.1))
        key = state["key"]
        key_pose, rel, inc = state["key_pose"], state["rel"], state["inc"]
        assert isinstance(key_pose, Pose2)
        assert isinstance(rel, Pose2)
        assert isinstance(inc, Pose2)
        if key is None:
            state["key"] = pts
            return key_pose
        guess = rel @ inc
        res = small_gicp.align(
            key,
            pts,
            _matrix(guess),
            registration_type="GICP",
            downsampling_resolution=0.02,
            max_correspondence_distance=0.3,
            num_threads=1,
        )
        new_rel = _planar(np.asarray(res.T_target_source))
        state["inc"] = rel.inverse() @ new_rel
        pose = key_pose @ new_rel
        if (
            math.hypot(new_rel.x, new_rel.y) > cfg.keyframe_distance_m
            or abs(new_rel.theta) > cfg.keyframe_rotation_rad
        ):
            state["key"], state["key_pose"], state["rel"] = pts, pose, Pose2.identity()
        else:
            state["rel"] = new_rel
        return pose

    return step


def _kiss_icp(max_range_m: float) -> Step:
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    config = KISSConfig()
    config.data.max_range = max_range_m
    config.data.min_range = 0.0
    config.data.deskew = False
    config.mapping.voxel_size = 0.05
    config.adaptive_threshold.initial_threshold = 0.3
    config.adaptive_threshold.min_motion_th = 0.01
    kiss = KissICP(config)

    def step(scan: ScanSample) -> Pose2:
        pts = _lift(scan_points(scan), (0.0,))
        kiss.register_frame(pts, np.zeros(len(pts)))
        return _planar(np.asarray(kiss.last_pose))

    return step


def run(method: str, seed: int, duration_s: float | None) -> tuple[float, float, float]:
    rec = simulate("landmark_field", seed, duration_s=duration_s)
    scans = rec.of_type(ScanSample)
    truth = rec.truth()
    t_ns = np.array([s.stamp_ns for s in truth])
    mount = rec.robot.lidar_mount

    def lidar(stamp: int) -> Pose2:
        return truth[min(int(np.searchsorted(t_ns, stamp)), len(truth) - 1)].pose @ mount

    if method == "icp":
        step = _icp()
    elif method == "small_gicp":
        step = _small_gicp()
    else:
        step = _kiss_icp(scans[0].range_max)
    start = lidar(scans[0].stamp_ns)
    length, prev, pose = 0.0, start, start
    elapsed = 0.0
    for scan in scans:
        t0 = time.perf_counter()
        pose = start @ step(scan)
        elapsed += time.perf_counter() - t0
        true = lidar(scan.stamp_ns)
        length += prev.distance_to(true)
        prev = true
    heading = math.degrees(abs(wrap_angle(pose.theta - prev.theta)))
    return 100.0 * pose.distance_to(prev) / length, heading, 1e3 * elapsed / len(scans)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 3])
    ap.add_argument("--duration", type=float, default=80.0)
    ap.add_argument("--methods", nargs="+", default=["icp", "small_gicp", "kiss_icp"])
    a = ap.parse_args()
    for method in a.methods:
        for seed in a.seeds:
            drift, heading, ms = run(method, seed, a.duration)
            print(
                f"{method:<10} seed {seed}: drift {drift:.2f} % of distance, heading "
                f"{heading:.2f} deg, {ms:.2f} ms/scan"
            )


if __name__ == "__main__":
    main()

"""Corner and door-edge detection on simulated scans: precision, recall, accuracy, NEES, time.

For every scan of a simulated run (1 cm range noise by default) the detector
(:class:`twinslam.frontend.corners.CornerDetector`) runs with each segmenter (split-and-merge,
iterative Hough) on the same scans.  A detection placed with the true pose is right when a true
feature of its kind (:func:`twinslam.sim.features.wall_features`) lies within ``--gate``
metres.  A true feature is *visible* in a scan when it is within ``--visible-range`` of the
lidar and its walls (both for a corner, one for a door edge) are each hit by a run of
consecutive beams, within the scanner's range, that reaches to within half of
``LineConfig.corner_gap_m`` of the vertex and has at least ``LineConfig.min_points`` beams within
``--near`` metres of it: the walls seen up to the vertex, enough for segments to be fitted and
to meet there.
Printed per segmenter: precision (right / detections), recall (visible features detected /
visible), RMS position error of the right detections, the NEES of their (range, bearing)
errors against the detector's covariance (the share inside the 95 % band of chi-square with 2
degrees of freedom, and per kind its mean and median) and the CPU time per scan
(``time.process_time``) of the segments and of the features from them, the least of
``--repeat`` passes over the scans; the load average before and after says how busy the
machine was (the CPU time of a process still grows when others compete for the caches).

    .venv/bin/python bench/bench_corners.py --world corridor --seeds 2 3 --duration 120
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import chi2

from twinslam.frontend.corners import CornerConfig, CornerDetector, Segmenter
from twinslam.frontend.landmarks import LandmarkKind
from twinslam.frontend.lines import LineConfig
from twinslam.frontend.se2 import Pose2, wrap_angles
from twinslam.frontend.types import Observations, ScanSample, TruthSample
from twinslam.sim.run import simulate
from twinslam.sim.scenario import SimNoise, load_scenario
from twinslam.sim.world import WorldGeometry


def wall_hits(
    geometry: WorldGeometry, origin: np.ndarray, angles: np.ndarray, range_max_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """For each beam, the wall it hits first within the scanner's reach (-1: a cylinder, or
    nothing within ``range_max_m``) and the hit point."""
    u = np.column_stack([np.cos(angles), np.sin(angles)])
    o = np.repeat(origin[None, :], len(angles), axis=0)
    t = geometry.cast_segments(o, u)
    wall = np.argmin(t, axis=1)
    best = t[np.arange(len(angles)), wall]
    if len(geometry.radii):
        best_c = geometry.cast_circles(o, u).min(axis=1)
        wall = np.where(best_c < best, -1, wall)
    wall = np.where(np.isfinite(best) & (best <= range_max_m), wall, -1)
    return wall, o + np.where(np.isfinite(best), best, 0.0)[:, None] * u


def _seen_to(on_wall: np.ndarray, dist: np.ndarray, *, near_m: float, reach_m: float,
             min_beams: int) -> bool:
    """Whether consecutive beams (in scan order) hit one wall from within ``reach_m`` of the
    vertex, at least ``min_beams`` of them within ``near_m``."""
    idx = np.flatnonzero(on_wall & (dist <= near_m))
    if len(idx) < min_beams or float(dist[idx].min()) > reach_m:
        return False
    start = int(idx[np.argmin(dist[idx])])
    run = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    return any(start in r and len(r) >= min_beams for r in run)


def visible(
    geometry: WorldGeometry,
    origin: np.ndarray,
    angles: np.ndarray,
    features: np.ndarray,
    kinds: np.ndarray,
    *,
    max_range_m: float,
    min_beams: int,
    near_m: float,
    range_max_m: float,
    reach_m: float,
) -> np.ndarray:
    """Which true features this scan could show: within ``max_range_m``, and each wall that
    ends at a corner (one of the walls at a door edge) hit by at least ``min_beams`` of the
    scan's beams within ``near_m`` of the vertex (what a segment needs to be fitted)."""
    wall, hit = wall_hits(geometry, origin, angles, range_max_m)
    seg = geometry.segments
    out = np.zeros(len(features), dtype=bool)
    for k, p in enumerate(features):
        if float(np.hypot(*(p - origin))) > max_range_m:
            continue
        ends = np.flatnonzero(
            (np.hypot(*(seg[:, 0] - p).T) < 1e-9) | (np.hypot(*(seg[:, 1] - p).T) < 1e-9)
        )
        dist = np.hypot(*(hit - p).T)
        seen = [_seen_to(wall == w, dist, near_m=near_m, reach_m=reach_m, min_beams=min_beams)
                for w in ends]
        need_all = kinds[k] == int(LandmarkKind.CORNER)
        out[k] = bool(seen) and (all(seen) if need_all else any(seen))
    return out


@dataclass
class Tally:
    """What one segmenter scored over the scans."""

    detections: int = 0
    right: int = 0
    seen: int = 0
    found: int = 0
    scans: int = 0
    sq: list[float] = field(default_factory=list)
    nees: dict[int, list[float]] = field(default_factory=dict)
    #: the CPU seconds of each timed pass over all scans, per stage
    segments_s: list[float] = field(default_factory=list)
    features_s: list[float] = field(default_factory=list)


def timed_pass(detector: CornerDetector, scans: list[ScanSample]) -> tuple[float, float]:
    """The CPU seconds (``time.process_time``) of segments and of features over ``scans``."""
    seg_s = feat_s = 0.0
    for scan in scans:
        t0 = time.process_time()
        segs = detector.segments(scan)
        t1 = time.process_time()
        detector.detect(scan, segs)
        t2 = time.process_time()
        seg_s += t1 - t0
        feat_s += t2 - t1
    return seg_s, feat_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", default="corridor")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--gate", type=float, default=0.1, help="right detection within [m]")
    ap.add_argument("--visible-range", type=float, default=3.5, help="recall counted within [m]")
    ap.add_argument("--range-std", type=float, default=0.01, help="lidar range noise [m]")
    ap.add_argument("--near", type=float, default=1.0,
                    help="a wall counts as seen near a vertex within this distance [m]")
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed passes over the scans; the least CPU time of them is printed")
    args = ap.parse_args()

    scenario = load_scenario(args.world)
    noise = replace(SimNoise(), lidar_range_std_m=args.range_std)
    geometry = WorldGeometry(scenario.world)
    lines = LineConfig()
    segmenters: tuple[Segmenter, ...] = ("split_merge", "hough")
    tallies = {name: Tally() for name in segmenters}
    load_before = os.getloadavg()
    for seed in args.seeds:
        rec = simulate(scenario, seed, noise=noise, duration_s=args.duration)
        assert rec.true_features is not None
        truth = {s.stamp_ns: s.pose for s in rec.of_type(TruthSample)}
        feats = rec.true_features
        feat_kinds = feats.kind_array()
        mount = rec.robot.lidar_mount
        scans = rec.of_type(ScanSample)
        vis_of = []
        for scan in scans:
            lidar = truth[scan.stamp_ns] @ mount
            vis_of.append(visible(geometry, lidar.translation, lidar.theta + scan.angles(),
                                  feats.positions, feat_kinds, max_range_m=args.visible_range,
                                  min_beams=lines.min_points, near_m=args.near,
                                  range_max_m=scan.range_max,
                                  reach_m=0.5 * lines.corner_gap_m))
        for segmenter in segmenters:
            tally = tallies[segmenter]
            detector = CornerDetector(CornerConfig(segmenter=segmenter), lines, rec.robot)
            passes = [timed_pass(detector, scans) for _ in range(max(args.repeat, 1))]
            tally.segments_s.append(min(p[0] for p in passes))
            tally.features_s.append(min(p[1] for p in passes))
            for scan, vis in zip(scans, vis_of, strict=True):
                score(tally, detector.detect(scan).observations, truth[scan.stamp_ns], vis,
                      feats.positions, feat_kinds, args.gate)
    load_after = os.getloadavg()
    print(f"{args.world}, seeds {' '.join(map(str, args.seeds))}, {args.duration:g} s each; "
          f"CPU time the least of {max(args.repeat, 1)} passes; load average (1, 5, 15 min) "
          f"{' '.join(f'{v:.2f}' for v in load_before)} before, "
          f"{' '.join(f'{v:.2f}' for v in load_after)} after, on {os.cpu_count()} CPUs")
    lo, hi = chi2.ppf([0.025, 0.975], 2)
    for segmenter, t in tallies.items():
        precision = t.right / t.detections if t.detections else math.nan
        recall = t.found / t.seen if t.seen else math.nan
        rms = math.sqrt(float(np.mean(t.sq))) if t.sq else math.nan
        every = np.concatenate([np.asarray(v) for v in t.nees.values()]) if t.nees else (
            np.zeros(0))
        inside_all = float(np.mean((every >= lo) & (every <= hi))) if len(every) else math.nan
        seg_ms = 1e3 * sum(t.segments_s) / max(t.scans, 1)
        feat_ms = 1e3 * sum(t.features_s) / max(t.scans, 1)
        print(
            f"{segmenter:12s} scans {t.scans:5d}  detections {t.detections:6d}  "
            f"precision {100 * precision:6.2f} %  recall {100 * recall:6.2f} % "
            f"(of {t.seen} visible within {args.visible_range} m)  RMS {1e3 * rms:6.1f} mm  "
            f"NEES {100 * inside_all:5.1f} % inside the 95 % band  "
            f"CPU/scan: segments {seg_ms:6.3f} ms + features {feat_ms:6.3f} ms = "
            f"{seg_ms + feat_ms:6.3f} ms"
        )
        for kind, values in sorted(t.nees.items()):
            v = np.asarray(values)
            inside = float(np.mean((v >= lo) & (v <= hi)))
            print(f"    {LandmarkKind(kind).label:10s} {len(v):6d} right, NEES mean "
                  f"{v.mean():6.2f} median {np.median(v):5.2f}, {100 * inside:5.1f} % inside "
                  f"the 95 % band [{lo:.3f}, {hi:.2f}] of chi-square(2) (below "
                  f"{100 * np.mean(v < lo):4.1f} %, above {100 * np.mean(v > hi):4.1f} %)")


def score(
    tally: Tally,
    obs: Observations,
    pose: Pose2,
    vis: np.ndarray,
    positions: np.ndarray,
    feat_kinds: np.ndarray,
    gate: float,
) -> None:
    """Add one scan's detections to ``tally``: each is right when a true feature of its kind
    lies within ``gate``; its NEES against the nearest one."""
    kinds = obs.kind_array()
    pts = pose.apply(obs.points()) if len(obs) else np.zeros((0, 2))
    hit_true: set[int] = set()
    for i in range(len(obs)):
        same = np.flatnonzero(feat_kinds == kinds[i])
        if len(same) == 0:
            continue
        d = np.hypot(*(positions[same] - pts[i]).T)
        j = int(same[int(np.argmin(d))])
        tally.detections += 1
        if float(np.min(d)) <= gate:
            tally.right += 1
            hit_true.add(j)
            tally.sq.append(float(np.min(d)) ** 2)
            local = pose.inverse().apply(positions[j])
            z = np.array([obs.range_m[i], obs.bearing_rad[i]])
            h = np.array([np.hypot(*local), math.atan2(local[1], local[0])])
            y = z - h
            y[1] = float(wrap_angles(np.array([y[1]]))[0])
            tally.nees.setdefault(int(kinds[i]), []).append(
                float(y @ np.linalg.solve(obs.cov[i], y)))
    tally.scans += 1
    tally.seen += int(vis.sum())
    tally.found += sum(1 for j in np.flatnonzero(vis) if j in hit_true)


if __name__ == "__main__":
    main()

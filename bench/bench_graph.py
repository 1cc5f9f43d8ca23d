"""Benchmark of the GTSAM graph back end (prints figures; not pass/fail).

1. iSAM2 time per keyframe update (``ISAM2.update`` + ``calculateEstimatePose2`` of the latest
   pose, timed together) and the whole ``GraphSlam.update`` (with association belief and
   validation) as the trajectory grows to 20,000 keyframes, with 10 landmarks in a 5 m square
   seen at the fake sensor's 1.5 m range (every pose sees the same few, as in
   ``landmark_field``) and 200 landmarks in a 40 m square seen at 3.5 m (sparse revisits); then
   batch Levenberg-Marquardt over the same graph (LM alone, and ``batch()`` with all marginals).
2. Median per-step update at 3,000 keyframes with 15 landmarks in a 5 m square (target < 5 ms),
   at 1.5 m sensor range and at 3.5 m (the dense case: every pose sees ~10 landmarks; there
   iSAM2's cost per step grows with the length of the run).
3. A whole 10-minute simulated TurtleBot3 run on ``landmark_field`` (encoders at 50 Hz, fake
   landmark sensor at 5 Hz, known association) processed by the graph alone: real-time factor
   (target >= 30x), next to the EKF on the same steps.
4. Default-noise accuracy on ``basic`` and ``landmark_field``: EKF, iSAM2 and batch final
   position error and trajectory RMSE, side by side.

``--quick`` runs reduced sizes (2,000 keyframes, a 2-minute run).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import replace

import gtsam
import numpy as np

from twinslam.compare.metrics import trajectory_errors
from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import KnownPolicy
from twinslam.frontend.backend import Backend
from twinslam.frontend.measurements import observations_from_landmarks
from twinslam.frontend.noise import RangeBearingNoise, WheelNoise
from twinslam.frontend.odometry import WheelOdometry
from twinslam.frontend.se2 import Pose2, wrap_angles
from twinslam.frontend.types import (
    LandmarkSample,
    Observations,
    OdometryStep,
    Recording,
    TrajectoryPoint,
    WheelSample,
    seconds,
)
from twinslam.graph.slam import GraphConfig, GraphSlam
from twinslam.sim.run import simulate
from twinslam.sim.scenario import load_scenario

KEYFRAME_PERIOD_NS = 200_000_000  # 5 Hz
SPEED_M_S = 0.15
ODOM_SIGMAS = np.array([0.002, 0.001, 0.004])  # per keyframe increment [m, m, rad]
RANGE_STD_M, BEARING_STD_RAD = 0.01, 0.01
SENSOR_RANGE_M = 3.5


# ------------------------------------------------------------------------------------------
# synthetic growth runs
# ------------------------------------------------------------------------------------------


def lissajous_path(n: int, half_size_m: float, step_m: float) -> list[Pose2]:
    """``n`` poses ``step_m`` apart along a Lissajous curve filling a square of side
    ``2 * half_size_m`` (it crosses and revisits itself), heading along the curve."""
    t = np.linspace(0.0, 2.0 * math.pi, 200_001)
    xy = 0.8 * half_size_m * np.column_stack([np.sin(3.0 * t), np.sin(2.0 * t + 0.5)])
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    want = (np.arange(n + 1) * step_m) % total
    x = np.interp(want, s, xy[:, 0])
    y = np.interp(want, s, xy[:, 1])
    heading = np.arctan2(np.gradient(y), np.gradient(x))
    return [Pose2(float(a), float(b), float(c)) for a, b, c in zip(x, y, heading, strict=True)]


def growth_run(
    n_keyframes: int,
    n_landmarks: int,
    half_size_m: float,
    seed: int,
    report_every: int,
    sensor_range_m: float = SENSOR_RANGE_M,
) -> tuple[GraphSlam, list[float], list[float]]:
    """Feed a GraphSlam one noisy odometry step and one observation batch per keyframe."""
    rng = np.random.default_rng(seed)
    path = lissajous_path(n_keyframes, half_size_m, SPEED_M_S * seconds(KEYFRAME_PERIOD_NS))
    landmarks = rng.uniform(-half_size_m, half_size_m, size=(n_landmarks, 2))
    step_cov = np.diag(ODOM_SIGMAS**2)
    slam = GraphSlam(
        GraphConfig(),
        initial_pose=path[0],
        initial_cov=np.diag([1e-6, 1e-6, 1e-6]),
        policy=KnownPolicy(),
    )
    isam_s: list[float] = []
    update_s: list[float] = []
    odom = path[0]
    for k in range(1, n_keyframes + 1):
        true_delta = path[k - 1].between(path[k])
        delta = Pose2.from_array(true_delta.as_array() + rng.normal(0.0, ODOM_SIGMAS))
        odom = odom @ delta
        stamp = k * KEYFRAME_PERIOD_NS
        slam.predict(OdometryStep(stamp, stamp - KEYFRAME_PERIOD_NS, delta, step_cov, odom))
        local = path[k].inverse().apply(landmarks)
        r = np.hypot(local[:, 0], local[:, 1])
        seen = np.flatnonzero((r < sensor_range_m) & (r > 0.2))
        b = np.arctan2(local[seen, 1], local[seen, 0])
        obs = Observations(
            stamp,
            r[seen] + rng.normal(0.0, RANGE_STD_M, len(seen)),
            wrap_angles(b + rng.normal(0.0, BEARING_STD_RAD, len(seen))),
            np.repeat(np.diag([RANGE_STD_M**2, BEARING_STD_RAD**2])[None], len(seen), axis=0),
            seen.astype(np.int64),
        )
        t0 = time.perf_counter()
        slam.update(obs)
        update_s.append(time.perf_counter() - t0)
        isam_s.append(slam.last_isam_s)
        if report_every and k % report_every == 0:
            lo = max(0, k - report_every)
            print(
                f"    {k:6d} keyframes: iSAM2 median {1e3 * np.median(isam_s[lo:]):7.2f} ms, "
                f"mean {1e3 * np.mean(isam_s[lo:]):7.2f} ms; GraphSlam.update median "
                f"{1e3 * np.median(update_s[lo:]):7.2f} ms ({slam.landmark_count} landmarks)",
                flush=True,
            )
    return slam, isam_s, update_s


def time_batch(slam: GraphSlam, isam_s: Sequence[float]) -> None:
    graph = slam.factor_graph()
    initial = slam._isam.calculateEstimate()  # the warm start batch() uses
    t0 = time.perf_counter()
    lm = gtsam.LevenbergMarquardtOptimizer(graph, initial, gtsam.LevenbergMarquardtParams())
    lm.optimize()
    t_lm = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = slam.batch()
    t_batch = time.perf_counter() - t0
    total = float(np.sum(isam_s))
    print(
        f"    batch LM alone {t_lm:6.2f} s ({lm.iterations()} iterations, warm-started); batch() "
        f"with every marginal {t_batch:6.2f} s; error {result.initial_error:.1f} -> "
        f"{result.final_error:.1f}"
    )
    print(
        f"    all iSAM2 updates of the run {total:6.2f} s; one batch LM = {t_lm / total:.3f} of "
        f"that, = {t_lm / float(np.median(isam_s[-500:])):.0f} late iSAM2 steps"
    )


# ------------------------------------------------------------------------------------------
# simulated runs through the front end
# ------------------------------------------------------------------------------------------


def feed(recording: Recording, backend: Backend) -> tuple[float, int]:
    """Stream a recording into one back end; returns its own time [s] and the step count."""
    odometry = WheelOdometry(
        recording.robot, WheelNoise(**recording.metadata["wheel_noise"]), recording.initial_pose
    )
    noise = RangeBearingNoise(**recording.metadata["landmark_noise"])
    spent = 0.0
    steps = 0
    for sample in recording.samples:
        if isinstance(sample, WheelSample):
            step = odometry.step(sample)
            if step is None:
                continue
            t0 = time.perf_counter()
            backend.predict(step)
            spent += time.perf_counter() - t0
            steps += 1
        elif isinstance(sample, LandmarkSample):
            obs = observations_from_landmarks(sample, noise)
            t0 = time.perf_counter()
            backend.update(obs)
            spent += time.perf_counter() - t0
    return spent, steps


def backends(recording: Recording) -> tuple[EkfSlam, GraphSlam]:
    cov = np.diag([1e-6, 1e-6, 1e-6])
    ekf = EkfSlam(
        EkfConfig(),
        initial_pose=recording.initial_pose,
        initial_cov=cov,
        policy=KnownPolicy(),
    )
    graph = GraphSlam(
        GraphConfig(),
        initial_pose=recording.initial_pose,
        initial_cov=cov,
        policy=KnownPolicy(),
    )
    return ekf, graph


def rmse(recording: Recording, trajectory: Sequence[TrajectoryPoint]) -> float:
    """ATE RMSE [m] against the simulator's ground truth, as ``twinslam run`` reports it."""
    errors = trajectory_errors(recording.truth(), trajectory)
    if errors is None or errors.ate_rmse_m is None:
        raise RuntimeError(f"{recording.name}: no estimated pose is at a ground-truth stamp")
    return errors.ate_rmse_m


def tb3_run(duration_s: float) -> None:
    sc = load_scenario("landmark_field")
    laps = math.ceil(duration_s / sc.duration_s) + 1
    command = replace(sc.command, waypoints=replace(sc.command.waypoints, laps=laps))
    recording = simulate(replace(sc, command=command, duration_s=duration_s), seed=0)
    span = seconds(recording.end_ns - recording.start_ns)
    ekf, graph = backends(recording)
    t_graph, steps = feed(recording, graph)
    t_ekf, _ = feed(recording, ekf)
    end = recording.truth()[-1].pose
    print(
        f"  {span:.0f} s TurtleBot3 run on landmark_field ({steps} odometry steps, "
        f"{graph.keyframe_count} keyframes, {graph.landmark_count} landmarks):"
    )
    print(
        f"    graph {t_graph:6.2f} s = {span / t_graph:6.1f}x real time (target >= 30x); "
        f"EKF {t_ekf:6.2f} s = {span / t_ekf:6.1f}x; graph/EKF time ratio {t_graph / t_ekf:.1f}"
    )
    t0 = time.perf_counter()
    graph.trajectory()
    t_traj = time.perf_counter() - t0
    print(
        f"    final position error: graph {graph.estimate().pose.distance_to(end):.4f} m, "
        f"EKF {ekf.estimate().pose.distance_to(end):.4f} m; full smoothed trajectory with "
        f"marginals {t_traj:.2f} s"
    )


def accuracy(world: str, seeds: Sequence[int]) -> None:
    print(f"  {world} (default noise, fake sensor, known association), per seed and mean:")
    names = ("ekf", "graph (iSAM2)", "graph batch")
    table: dict[str, list[tuple[float, float]]] = {n: [] for n in names}
    for seed in seeds:
        recording = simulate(world, seed=seed)
        ekf, graph = backends(recording)
        feed(recording, ekf)
        feed(recording, graph)
        batch = graph.batch()
        end = recording.truth()[-1].pose
        rows = [
            (ekf.estimate().pose, ekf.trajectory()),
            (graph.estimate().pose, graph.trajectory()),
            (batch.estimate.pose, batch.trajectory),
        ]
        for name, (pose, traj) in zip(names, rows, strict=True):
            table[name].append((pose.distance_to(end), rmse(recording, traj)))
    for name in names:
        final = np.array([v[0] for v in table[name]])
        ate = np.array([v[1] for v in table[name]])
        per_seed = " ".join(f"{1e3 * v:5.2f}" for v in ate)
        print(
            f"    {name:14s} final position error mean {1e3 * final.mean():6.2f} mm, trajectory "
            f"RMSE mean {1e3 * ate.mean():6.2f} mm (per seed: {per_seed})"
        )
    ekf_rmse = np.mean([v[1] for v in table["ekf"]])
    for name in names[1:]:
        ratio = np.mean([v[1] for v in table[name]]) / ekf_rmse
        print(f"    {name} / ekf trajectory RMSE: {ratio:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="reduced sizes")
    args = parser.parse_args()
    n_growth = 2_000 if args.quick else 20_000
    every = 500 if args.quick else 2_000

    print("== iSAM2 per keyframe as the trajectory grows (5 Hz keyframes, 0.15 m/s)")
    for n_landmarks, half, sensor_m in ((10, 2.5, 1.5), (200, 20.0, SENSOR_RANGE_M)):
        print(f"  {n_landmarks} landmarks in a {2 * half:.0f} m square, sensor {sensor_m} m:")
        slam, isam_s, _ = growth_run(n_growth, n_landmarks, half, 1, every, sensor_range_m=sensor_m)
        time_batch(slam, isam_s)

    print("== 3,000 keyframes with 15 landmarks in a 5 m square (target: median update < 5 ms)")
    for sensor_m in (1.5, SENSOR_RANGE_M):
        slam, isam_s, update_s = growth_run(3_000, 15, 2.5, 2, 0, sensor_range_m=sensor_m)
        seen = slam.factor_graph().size() / slam.keyframe_count - 1.0
        last = slice(-500, None)
        print(
            f"  sensor range {sensor_m} m (~{seen:.1f} observations per keyframe), last 500 "
            f"steps: iSAM2 update + latest pose median {1e3 * np.median(isam_s[last]):.2f} ms "
            f"(p95 {1e3 * np.percentile(isam_s[last], 95):.2f} ms); whole GraphSlam.update "
            f"median {1e3 * np.median(update_s[last]):.2f} ms"
        )

    print("== a whole TurtleBot3 run, the graph alone")
    tb3_run(120.0 if args.quick else 600.0)

    print("== default-noise accuracy, side by side")
    seeds = (1,) if args.quick else (1, 2, 3, 4)
    for world in ("basic", "landmark_field"):
        accuracy(world, seeds)


if __name__ == "__main__":
    main()

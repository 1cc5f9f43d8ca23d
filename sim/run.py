"""Run a scenario and record it: ``simulate(scenario, seed) -> Recording``.

Randomness: one ``numpy.random.default_rng(seed)``, from which independent child generators are
spawned for the motion (wheel-rate noise, slip), the lidar and the fake landmark sensor, so that
switching one sensor off or changing its noise leaves the other streams (and the path) as they
were.  A run is reproduced from ``metadata["sim"]`` and ``metadata["seed"]``
(``build(Scenario, metadata["sim"])``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from twinslam.frontend.config import to_dict
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import (
    LandmarkSample,
    Recording,
    Sample,
    ScanSample,
    TruthSample,
    WheelSample,
)
from twinslam.sim.events import events_to_metadata
from twinslam.sim.features import wall_features
from twinslam.sim.robot import Motion, simulate_motion
from twinslam.sim.scenario import Scenario, SimNoise, load_scenario
from twinslam.sim.sensors import simulate_landmarks, simulate_scans
from twinslam.sim.world import WorldGeometry

log = logging.getLogger(__name__)

#: Order of samples that share a stamp: encoders (predict) before sensors (update).
_KIND_ORDER: dict[type, int] = {
    WheelSample: 0,
    TruthSample: 1,
    LandmarkSample: 2,
    ScanSample: 3,
}


def simulate(
    scenario: Scenario | str | Path,
    seed: int = 0,
    *,
    noise: SimNoise | None = None,
    duration_s: float | None = None,
) -> Recording:
    """Simulate ``scenario`` (an object, a shipped world name or a YAML path).

    ``noise`` and ``duration_s`` override the scenario's.  The recording holds, time-ordered,
    :class:`WheelSample` (encoders), :class:`TruthSample` (``T_map_base``), :class:`ScanSample`
    (``base_scan`` frame) and :class:`LandmarkSample` (fake sensor, true ids); its metadata has
    ``world``, ``seed``, ``sim`` (the effective scenario as a dict), ``wheel_noise`` (the
    :class:`WheelNoise` matching the simulated slip), ``landmark_noise`` (the fake sensor's
    :class:`RangeBearingNoise`, ``None`` when it is exact), ``lidar_range_std_m`` and ``events``
    (the unmodelled events, :func:`twinslam.sim.events.events_to_metadata`); its
    ``true_features`` are the world's corners and door edges (:mod:`twinslam.sim.features`).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if noise is not None:
        sc = sc.with_noise(noise)
    if duration_s is not None:
        sc = sc.with_duration(duration_s)
    root = np.random.default_rng(seed)
    motion_rng, lidar_rng, landmark_rng = root.spawn(3)
    motion = simulate_motion(sc, motion_rng)
    if motion.collisions:
        log.info("%s: the robot was pushed out of obstacles on %d physics steps",
                 sc.name, motion.collisions)
    geometry = WorldGeometry(sc.world)
    samples: list[Sample] = []
    samples.extend(_wheel_samples(motion))
    samples.extend(_truth_samples(sc, motion))
    if sc.landmark_sensor.enabled:
        samples.extend(simulate_landmarks(sc, motion, geometry, landmark_rng))
    if sc.lidar.enabled:
        samples.extend(simulate_scans(sc, motion, geometry, lidar_rng))
    samples.sort(key=lambda s: (s.stamp_ns, _KIND_ORDER[type(s)]))
    cyl = sc.world.cylinders
    landmarks = TrueLandmarks(cyl.id_array(), cyl.centers(), cyl.radii())
    metadata: dict[str, Any] = {
        "world": sc.name,
        "seed": seed,
        "sim": to_dict(sc),
        "wheel_noise": to_dict(sc.noise.slip),
        "landmark_noise": None if sc.noise.landmark is None else to_dict(sc.noise.landmark),
        "lidar_range_std_m": sc.noise.lidar_range_std_m,
        "events": events_to_metadata(motion.events),
    }
    return Recording(
        name=sc.name,
        robot=sc.robot,
        samples=tuple(samples),
        initial_pose=sc.start,
        true_landmarks=landmarks,
        metadata=metadata,
        true_features=wall_features(sc.world),
    )


def _wheel_samples(motion: Motion) -> list[WheelSample]:
    step = motion.encoder_stride * motion.step_ns
    return [
        WheelSample(k * step, float(left), float(right))
        for k, (left, right) in enumerate(zip(motion.left_rad, motion.right_rad, strict=True))
    ]


def _truth_samples(sc: Scenario, motion: Motion) -> list[TruthSample]:
    stride = sc.rates.steps_per(sc.rates.truth_hz, "rates.truth_hz")
    return [
        TruthSample(int(i) * motion.step_ns,
                    Pose2(float(motion.x[i]), float(motion.y[i]), float(motion.theta[i])))
        for i in range(0, len(motion.x), stride)
    ]

"""A run from its configuration: the source's recording, the front end, the back ends, one pass.

:func:`run_config` is the whole of it: the source's adapter loads the recording
(:func:`load_recording`), :func:`resolve` writes into the configuration what the recording
supplied (the noise models a simulator or a bag's metadata names), conditioning is applied
(:func:`twinslam.frontend.conditioning.prepare`), the front end and the back ends are built from
the configuration alone (:func:`make_frontend`, :func:`make_backends`), and :func:`run` streams
the recording through them (:mod:`twinslam.compare.streaming`).  Nothing here asks what kind of
source it has: a source's recommended parameters are already in the configuration (laid beneath
the run's own options when it was built, :func:`twinslam.compare.config.config_from_mapping`).
"""

from __future__ import annotations

import dataclasses
import logging
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from twinslam.compare.outcome import EstimatorRun, RunResult
from twinslam.compare.sources import adapter
from twinslam.compare.streaming import run
from twinslam.compare.truth_labels import LabelledFrontEnd, TruthLabels
from twinslam.frontend.association import make_policy
from twinslam.frontend.backend import Backend
from twinslam.frontend.conditioning import prepare
from twinslam.frontend.corners import CornerDetector
from twinslam.frontend.dead_reckoning import OdometryOnly
from twinslam.frontend.errors import SourceError
from twinslam.frontend.lines import LineExtractor
from twinslam.frontend.noise import RangeBearingNoise, VelocityNoise, WheelNoise
from twinslam.frontend.pipeline import Detector, FrontEnd, noise_from_metadata
from twinslam.frontend.plausibility import check_recording
from twinslam.frontend.types import LandmarkSample, Recording, ScanSample

if TYPE_CHECKING:
    from twinslam.compare.config import RunConfig

log = logging.getLogger(__name__)

#: Estimator names in the order they are reported (a smoother's batch solution after it).
ESTIMATORS = ("odometry", "ekf", "graph", "graph_batch")

__all__ = [
    "ESTIMATORS",
    "EstimatorRun",
    "RunResult",
    "load_recording",
    "make_backends",
    "make_frontend",
    "resolve",
    "run",
    "run_config",
]


def load_recording(config: RunConfig) -> Recording:
    """The recording ``config.source`` names, checked against ``config.limits``
    (:func:`twinslam.frontend.plausibility.check_recording`, as the source recorded it) and
    conditioned by ``config.conditioning``."""
    recording = adapter(config).load()
    check_recording(recording, config.limits)
    return prepare(recording, config.conditioning)


def resolve(config: RunConfig, recording: Recording) -> RunConfig:
    """``config`` with what the recording supplied written in: the noise models its metadata
    names (a simulator's or a bag sidecar's), where the configuration leaves them unset, else
    the models' defaults.  The resolved configuration is the one saved with a run, so that it
    reproduces the run without the recording's metadata."""
    md = recording.metadata
    noise = config.noise
    measured = config.sensor != "lidar"  # a lidar cylinder's covariance comes from its fit
    chosen = {
        "wheel": noise_from_metadata(md, "wheel_noise", WheelNoise, noise.wheel),
        "velocity": noise_from_metadata(md, "velocity_noise", VelocityNoise, noise.velocity),
        "landmark": noise_from_metadata(md, "landmark_noise", RangeBearingNoise, noise.landmark)
        if measured
        else None,
    }
    return dataclasses.replace(config, noise=dataclasses.replace(noise, **chosen))


def make_backends(config: RunConfig, recording: Recording) -> list[Backend]:
    """The configured back ends, each with its own association policy object, all starting at
    the recording's initial pose with the prior ``config.initial_std``."""
    from twinslam.ekf.slam import EkfSlam
    from twinslam.graph.slam import GraphSlam

    p0 = np.diag(np.square(np.asarray(config.initial_std, dtype=np.float64)))
    start = recording.initial_pose
    slam = {"ekf": (EkfSlam, config.ekf), "graph": (GraphSlam, config.graph)}
    out: list[Backend] = []
    for name in config.backends:
        if name == "odometry":
            out.append(OdometryOnly(initial_pose=start, initial_cov=p0))
            continue
        cls, options = slam[name]
        policy = make_policy(config.association)
        out.append(cls(options, initial_pose=start, initial_cov=p0, policy=policy))
    return out


def make_frontend(config: RunConfig, recording: Recording) -> FrontEnd:
    """The front end ``config`` describes, for ``recording`` (its robot description); with
    known association and a detector sensor, its detections are labelled from the ground truth
    (:mod:`twinslam.compare.truth_labels`)."""
    detector: Detector | None = None
    corners: CornerDetector | None = None
    if config.sensor != "fake" and not recording.of_type(ScanSample):
        raise SourceError(f"{recording.name}: sensor {config.sensor!r} asked, but it has no scans")
    if config.sensor in ("lidar", "lidar+corners"):
        from twinslam.frontend.cylinders import CylinderDetector

        detector = CylinderDetector(config.detector, recording.robot)
    if config.sensor in ("corners", "lidar+corners"):
        corners = CornerDetector(config.corners, config.lines, recording.robot)
    if config.sensor == "fake" and not recording.of_type(LandmarkSample):
        log.warning("%s: no landmark measurements: the back ends only predict", recording.name)
    lines: LineExtractor | None = None
    if config.compass is not None:
        if not recording.of_type(ScanSample):
            raise SourceError(f"{recording.name}: the structural compass needs scans; it has none")
        lines = LineExtractor(config.lines, recording.robot)
    labelled = config.association.policy == "known" and config.sensor != "fake"
    cls = partial(LabelledFrontEnd, TruthLabels(recording, config.metrics.landmark_gate_m)) \
        if labelled else FrontEnd
    return cls(
        recording,
        sensor=config.sensor,
        wheel_noise=config.noise.wheel,
        velocity_noise=config.noise.velocity,
        landmark_noise=config.noise.landmark,
        detector=detector,
        lines=lines,
        corners=corners,
        at_rest=config.at_rest,
    )


def run_config(
    config: RunConfig, *, recording: Recording | None = None, progress: bool | None = None
) -> RunResult:
    """Load the source (unless ``recording`` is given), build front end and back ends, run.

    ``config`` is resolved against the recording first (:func:`resolve`); pass a resolved
    configuration and the recording it was resolved with to reproduce a run exactly.
    """
    if recording is None:
        rec = load_recording(config)
    else:
        rec = recording
        check_recording(rec, config.limits)
    config = resolve(config, rec)
    frontend = make_frontend(config, rec)
    backends = make_backends(config, rec)
    result = run(
        rec,
        frontend,
        backends,
        keyframes=config.keyframes,
        association_from={"graph": "ekf"} if config.shared_association else None,
        batch=config.batch,
        record_period_s=config.record_period_s,
        max_rejected_updates=config.max_rejected_updates,
        progress=progress,
        compass=config.compass,
    )
    if frontend.at_rest.skipped:
        note = (
            f"robot at rest: {frontend.at_rest.skipped} sightings that repeat the last used "
            "one left out (at_rest.skip)"
        )
        result = dataclasses.replace(result, notes=(*result.notes, note))
    if isinstance(frontend, LabelledFrontEnd):
        labels = frontend.labels
        note = (
            f"known association: {labels.labelled} detections labelled from the ground truth, "
            f"{labels.dropped} near no true landmark left out"
        )
        result = dataclasses.replace(result, notes=(*result.notes, note))
    return result

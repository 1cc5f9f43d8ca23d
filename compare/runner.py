"""One pass of a recording through the front end, feeding every back end the same steps.

The runner streams a :class:`Recording` once, in time order (at equal stamps odometry before
observations, so that an update always sees the pose predicted up to its own stamp):

- encoder (or velocity) samples -> :class:`WheelOdometry` / :class:`VelocityOdometry` ->
  :class:`OdometryStep`; consecutive steps are composed into one keyframe step (see
  :class:`Keyframer`) that every back end receives through ``predict``;
- landmark samples (``sensor = "fake"``) -> :func:`observations_from_landmarks`, or lidar scans
  (``sensor = "lidar"``) -> :class:`CylinderDetector` -> :class:`Observations`; before the
  observations the pending keyframe step is flushed, then every back end gets ``update``;
- at the end, the graph back end's batch smoother runs over the whole graph.

Per back end the runner keeps every :class:`UpdateReport`, an :class:`Estimate` after updates
(at most one per ``record_period_s``), the final estimate and trajectory, and the wall time
spent in its calls; the front end's time is kept apart.  An exception inside one back end is
caught and recorded (name, error, stamp) and that back end is dropped; the others go on.  The
exception is an update the back end refuses with a :class:`TwinslamError` (which, by the
project's contract, leaves it unchanged): it goes on without that update, is counted and
noted, and is dropped only after ``max_rejected_updates`` such refusals.  An interrupt (Ctrl-C)
ends the pass early and keeps what was estimated so far.

In shared-association mode the graph does not associate: it is handed the EKF's decisions
(:class:`Association` built from the EKF's :class:`UpdateReport`), which separates back-end
differences from association differences.
"""

from __future__ import annotations

import dataclasses
import gc
import logging
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from twinslam.frontend.association import Association
from twinslam.frontend.backend import Backend, HeadingUpdates
from twinslam.frontend.dead_reckoning import OdometryOnly
from twinslam.frontend.errors import ConfigError, SourceError, TwinslamError
from twinslam.frontend.keyframes import KeyframeConfig, Keyframer
from twinslam.frontend.lines import (
    CompassConfig,
    LineExtractor,
    LineSegment,
    StructuralCompass,
)
from twinslam.frontend.pipeline import Detector, FrontEnd
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import (
    Decision,
    Estimate,
    LandmarkSample,
    ObservationOutcome,
    Observations,
    OdometryStep,
    Recording,
    Sample,
    ScanSample,
    TrajectoryPoint,
    TrueLandmarks,
    TruthSample,
    UpdateReport,
    VelocitySample,
    WheelSample,
    seconds,
)

if TYPE_CHECKING:
    from twinslam.compare.config import RunConfig

log = logging.getLogger(__name__)

#: Back-end names in the order they are fed (the EKF before the graph: shared association).
ESTIMATORS = ("odometry", "ekf", "graph", "graph_batch")


# --------------------------------------------------------------------------------------------
# results of a pass
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EstimatorRun:
    """What one estimator produced in a pass (``error`` set when it raised and was dropped)."""

    name: str
    trajectory: tuple[TrajectoryPoint, ...]
    final: Estimate | None
    reports: tuple[UpdateReport, ...]
    online: tuple[Estimate, ...]
    runtime_s: float
    query_s: float
    error: str | None = None
    error_stamp_ns: int | None = None
    rejected_updates: tuple[tuple[int, str], ...] = ()
    extra: Mapping[str, Any] = field(default_factory=dict)
    headings: tuple[ObservationOutcome, ...] = ()
    #: ``(true id, landmark id)`` of every observation that carried a true id (simulator,
    #: dataset barcodes) and was matched to or created a landmark: what association scoring
    #: needs, whatever policy decided (the policies other than ``known`` ignore the ids)
    associations: tuple[tuple[int, int], ...] = ()
    #: ``(stamp_ns, observation index, landmark id)`` of the observations the association
    #: policy rejected online that the batch smoother placed (``graph_batch`` only; with
    #: ``batch_recheck_matches`` also the online matches it took out and placed again)
    reassociated: tuple[tuple[int, int, int], ...] = ()
    #: ``(stamp_ns, observation index, landmark id)`` of the online matches the batch smoother
    #: took out (``graph_batch`` with ``batch_recheck_matches`` only)
    unmatched: tuple[tuple[int, int, int], ...] = ()
    #: rejected observations the EKF used in a Gaussian-sum update (``ekf.ambiguous =
    #: "mixture"``; they stay rejected in ``reports`` and in association scoring); ``None``
    #: for an estimator without that update
    mixture_updates: int | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass(frozen=True)
class RunResult:
    """Everything one pass produced, ready for metrics and reports."""

    recording_name: str
    truth: tuple[TruthSample, ...]
    odom_poses: tuple[tuple[int, Pose2], ...]
    true_landmarks: TrueLandmarks | None
    estimators: Mapping[str, EstimatorRun]
    frontend_s: float
    total_s: float
    steps: int
    updates: int
    observations: int
    sensor: str
    shared_association: bool
    interrupted: bool
    notes: tuple[str, ...]
    metadata: Mapping[str, Any]

    @property
    def failures(self) -> dict[str, str]:
        return {k: v.error for k, v in self.estimators.items() if v.error is not None}


class _Slot:
    """A back end with its bookkeeping during the pass (each with its own compass, so that
    the quadrant and gate use that back end's own heading belief)."""

    def __init__(
        self, backend: Backend, origin_ns: int, compass: CompassConfig | None = None
    ) -> None:
        self.backend = backend
        self.compass = (
            StructuralCompass(compass)
            if compass is not None and isinstance(backend, HeadingUpdates)
            else None
        )
        self.headings: list[ObservationOutcome] = []
        self.origin_ns = origin_ns
        self.name = backend.name
        self.reports: list[UpdateReport] = []
        self.online: list[Estimate] = []
        self.runtime_s = 0.0
        self.query_s = 0.0
        self.error: str | None = None
        self.error_stamp_ns: int | None = None
        self.rejected: list[tuple[int, str]] = []
        self.last_record_ns: int | None = None
        self.associations: list[tuple[int, int]] = []
        #: ``(stamp_ns, index)`` of each entry of ``associations``
        self.associated_at: list[tuple[int, int]] = []
        #: true id of every rejected observation by ``(stamp_ns, index)``: the graph's batch
        #: smoother may place some of them (``BatchResult.reassociated``)
        self.rejected_ids: dict[tuple[int, int], int] = {}

    def score(self, obs: Observations, report: UpdateReport) -> None:
        """Keep ``(true id, landmark id)`` of the report's assignments (when ids are known)."""
        if obs.ids is None:
            return
        for o in report.outcomes:
            if o.decision is Decision.REJECTED:
                self.rejected_ids[(report.stamp_ns, o.index)] = int(obs.ids[o.index])
            elif o.landmark_id is not None:
                self.associations.append((int(obs.ids[o.index]), int(o.landmark_id)))
                self.associated_at.append((report.stamp_ns, o.index))

    @property
    def alive(self) -> bool:
        return self.error is None

    def reject(self, exc: BaseException, stamp_ns: int) -> None:
        self.rejected.append((stamp_ns, f"{type(exc).__name__}: {exc}"))
        log.warning(
            "back end %s refused the update at t=%.3f s and goes on without it: %s",
            self.name,
            seconds(stamp_ns - self.origin_ns),
            exc,
        )

    def fail(self, exc: BaseException, stamp_ns: int | None) -> None:
        self.error = f"{type(exc).__name__}: {exc}"
        self.error_stamp_ns = stamp_ns
        where = "" if stamp_ns is None else f" at t={seconds(stamp_ns - self.origin_ns):.3f} s"
        log.error("back end %s failed%s and was dropped: %s", self.name, where, self.error)


def _order(sample: Sample) -> int:
    """Kind order at equal stamps: odometry, truth, then observations."""
    if isinstance(sample, (WheelSample, VelocitySample)):
        return 0
    if isinstance(sample, TruthSample):
        return 1
    return 2


def _want_progress(progress: bool | None) -> bool:
    if progress is not None:
        return progress
    return sys.stderr.isatty() and not os.environ.get("CI")


class _Progress:
    """A rich progress bar on a terminal; nothing otherwise."""

    def __init__(self, enabled: bool, total: int, label: str) -> None:
        self._bar: Any = None
        self._task: Any = None
        if enabled:
            from rich.progress import Progress

            self._bar = Progress(transient=True)
            self._bar.start()
            self._task = self._bar.add_task(label, total=total)

    def advance(self, n: int) -> None:
        if self._bar is not None:
            self._bar.update(self._task, advance=n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def run(
    recording: Recording,
    frontend: FrontEnd,
    backends: Sequence[Backend],
    *,
    keyframes: KeyframeConfig | None = None,
    shared_association: bool = False,
    batch: bool = True,
    record_period_s: float = 1.0,
    max_rejected_updates: int = 10,
    progress: bool | None = None,
    should_stop: Callable[[], bool] | None = None,
    compass: CompassConfig | None = None,
) -> RunResult:
    """Stream ``recording`` once through ``frontend`` into every back end (module docstring).

    With ``compass`` set (and a front end that extracts walls), every back end that takes
    heading measurements gets them after each scan's landmark update.
    """
    names = [b.name for b in backends]
    if len(set(names)) != len(names):
        raise ConfigError(f"back-end names must be unique, got {names}")
    if compass is not None and not frontend.has_compass:
        raise ConfigError("the structural compass needs a front end that extracts walls")
    slots = [_Slot(b, recording.start_ns, compass) for b in backends]
    keyframer = Keyframer(keyframes or KeyframeConfig())
    samples = sorted(recording.samples, key=lambda s: (s.stamp_ns, _order(s)))
    truth: list[TruthSample] = []
    odom_poses: list[tuple[int, Pose2]] = []
    frontend_s = 0.0
    steps = updates = n_obs = 0
    interrupted = False
    notes: list[str] = []
    record_ns = int(record_period_s * 1e9)
    started = time.perf_counter()

    def predict(step: OdometryStep) -> None:
        nonlocal steps
        steps += 1
        odom_poses.append((step.stamp_ns, step.odom_pose))
        for slot in slots:
            if not slot.alive:
                continue
            t0 = time.perf_counter()
            try:
                slot.backend.predict(step)
            except Exception as exc:
                slot.fail(exc, step.stamp_ns)
            slot.runtime_s += time.perf_counter() - t0

    def update(obs: Observations) -> None:
        nonlocal updates, n_obs
        updates += 1
        n_obs += len(obs)
        ekf_report: UpdateReport | None = None
        for slot in slots:
            if not slot.alive:
                continue
            shared: list[Association] | None = None
            if shared_association and slot.name == "graph" and ekf_report is not None:
                shared = [
                    Association(o.index, o.decision, o.landmark_id, o.mahalanobis_sq)
                    for o in ekf_report.outcomes
                ]
            t0 = time.perf_counter()
            try:
                report = slot.backend.update(obs, shared)
            except TwinslamError as exc:
                # the back end refused this update and, by contract, is unchanged: go on
                # without it, up to ``max_rejected_updates`` times
                slot.runtime_s += time.perf_counter() - t0
                if len(slot.rejected) < max_rejected_updates:
                    slot.reject(exc, obs.stamp_ns)
                else:
                    slot.fail(exc, obs.stamp_ns)
                continue
            except Exception as exc:
                slot.fail(exc, obs.stamp_ns)
                slot.runtime_s += time.perf_counter() - t0
                continue
            slot.runtime_s += time.perf_counter() - t0
            slot.reports.append(report)
            slot.score(obs, report)
            if slot.name == "ekf":
                ekf_report = report
            if slot.last_record_ns is None or obs.stamp_ns - slot.last_record_ns >= record_ns:
                t1 = time.perf_counter()
                try:
                    slot.online.append(slot.backend.estimate())
                except Exception as exc:
                    slot.fail(exc, obs.stamp_ns)
                slot.query_s += time.perf_counter() - t1
                slot.last_record_ns = obs.stamp_ns

    def heading_update(stamp_ns: int, walls: tuple[LineSegment, ...]) -> None:
        for slot in slots:
            backend = slot.backend
            if not slot.alive or slot.compass is None or not isinstance(backend, HeadingUpdates):
                continue
            t0 = time.perf_counter()
            try:
                theta, var = backend.heading()
                for h in slot.compass.headings(stamp_ns, walls, theta, var):
                    slot.headings.append(backend.update_heading(h))
            except TwinslamError as exc:
                if len(slot.rejected) < max_rejected_updates:
                    slot.reject(exc, stamp_ns)
                else:
                    slot.fail(exc, stamp_ns)
            except Exception as exc:
                slot.fail(exc, stamp_ns)
            slot.runtime_s += time.perf_counter() - t0

    bar = _Progress(_want_progress(progress), len(samples), f"twinslam {recording.name}")
    # The recording's samples (hundreds of thousands of objects on a 15-minute run) live through
    # the whole pass; without this the garbage collector re-scans them again and again (on
    # MR.CLAM the EKF's pass took up to 1.7x as long).  Unfrozen when the pass ends.
    gc.freeze()
    try:
        for i, sample in enumerate(samples):
            if should_stop is not None and should_stop():
                raise KeyboardInterrupt
            if i % 500 == 0:
                bar.advance(min(500, len(samples) - i))
            if isinstance(sample, TruthSample):
                truth.append(sample)
                continue
            if isinstance(sample, (WheelSample, VelocitySample)):
                t0 = time.perf_counter()
                step = frontend.odometry(sample)
                out = keyframer.add(step) if step is not None else None
                frontend_s += time.perf_counter() - t0
                if out is not None:
                    predict(out)
                continue
            t0 = time.perf_counter()
            obs = frontend.observations(sample)
            walls = frontend.walls(sample)
            seen = obs is not None and len(obs) > 0
            if not seen and not walls:
                frontend_s += time.perf_counter() - t0
                continue
            extra = frontend.advance(sample.stamp_ns)
            pending = keyframer.add(extra) if extra is not None else None
            pending = pending or keyframer.flush()
            frontend_s += time.perf_counter() - t0
            if pending is not None:
                predict(pending)
            if seen:
                assert obs is not None
                update(obs)
            if walls:
                heading_update(sample.stamp_ns, walls)
        last = keyframer.flush()
        if last is not None:
            predict(last)
    except KeyboardInterrupt:
        interrupted = True
        stamp = truth[-1].stamp_ns if truth else None
        at = "" if stamp is None else f" at t={seconds(stamp - recording.start_ns):.1f} s"
        notes.append(f"the run was interrupted{at}; results cover the part before")
        log.warning("interrupted%s: reporting what was estimated so far", at)
    finally:
        bar.close()
        gc.unfreeze()

    if steps == 0:
        notes.append("the recording holds no odometry: nothing was estimated")
    estimators: dict[str, EstimatorRun] = {}
    graph_slot: _Slot | None = None
    for slot in slots:
        final: Estimate | None = None
        trajectory: tuple[TrajectoryPoint, ...] = ()
        if slot.alive:
            t1 = time.perf_counter()
            try:
                final = slot.backend.estimate()
                trajectory = tuple(slot.backend.trajectory())
            except Exception as exc:
                slot.fail(exc, None)
            slot.query_s += time.perf_counter() - t1
        if slot.name == "graph" and slot.alive:
            graph_slot = slot
        estimators[slot.name] = EstimatorRun(
            name=slot.name,
            trajectory=trajectory if slot.alive else (),
            final=final if slot.alive else None,
            reports=tuple(slot.reports),
            online=tuple(slot.online),
            runtime_s=slot.runtime_s,
            query_s=slot.query_s,
            error=slot.error,
            error_stamp_ns=slot.error_stamp_ns,
            rejected_updates=tuple(slot.rejected),
            headings=tuple(slot.headings),
            associations=tuple(slot.associations),
            mixture_updates=getattr(slot.backend, "mixture_updates", None),
        )
    if batch and graph_slot is not None and hasattr(graph_slot.backend, "batch"):
        smoothed = _run_batch(graph_slot.backend)
        # the graph's own associations less the matches it took out, and those of the
        # observations it placed
        taken_out = {(stamp, index) for stamp, index, _ in smoothed.unmatched}
        true_ids = dict(graph_slot.rejected_ids)
        kept = []
        for where, pair in zip(graph_slot.associated_at, graph_slot.associations, strict=True):
            true_ids[where] = pair[0]
            if where not in taken_out:
                kept.append(pair)
        placed = [
            (true_ids[(stamp, index)], lid)
            for stamp, index, lid in smoothed.reassociated
            if (stamp, index) in true_ids
        ]
        estimators["graph_batch"] = dataclasses.replace(
            smoothed, associations=tuple(kept) + tuple(placed)
        )
    if shared_association and "ekf" in estimators and not estimators["ekf"].ok:
        notes.append("the EKF failed: the graph used its own association after that")

    return RunResult(
        recording_name=recording.name,
        truth=tuple(truth),
        odom_poses=tuple(odom_poses),
        true_landmarks=recording.true_landmarks,
        estimators=estimators,
        frontend_s=frontend_s,
        total_s=time.perf_counter() - started,
        steps=steps,
        updates=updates,
        observations=n_obs,
        sensor=frontend.sensor,
        shared_association=shared_association,
        interrupted=interrupted,
        notes=tuple(notes),
        metadata=dict(recording.metadata),
    )


def _run_batch(graph: Any) -> EstimatorRun:
    """Levenberg-Marquardt over the graph's whole problem, as its own estimator (with the
    rejected observations it placed in ``reassociated``)."""
    t0 = time.perf_counter()
    try:
        result = graph.batch()
    except Exception as exc:
        elapsed = time.perf_counter() - t0
        message = f"{type(exc).__name__}: {exc}"
        log.error("batch smoother failed: %s", message)
        return EstimatorRun("graph_batch", (), None, (), (), elapsed, 0.0, message)
    elapsed = time.perf_counter() - t0
    extra = {
        k: getattr(result, k)
        for k in ("iterations", "initial_error", "final_error", "range_scale", "range_scale_std")
        if getattr(result, k, None) is not None
    }
    reassociated = tuple(getattr(result, "reassociated", ()))
    if reassociated:
        extra["reassociated"] = len(reassociated)
    unmatched = tuple(getattr(result, "unmatched", ()))
    if unmatched:
        extra["unmatched"] = len(unmatched)
    return EstimatorRun(
        name="graph_batch",
        trajectory=tuple(result.trajectory),
        final=result.estimate,
        reports=(),
        online=(),
        runtime_s=elapsed,
        query_s=0.0,
        extra=extra,
        reassociated=reassociated,
        unmatched=unmatched,
    )


# --------------------------------------------------------------------------------------------
# from a configuration
# --------------------------------------------------------------------------------------------


def load_recording(config: RunConfig) -> Recording:
    """The recording a configuration's source names (simulated with the run's seed)."""
    src = config.source
    if src.kind == "world":
        from twinslam.sim.run import simulate

        assert src.world is not None
        return simulate(src.world, config.seed, noise=config.noise.sim, duration_s=src.duration_s)
    if src.kind == "mrclam":
        from twinslam.frontend.config import to_dict
        from twinslam.frontend.sources.mrclam import load_mrclam_params, prepare, read_mrclam

        assert src.mrclam is not None
        assert src.robot is not None
        params = load_mrclam_params()
        rec = prepare(read_mrclam(src.mrclam, src.robot), params)
        metadata = dict(rec.metadata)
        metadata.setdefault("velocity_noise", to_dict(params.motion))
        metadata.setdefault("landmark_noise", to_dict(params.measurement))
        return dataclasses.replace(rec, metadata=metadata)
    from twinslam.frontend.sources.rosbag import BagOptions, read_bag

    assert src.bag is not None
    options: dict[str, Any] = {}
    if src.scan_topic:
        options["scan_topic"] = src.scan_topic
    if src.odom_topic:
        options["odom_topic"] = src.odom_topic
    if src.robot_yaml:
        options["robot_yaml"] = Path(src.robot_yaml)
    return read_bag(src.bag, BagOptions(**options))


def make_backends(config: RunConfig, recording: Recording) -> list[Backend]:
    """The configured back ends, each with its own association policy object.

    An MR.CLAM source takes its association gates (known association with the misread-barcode
    gate) and its start prior from the dataset's parameter file, the same for every robot.
    """
    from twinslam.frontend.association import AssociationPolicy, make_policy

    if config.source.kind == "mrclam":
        from twinslam.frontend.sources.mrclam import load_mrclam_params, mrclam_policy

        params = load_mrclam_params()
        p0 = params.initial.cov()

        def new_policy() -> AssociationPolicy:
            return mrclam_policy(config.association.policy, params)

    else:
        p0 = np.diag(np.square(np.asarray(config.initial_std, dtype=np.float64)))

        def new_policy() -> AssociationPolicy:
            return make_policy(config.association)

    start = recording.initial_pose
    out: list[Backend] = []
    for name in config.backends:
        if name == "odometry":
            out.append(OdometryOnly(initial_pose=start, initial_cov=p0))
        elif name == "ekf":
            from twinslam.ekf.slam import EkfSlam

            out.append(EkfSlam(config.ekf, initial_pose=start, initial_cov=p0, policy=new_policy()))
        elif name == "graph":
            from twinslam.graph.slam import GraphSlam

            out.append(
                GraphSlam(config.graph, initial_pose=start, initial_cov=p0, policy=new_policy())
            )
    return out


def make_frontend(config: RunConfig, recording: Recording) -> FrontEnd:
    detector: Detector | None = None
    if config.sensor == "lidar":
        from twinslam.frontend.cylinders import CylinderDetector

        if not recording.of_type(ScanSample):
            raise SourceError(f"{recording.name}: sensor 'lidar' asked, but it has no scans")
        detector = CylinderDetector(config.detector, recording.robot)
    elif not recording.of_type(LandmarkSample):
        log.warning("%s: no landmark measurements: the back ends only predict", recording.name)
    lines: LineExtractor | None = None
    if config.compass is not None:
        if not recording.of_type(ScanSample):
            raise SourceError(f"{recording.name}: the structural compass needs scans; it has none")
        lines = LineExtractor(config.lines, recording.robot)
    return FrontEnd(
        recording,
        sensor=config.sensor,
        wheel_noise=config.noise.wheel,
        velocity_noise=config.noise.velocity,
        landmark_noise=config.noise.landmark,
        detector=detector,
        lines=lines,
    )


def run_config(
    config: RunConfig, *, recording: Recording | None = None, progress: bool | None = None
) -> RunResult:
    """Load the source (unless ``recording`` is given), build front end and back ends, run."""
    rec = recording if recording is not None else load_recording(config)
    frontend = make_frontend(config, rec)
    backends = make_backends(config, rec)
    return run(
        rec,
        frontend,
        backends,
        keyframes=config.keyframes,
        shared_association=config.shared_association,
        batch=config.batch,
        record_period_s=config.record_period_s,
        progress=progress,
        compass=config.compass,
    )

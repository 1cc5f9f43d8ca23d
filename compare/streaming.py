"""One pass of a recording through the front end, feeding every back end the same steps.

:func:`run` streams a :class:`Recording` once, in time order (at equal stamps odometry before
truth before observations, so that an update always sees the pose predicted up to its own stamp):

- encoder (or velocity) samples -> :class:`FrontEnd` -> :class:`OdometryStep`; consecutive steps
  are composed into one keyframe step (:class:`Keyframer`) that every back end receives through
  ``predict``;
- landmark samples or lidar scans -> :class:`Observations`; before the observations the pending
  keyframe step is flushed, then every back end gets ``update``; with the structural compass,
  each back end that takes headings (:class:`HeadingUpdates`) gets them after the scan's update;
- at the end, every back end that can smooth (:class:`Smoother`) gives its batch solution as
  the estimator ``<name>_batch``.

Per back end the pass keeps every :class:`UpdateReport`, an :class:`Estimate` after updates (at
most one per ``record_period_s``; after a prediction instead when no update came for that long,
so that the online estimates cover stretches without observations), the final estimate and
trajectory, its diagnostics (:class:`Diagnostics`) and the wall time spent in its calls; the
front end's time is kept apart. An exception inside one back end is caught and recorded (name,
error, stamp) and that back end is dropped; the others go on. The exception is an update the
back end refuses with a :class:`TwinslamError` (which, by the project's contract, leaves it
unchanged): it goes on without that update, is counted and noted, and is dropped only after
``max_rejected_updates`` such refusals. An interrupt (Ctrl-C) ends the pass early and keeps what
was estimated so far.

Shared association is explicit wiring: ``association_from = {"graph": "ekf"}`` hands the graph
the EKF's decisions of the same observations, which separates back-end differences from
association differences.
"""

from __future__ import annotations

import gc
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from twinslam.compare.innovation_noise import InnovationNoise
from twinslam.compare.outcome import EstimatorRun, RunResult
from twinslam.compare.progress import ProgressBar, want_progress
from twinslam.frontend.backend import Backend, Diagnostics, HeadingUpdates, Smoother
from twinslam.frontend.consistency import ConsistencyReport
from twinslam.frontend.errors import BrokenError, ConfigError, TwinslamError
from twinslam.frontend.keyframes import KeyframeConfig, Keyframer
from twinslam.frontend.lines import CompassConfig, LineSegment, StructuralCompass
from twinslam.frontend.pipeline import FrontEnd
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import (
    Association,
    Decision,
    Estimate,
    ObservationOutcome,
    Observations,
    OdometryStep,
    Recording,
    Sample,
    TrajectoryPoint,
    TruthSample,
    UpdateReport,
    VelocitySample,
    WheelSample,
    seconds,
)

log = logging.getLogger(__name__)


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
        self.innovation_noise = InnovationNoise()
        self.runtime_s = 0.0
        self.query_s = 0.0
        self.error: str | None = None
        self.error_stamp_ns: int | None = None
        self.rejected: list[tuple[int, str]] = []
        self.last_record_ns: int | None = None
        self.last_update_ns: int | None = None
        #: the back end whose decisions this one consumes (shared association), if any
        self.association_source: _Slot | None = None
        self.last_report: UpdateReport | None = None
        self.associations: list[tuple[int, int]] = []
        #: ``(stamp_ns, index)`` of each entry of ``associations``
        self.associated_at: list[tuple[int, int]] = []
        #: true id of every rejected observation by ``(stamp_ns, index)``: a batch smoother may
        #: place some of them (``BatchSolution.reassociated``)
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

    def shared(self, stamp_ns: int) -> list[Association] | None:
        """The source's decisions for the observations at ``stamp_ns`` (``None``: associate)."""
        source = self.association_source
        if source is None or not source.alive or source.last_report is None:
            return None
        if source.last_report.stamp_ns != stamp_ns:
            return None
        return [
            Association(o.index, o.decision, o.landmark_id, o.mahalanobis_sq)
            for o in source.last_report.outcomes
        ]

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
        self.error = f"{type(exc).__name__}: {' '.join(str(exc).split())}"  # one line
        self.error_stamp_ns = stamp_ns
        where = "" if stamp_ns is None else f" at t={seconds(stamp_ns - self.origin_ns):.3f} s"
        log.error("back end %s failed%s and was dropped: %s", self.name, where, self.error)

    def refused(self, exc: TwinslamError, stamp_ns: int, limit: int) -> None:
        """A refused update: noted, and the back end dropped after ``limit`` of them (at once
        when the back end says it cannot go on, :class:`BrokenError`)."""
        if len(self.rejected) < limit and not isinstance(exc, BrokenError):
            self.reject(exc, stamp_ns)
        else:
            self.fail(exc, stamp_ns)

    def result(self) -> EstimatorRun:
        """The estimator's run at the end of the pass (its final estimate asked for here)."""
        final: Estimate | None = None
        trajectory: tuple[TrajectoryPoint, ...] = ()
        if self.alive:
            t1 = time.perf_counter()
            try:
                final = self.backend.estimate()
                trajectory = tuple(self.backend.trajectory())
            except Exception as exc:
                self.fail(exc, None)
            self.query_s += time.perf_counter() - t1
        backend = self.backend
        diagnostics = dict(backend.diagnostics()) if isinstance(backend, Diagnostics) else {}
        consistency = backend.consistency() if isinstance(backend, ConsistencyReport) else None
        return EstimatorRun(
            name=self.name,
            trajectory=trajectory if self.alive else (),
            final=final if self.alive else None,
            reports=tuple(self.reports),
            online=tuple(self.online),
            runtime_s=self.runtime_s,
            query_s=self.query_s,
            error=self.error,
            error_stamp_ns=self.error_stamp_ns,
            rejected_updates=tuple(self.rejected),
            headings=tuple(self.headings),
            innovation_noise=self.innovation_noise.summary(),
            associations=tuple(self.associations),
            diagnostics=diagnostics,
            consistency=consistency,
        )

    def batch(self) -> EstimatorRun:
        """The smoother's whole-run solution as its own estimator ``<name>_batch``, with the
        associations of the observations it kept and placed."""
        assert isinstance(self.backend, Smoother)
        name = f"{self.name}_batch"
        t0 = time.perf_counter()
        try:
            solution = self.backend.batch()
        except Exception as exc:
            elapsed = time.perf_counter() - t0
            message = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            log.error("batch smoother of %s failed: %s", self.name, message)
            return EstimatorRun(name, (), None, (), (), elapsed, 0.0, message)
        elapsed = time.perf_counter() - t0
        extra: dict[str, Any] = dict(solution.diagnostics)
        if solution.reassociated:
            extra["reassociated"] = len(solution.reassociated)
        if solution.unmatched:
            extra["unmatched"] = len(solution.unmatched)
        # the online associations less the matches it took out, and those of the observations
        # it placed
        taken_out = {(stamp, index) for stamp, index, _ in solution.unmatched}
        true_ids = dict(self.rejected_ids)
        kept = []
        for where, pair in zip(self.associated_at, self.associations, strict=True):
            true_ids[where] = pair[0]
            if where not in taken_out:
                kept.append(pair)
        placed = [
            (true_ids[(stamp, index)], lid)
            for stamp, index, lid in solution.reassociated
            if (stamp, index) in true_ids
        ]
        return EstimatorRun(
            name=name,
            trajectory=tuple(solution.trajectory),
            final=solution.estimate,
            reports=(),
            online=(),
            runtime_s=elapsed,
            query_s=0.0,
            extra=extra,
            associations=tuple(kept) + tuple(placed),
            reassociated=tuple(solution.reassociated),
            unmatched=tuple(solution.unmatched),
        )


def _order(sample: Sample) -> int:
    """Kind order at equal stamps: odometry, truth, then observations."""
    if isinstance(sample, (WheelSample, VelocitySample)):
        return 0
    if isinstance(sample, TruthSample):
        return 1
    return 2


class _Pass:
    """The back ends' calls of one pass, each timed and guarded (module docstring)."""

    def __init__(self, slots: Sequence[_Slot], *, record_ns: int, max_rejected: int) -> None:
        self.slots = slots
        self.record_ns = record_ns
        self.max_rejected = max_rejected
        self.steps = self.updates = self.observations = 0

    def predict(self, step: OdometryStep) -> None:
        self.steps += 1
        for slot in self.slots:
            if not slot.alive:
                continue
            t0 = time.perf_counter()
            try:
                slot.backend.predict(step)
            except Exception as exc:
                slot.fail(exc, step.stamp_ns)
                slot.runtime_s += time.perf_counter() - t0
                continue
            slot.runtime_s += time.perf_counter() - t0
            # in a stretch without updates the estimate is kept from the prediction
            quiet = (
                slot.last_update_ns is None or step.stamp_ns - slot.last_update_ns >= self.record_ns
            )
            if quiet and self._due(slot, step.stamp_ns):
                self._record(slot, step.stamp_ns)

    def _due(self, slot: _Slot, stamp_ns: int) -> bool:
        return slot.last_record_ns is None or stamp_ns - slot.last_record_ns >= self.record_ns

    def _record(self, slot: _Slot, stamp_ns: int) -> None:
        t1 = time.perf_counter()
        try:
            slot.online.append(slot.backend.estimate())
        except Exception as exc:
            slot.fail(exc, stamp_ns)
        slot.query_s += time.perf_counter() - t1
        slot.last_record_ns = stamp_ns

    def update(self, obs: Observations) -> None:
        self.updates += 1
        self.observations += len(obs)
        for slot in self.slots:
            if not slot.alive:
                continue
            shared = slot.shared(obs.stamp_ns)
            t0 = time.perf_counter()
            try:
                report = slot.backend.update(obs, shared)
            except TwinslamError as exc:
                # the back end refused this update and, by contract, is unchanged: go on
                # without it, up to ``max_rejected_updates`` times
                slot.runtime_s += time.perf_counter() - t0
                slot.refused(exc, obs.stamp_ns, self.max_rejected)
                continue
            except Exception as exc:
                slot.fail(exc, obs.stamp_ns)
                slot.runtime_s += time.perf_counter() - t0
                continue
            slot.runtime_s += time.perf_counter() - t0
            slot.reports.append(report)
            slot.last_report = report
            slot.score(obs, report)
            slot.innovation_noise.add(obs, report)
            slot.last_update_ns = obs.stamp_ns
            if self._due(slot, obs.stamp_ns):
                self._record(slot, obs.stamp_ns)

    def headings(self, stamp_ns: int, walls: tuple[LineSegment, ...]) -> None:
        for slot in self.slots:
            backend = slot.backend
            if not slot.alive or slot.compass is None or not isinstance(backend, HeadingUpdates):
                continue
            t0 = time.perf_counter()
            try:
                theta, var = backend.heading()
                for h in slot.compass.headings(stamp_ns, walls, theta, var):
                    slot.headings.append(backend.update_heading(h))
            except TwinslamError as exc:
                slot.refused(exc, stamp_ns, self.max_rejected)
            except Exception as exc:
                slot.fail(exc, stamp_ns)
            slot.runtime_s += time.perf_counter() - t0


def _wire(slots: Sequence[_Slot], association_from: Mapping[str, str]) -> None:
    """Connect each consumer of shared association to the back end whose decisions it takes
    (which must be fed before it)."""
    position = {slot.name: i for i, slot in enumerate(slots)}
    for consumer, source in association_from.items():
        for name in (consumer, source):
            if name not in position:
                raise ConfigError(f"shared association: no back end named {name!r}")
        if position[source] >= position[consumer]:
            raise ConfigError(
                f"shared association: {source!r} must come before {consumer!r} in the back ends"
            )
        slots[position[consumer]].association_source = slots[position[source]]


def run(
    recording: Recording,
    frontend: FrontEnd,
    backends: Sequence[Backend],
    *,
    keyframes: KeyframeConfig | None = None,
    association_from: Mapping[str, str] | None = None,
    batch: bool = True,
    record_period_s: float = 1.0,
    max_rejected_updates: int = 10,
    progress: bool | None = None,
    should_stop: Callable[[], bool] | None = None,
    compass: CompassConfig | None = None,
) -> RunResult:
    """Stream ``recording`` once through ``frontend`` into every back end (module docstring).

    ``association_from`` maps a back end's name to the back end whose decisions it consumes.
    With ``compass`` set (and a front end that extracts walls), every back end that takes
    heading measurements gets them after each scan's landmark update.
    """
    names = [b.name for b in backends]
    if len(set(names)) != len(names):
        raise ConfigError(f"back-end names must be unique, got {names}")
    if compass is not None and not frontend.has_compass:
        raise ConfigError("the structural compass needs a front end that extracts walls")
    slots = [_Slot(b, recording.start_ns, compass) for b in backends]
    _wire(slots, association_from or {})
    calls = _Pass(slots, record_ns=int(record_period_s * 1e9), max_rejected=max_rejected_updates)
    keyframer = Keyframer(keyframes or KeyframeConfig())
    samples = sorted(recording.samples, key=lambda s: (s.stamp_ns, _order(s)))
    truth: list[TruthSample] = []
    odom_poses: list[tuple[int, Pose2]] = []
    frontend_s = 0.0
    interrupted = False
    notes: list[str] = []
    started = time.perf_counter()

    def predict(step: OdometryStep) -> None:
        odom_poses.append((step.stamp_ns, step.odom_pose))
        calls.predict(step)

    bar = ProgressBar(want_progress(progress), len(samples), f"twinslam {recording.name}")
    # The recording's samples (hundreds of thousands of objects on a 15-minute run) live through
    # the whole pass; without this the garbage collector re-scans them again and again.
    # Unfrozen when the pass ends.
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
                calls.update(obs)
            if walls:
                calls.headings(sample.stamp_ns, walls)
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

    if calls.steps == 0:
        notes.append("the recording holds no odometry: nothing was estimated")
    estimators = {slot.name: slot.result() for slot in slots}
    if batch:
        for slot in slots:
            if slot.alive and isinstance(slot.backend, Smoother):
                smoothed = slot.batch()
                estimators[smoothed.name] = smoothed
    for slot in slots:
        source = slot.association_source
        if source is not None and not estimators[source.name].ok:
            notes.append(
                f"the {source.name} back end failed: the {slot.name} back end used its own "
                "association after that"
            )

    return RunResult(
        recording_name=recording.name,
        truth=tuple(truth),
        odom_poses=tuple(odom_poses),
        true_landmarks=recording.true_landmarks,
        estimators=estimators,
        frontend_s=frontend_s,
        total_s=time.perf_counter() - started,
        steps=calls.steps,
        updates=calls.updates,
        observations=calls.observations,
        sensor=frontend.sensor,
        shared_association=bool(association_from),
        interrupted=interrupted,
        notes=tuple(notes),
        metadata=dict(recording.metadata),
        start_ns=recording.start_ns,
        true_features=recording.true_features,
    )

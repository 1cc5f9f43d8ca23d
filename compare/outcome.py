"""What one pass produced: per estimator an :class:`EstimatorRun`, for the pass a
:class:`RunResult` (what metrics and reports read)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from twinslam.frontend.consistency import ConsistencyRecord
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import (
    Estimate,
    ObservationOutcome,
    TrajectoryPoint,
    TruthSample,
    UpdateReport,
)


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
    #: a smoother's solver figures (iterations, errors, ...; ``<name>_batch`` only)
    extra: Mapping[str, Any] = field(default_factory=dict)
    headings: tuple[ObservationOutcome, ...] = ()
    #: ``(true id, landmark id)`` of every observation that carried a true id (simulator,
    #: dataset barcodes) and was matched to or created a landmark: what association scoring
    #: needs, whatever policy decided (the policies other than ``known`` ignore the ids)
    associations: tuple[tuple[int, int], ...] = ()
    #: ``(stamp_ns, observation index, landmark id)`` of the observations the association
    #: policy rejected online that the batch smoother placed (``<name>_batch`` only; with
    #: ``batch_recheck_matches`` also the online matches it took out and placed again)
    reassociated: tuple[tuple[int, int, int], ...] = ()
    #: ``(stamp_ns, observation index, landmark id)`` of the online matches the batch smoother
    #: took out
    unmatched: tuple[tuple[int, int, int], ...] = ()
    #: what the back end counted (:class:`Diagnostics`), empty for one that counts nothing
    diagnostics: Mapping[str, float] = field(default_factory=dict)
    #: measurement noise fitted from the matched innovations beside the configured one, per
    #: landmark kind (:mod:`twinslam.compare.innovation_noise`)
    innovation_noise: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    #: the back end's consistency monitor (:class:`ConsistencyReport`), ``None`` without one
    consistency: ConsistencyRecord | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def mixture_updates(self) -> int | None:
        """Rejected observations the EKF used in a Gaussian-sum update (``None``: not counted)."""
        value = self.diagnostics.get("mixture_updates")
        return None if value is None else int(value)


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
    #: the recording's first stamp: times in reports count from it
    start_ns: int = 0
    #: true corners and door edges where the source knows them (:class:`Recording`)
    true_features: TrueLandmarks | None = None

    @property
    def scored_truth(self) -> TrueLandmarks | None:
        """The true landmarks of the kinds the run's sensor observes: the point landmarks for
        the fake sensor or lidar cylinders, the wall features for corners, both for both."""
        if self.sensor == "corners":
            return self.true_features
        if self.sensor == "lidar+corners":
            return TrueLandmarks.join(self.true_landmarks, self.true_features)
        return self.true_landmarks

    @property
    def failures(self) -> dict[str, str]:
        return {k: v.error for k, v in self.estimators.items() if v.error is not None}

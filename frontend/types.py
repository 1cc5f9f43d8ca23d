"""The sample and measurement types that flow between parts (docs/design.md, "Data flow").

Time is integer nanoseconds (``stamp_ns``) everywhere.  Arrays are float64 numpy arrays; every
type here is a frozen dataclass, so that what one part hands another cannot change under it.
The robot description is in :mod:`twinslam.frontend.robot_description`, the landmark kinds and
the true map in :mod:`twinslam.frontend.landmarks`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, TypeAlias, TypeVar

import numpy as np
from numpy.typing import NDArray

from twinslam.frontend.checks import check_covariance, check_covariances_2x2
from twinslam.frontend.errors import ConfigError, InputError, TwinslamError
from twinslam.frontend.landmarks import LandmarkKind, TrueLandmarks, kind_codes
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

NS_PER_S = 1_000_000_000


def seconds(stamp_ns: int) -> float:
    """Nanoseconds to seconds."""
    return stamp_ns / NS_PER_S


def to_ns(t_s: float) -> int:
    """Seconds to integer nanoseconds (rounded to the nearest nanosecond)."""
    return round(t_s * NS_PER_S)


# --------------------------------------------------------------------------------------------
# samples (what a source produces)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class WheelSample:
    """Cumulative wheel angles [rad] read from the encoders at ``stamp_ns``."""

    stamp_ns: int
    left_rad: float
    right_rad: float


@dataclass(frozen=True, slots=True)
class VelocitySample:
    """A body velocity ``v`` [m/s], ``w`` [rad/s] that holds from ``stamp_ns`` until the next.

    ``cov_per_s``: where the source measured the increment's uncertainty (scan matching), the
    3x3 covariance of ``[dx, dy, dtheta]`` per second of the interval; ``None``: the velocity
    noise model gives it.
    """

    stamp_ns: int
    v_m_s: float
    w_rad_s: float
    cov_per_s: FloatArray | None = field(default=None, compare=False)


@dataclass(frozen=True, slots=True)
class ScanSample:
    """One planar lidar sweep in the ``base_scan`` frame (sensor_msgs/LaserScan semantics).

    Beam ``i`` points at ``angle_min + i * angle_increment``.  ``ranges`` may hold NaN, +/-inf or
    0 for no return; consumers drop them.
    """

    stamp_ns: int
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: FloatArray

    def angles(self) -> FloatArray:
        n = len(self.ranges)
        return self.angle_min + self.angle_increment * np.arange(n, dtype=np.float64)


@dataclass(frozen=True, slots=True)
class LandmarkSample:
    """Range-bearing measurements of landmarks in the base frame (fake sensor or camera data).

    ``ids`` carries the true landmark ids where the sensor knows them (``None`` otherwise).
    """

    stamp_ns: int
    ids: IntArray | None
    range_m: FloatArray
    bearing_rad: FloatArray


@dataclass(frozen=True, slots=True)
class TruthSample:
    """Ground-truth pose ``T_map_base`` at ``stamp_ns``."""

    stamp_ns: int
    pose: Pose2


Sample: TypeAlias = WheelSample | VelocitySample | ScanSample | LandmarkSample | TruthSample
S = TypeVar("S", WheelSample, VelocitySample, ScanSample, LandmarkSample, TruthSample)


@dataclass(frozen=True)
class Recording:
    """A run: metadata plus time-ordered samples of every kind.

    ``initial_pose`` is the pose the estimators start from (the ground-truth start where it is
    known, the identity otherwise); ``metadata`` holds what the source knew (world, seed, noise).
    """

    name: str
    robot: RobotDescription
    samples: tuple[Sample, ...]
    initial_pose: Pose2 = field(default_factory=Pose2.identity)
    true_landmarks: TrueLandmarks | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    #: true wall features (corners, door edges) where the source knows them, apart from the
    #: point landmarks of ``true_landmarks`` that the bag formats carry
    true_features: TrueLandmarks | None = None

    def of_type(self, kind: type[S]) -> list[S]:
        """All samples of one kind, in time order."""
        return [s for s in self.samples if isinstance(s, kind)]

    def truth(self) -> list[TruthSample]:
        return self.of_type(TruthSample)

    @property
    def has_truth(self) -> bool:
        return any(isinstance(s, TruthSample) for s in self.samples)

    @property
    def start_ns(self) -> int:
        return self.samples[0].stamp_ns if self.samples else 0

    @property
    def end_ns(self) -> int:
        return self.samples[-1].stamp_ns if self.samples else 0

    def __iter__(self) -> Iterator[Sample]:
        return iter(self.samples)

    def first(self, duration_s: float | None) -> Recording:
        """The recording's first ``duration_s`` seconds (all of it for ``None``); a
        ``truth_span_ns`` in the metadata is clipped to the same end."""
        if duration_s is None:
            return self
        end_ns = self.start_ns + to_ns(duration_s)
        metadata = dict(self.metadata)
        span = metadata.get("truth_span_ns")
        if span is not None:
            metadata["truth_span_ns"] = (span[0], min(span[1], end_ns))
        kept = tuple(s for s in self.samples if s.stamp_ns <= end_ns)
        return replace(self, samples=kept, metadata=metadata)


# --------------------------------------------------------------------------------------------
# what the front end hands the back ends
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class OdometryStep:
    """A body-frame increment ``delta = T_base(k-1)_base(k)`` over ``prev_stamp_ns..stamp_ns``.

    ``cov`` is the 3x3 covariance of ``delta`` taken as the vector ``[dx, dy, dtheta]`` expressed
    in the body frame at the start of the increment (additive noise on those components), derived
    from the one wheel (or velocity) noise model.  ``odom_pose`` is ``T_odom_base`` at ``stamp_ns``.
    """

    stamp_ns: int
    prev_stamp_ns: int
    delta: Pose2
    cov: FloatArray
    odom_pose: Pose2

    def validate(
        self, *, error: type[TwinslamError] = InputError, previous_end_ns: int | None = None
    ) -> FloatArray:
        """The one check of an odometry step, made by every back end that takes one: a finite
        ``delta`` and ``odom_pose``, a finite symmetric positive semi-definite 3x3 ``cov``
        (returned as a float64 array), a span that does not end before it starts and, given
        ``previous_end_ns``, does not start before the previous step ended.  Raises ``error``
        naming the step's stamp."""
        where = f"odometry step at {self.stamp_ns} ns"
        for name, pose in (("delta", self.delta), ("odom_pose", self.odom_pose)):
            values = (pose.x, pose.y, pose.theta)
            if not all(map(math.isfinite, values)):  # scalars: this runs at every prediction
                raise error(f"{where}: {name} is not finite {list(values)}")
        cov = check_covariance(self.cov, 3, where, definite=False, error=error)
        if self.stamp_ns < self.prev_stamp_ns:
            raise error(f"{where}: ends before it starts (prev_stamp_ns {self.prev_stamp_ns})")
        if previous_end_ns is not None and self.prev_stamp_ns < previous_end_ns:
            raise error(
                f"{where}: starts at {self.prev_stamp_ns} ns, before the previous step ended "
                f"({previous_end_ns} ns)"
            )
        return cov


@dataclass(frozen=True, slots=True)
class Observations:
    """Range-bearing observations of point landmarks in the base frame at ``stamp_ns``.

    ``cov[i]`` is the 2x2 covariance of ``(range_m[i], bearing_rad[i])`` in that order.
    ``ids`` are landmark ids known to the sensor (known association), else ``None``.
    ``radius_m`` is the fitted radius of a lidar cylinder (NaN where not measured).
    ``single_cov`` is one measurement's own spread where ``cov`` is inflated for errors that
    successive sightings share (:class:`~twinslam.frontend.noise.RangeBearingNoise`); ``None``
    means it is ``cov`` itself.  ``kinds`` are :class:`LandmarkKind` codes per observation
    (``None``: every observation is a cylinder).  Tests of which landmark a measurement came
    from take :meth:`one_measurement_cov`; updates and factors take ``cov``.
    """

    stamp_ns: int
    range_m: FloatArray
    bearing_rad: FloatArray
    cov: FloatArray
    ids: IntArray | None = None
    radius_m: FloatArray | None = None
    single_cov: FloatArray | None = None
    kinds: IntArray | None = None

    def __len__(self) -> int:
        return len(self.range_m)

    def kind_array(self) -> IntArray:
        """The :class:`LandmarkKind` code of every observation."""
        return kind_codes(self.kinds, len(self))

    def take(self, indices: IntArray, ids: IntArray | None = None) -> Observations:
        """The observations ``indices`` (in that order), with ``ids`` instead of their own when
        given (one per index)."""
        i = np.asarray(indices, dtype=np.int64)

        def pick(a: FloatArray | IntArray | None) -> Any:
            return None if a is None else np.asarray(a)[i]

        return Observations(
            self.stamp_ns,
            np.asarray(self.range_m, dtype=np.float64)[i],
            np.asarray(self.bearing_rad, dtype=np.float64)[i],
            np.asarray(self.cov, dtype=np.float64).reshape(-1, 2, 2)[i],
            ids=pick(self.ids) if ids is None else np.asarray(ids, dtype=np.int64),
            radius_m=pick(self.radius_m),
            single_cov=pick(self.single_cov),
            kinds=pick(self.kinds),
        )

    @staticmethod
    def concatenate(stamp_ns: int, parts: Sequence[Observations]) -> Observations:
        """One batch of the observations of several detectors at the same stamp (kinds kept;
        ids and radii where every part has them, NaN radii where a part has none)."""
        if len(parts) == 1:
            return parts[0]
        radius = [p.radius_m if p.radius_m is not None else np.full(len(p), np.nan)
                  for p in parts]
        ids = None
        if all(p.ids is not None for p in parts):
            ids = np.concatenate([np.asarray(p.ids) for p in parts]).astype(np.int64)
        single = None
        if any(p.single_cov is not None for p in parts):
            single = np.concatenate([p.one_measurement_cov().reshape(-1, 2, 2) for p in parts])
        return Observations(
            stamp_ns,
            np.concatenate([np.asarray(p.range_m, dtype=np.float64) for p in parts]),
            np.concatenate([np.asarray(p.bearing_rad, dtype=np.float64) for p in parts]),
            np.concatenate([np.asarray(p.cov, dtype=np.float64).reshape(-1, 2, 2)
                            for p in parts]),
            ids=ids,
            radius_m=np.concatenate(radius).astype(np.float64),
            single_cov=single,
            kinds=np.concatenate([p.kind_array() for p in parts]),
        )

    def validate(self, *, error: type[TwinslamError] = InputError) -> None:
        """The one check of a batch of observations, made by every part that consumes one:
        ``range_m`` and ``bearing_rad`` of shape ``(k,)``, finite, ranges ``> 0``; ``cov`` of
        shape ``(k, 2, 2)``, each symmetric positive definite; ``ids`` (if any) of shape
        ``(k,)``.  Raises ``error`` (a back end passes its own input error) naming the stamp and
        the observation."""
        where = f"observations at {self.stamp_ns} ns"
        r = np.asarray(self.range_m, dtype=np.float64)
        b = np.asarray(self.bearing_rad, dtype=np.float64)
        c = np.asarray(self.cov, dtype=np.float64)
        k = len(r)
        if r.shape != (k,) or b.shape != (k,):
            raise error(
                f"{where}: range_m {r.shape} and bearing_rad {b.shape} must be equal 1-D arrays"
            )
        if c.shape != (k, 2, 2):
            raise error(f"{where}: cov must have shape ({k}, 2, 2), got {c.shape}")
        if self.ids is not None and np.shape(self.ids) != (k,):
            raise error(f"{where}: ids must have shape ({k},), got {np.shape(self.ids)}")
        if self.kinds is not None:
            if np.shape(self.kinds) != (k,):
                raise error(f"{where}: kinds must have shape ({k},), got {np.shape(self.kinds)}")
            known = np.isin(self.kinds, [int(v) for v in LandmarkKind])
            if not known.all():
                i = int(np.flatnonzero(~known)[0])
                raise error(f"{where}: kind {self.kinds[i]} of observation {i} is no LandmarkKind")
        if k == 0:
            return
        for name, arr in (("range_m", r), ("bearing_rad", b)):
            bad = ~np.isfinite(arr)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise error(f"{where}: {name} of observation {i} is not finite ({arr[i]})")
        if (r <= 0).any():
            i = int(np.flatnonzero(r <= 0)[0])
            raise error(f"{where}: range_m of observation {i} is {r[i]} (must be > 0)")
        check_covariances_2x2(c, where, error=error)
        if self.single_cov is not None:
            if np.shape(self.single_cov) != (k, 2, 2):
                raise error(f"{where}: single_cov must have shape ({k}, 2, 2)")
            check_covariances_2x2(self.single_cov, f"{where} (single_cov)", error=error)

    def one_measurement_cov(self) -> FloatArray:
        """``single_cov`` where given, else ``cov``: one measurement's own spread."""
        return self.cov if self.single_cov is None else self.single_cov

    def check_associations(
        self,
        associations: Sequence[Association],
        mapped: Collection[int],
        *,
        error: type[TwinslamError] = InputError,
        source: str = "associations",
    ) -> list[Association]:
        """The one rule for a batch of decisions, which every back end obeys: exactly one
        :class:`Association` per observation; a ``MATCHED`` names a landmark in ``mapped`` (the
        map *before* this batch: a landmark created ``NEW`` in the same batch cannot also be
        matched, since no policy could have compared an observation with it); a ``NEW`` with an
        id names one that is neither mapped nor created twice.  Returns the decisions in
        observation order; raises ``error`` otherwise."""
        where = f"{source} for observations at {self.stamp_ns} ns"
        k = len(self)
        by_index: dict[int, Association] = {}
        new_ids: set[int] = set()
        for a in associations:
            if not 0 <= a.index < k:
                raise error(f"{where}: index {a.index} outside 0..{k - 1}")
            if a.index in by_index:
                raise error(f"{where}: observation {a.index} associated twice")
            by_index[a.index] = a
            if a.decision is Decision.MATCHED:
                if a.landmark_id is None:
                    raise error(f"{where}: observation {a.index} MATCHED without a landmark id")
                if a.landmark_id not in mapped:
                    also = " (a landmark created NEW in this batch)" if any(
                        b.decision is Decision.NEW and b.landmark_id == a.landmark_id
                        for b in associations
                    ) else ""
                    raise error(
                        f"{where}: observation {a.index} matched to landmark {a.landmark_id}, "
                        f"which is not in the map{also}"
                    )
            elif a.decision is Decision.NEW and a.landmark_id is not None:
                if a.landmark_id in mapped or a.landmark_id in new_ids:
                    raise error(
                        f"{where}: observation {a.index} would create landmark {a.landmark_id}, "
                        "which already exists"
                    )
                new_ids.add(a.landmark_id)
        missing = sorted(set(range(k)) - set(by_index))
        if missing:
            raise error(f"{where}: no decision for observations {missing}")
        return [by_index[i] for i in range(k)]

    def points(self) -> FloatArray:
        """The observations as ``(k, 2)`` points in the base frame."""
        return np.column_stack(
            [self.range_m * np.cos(self.bearing_rad), self.range_m * np.sin(self.bearing_rad)]
        )


class Decision(enum.Enum):
    """What an association policy (and then a back end) did with one observation."""

    MATCHED = "matched"
    NEW = "new"
    REJECTED = "rejected"


@dataclass(frozen=True, slots=True)
class Association:
    """A policy's decision for observation ``index``.

    ``landmark_id`` is the matched landmark for ``MATCHED``; for ``NEW`` it is the sensor's id
    under known association and ``None`` otherwise (the back end then assigns one).
    ``distance`` is what the decision was based on: squared Mahalanobis distance for the
    Mahalanobis policies, metres for ``nearest``, ``None`` for ``known``.
    """

    index: int
    decision: Decision
    landmark_id: int | None
    distance: float | None = None


@dataclass(frozen=True, slots=True)
class ObservationOutcome:
    """The result of one observation in an update.

    For a match: the innovation ``z - h(x)`` (bearing wrapped), its covariance ``S`` and the
    squared Mahalanobis distance ``d2 = y^T S^-1 y`` at the point of linearisation.
    """

    index: int
    decision: Decision
    landmark_id: int | None
    innovation: FloatArray | None = None
    innovation_cov: FloatArray | None = None
    mahalanobis_sq: float | None = None


@dataclass(frozen=True, slots=True)
class UpdateReport:
    """Everything an update did, observation by observation."""

    stamp_ns: int
    outcomes: tuple[ObservationOutcome, ...]

    def count(self, decision: Decision) -> int:
        return sum(1 for o in self.outcomes if o.decision is decision)

    def matched(self) -> list[ObservationOutcome]:
        return [o for o in self.outcomes if o.decision is Decision.MATCHED]


@dataclass(frozen=True, slots=True)
class Estimate:
    """A back end's belief at ``stamp_ns``: the map-frame pose, landmarks and covariances.

    ``pose_cov`` is 3x3 in the world frame, order ``[x, y, theta]``; ``landmark_covs`` is
    ``(m, 2, 2)``.  ``map_to_odom`` is ``T_map_odom = T_map_base @ inverse(T_odom_base)``.
    """

    stamp_ns: int
    pose: Pose2
    pose_cov: FloatArray
    landmark_ids: IntArray
    landmarks: FloatArray
    landmark_covs: FloatArray
    map_to_odom: Pose2 = field(default_factory=Pose2.identity)
    #: :class:`LandmarkKind` codes of the landmarks (``None``: all cylinders)
    landmark_kinds: IntArray | None = None

    def landmark(self, landmark_id: int) -> FloatArray:
        (idx,) = np.flatnonzero(self.landmark_ids == landmark_id)
        out: FloatArray = self.landmarks[int(idx)]
        return out


@dataclass(frozen=True, slots=True)
class TrajectoryPoint:
    """One pose of an estimated trajectory with its 3x3 world-frame ``[x, y, theta]`` covariance."""

    stamp_ns: int
    pose: Pose2
    cov: FloatArray


def as_float_array(values: Sequence[float] | FloatArray, name: str) -> FloatArray:
    """A float64 copy of ``values``; ``name`` is used in nothing but error messages."""
    try:
        out: FloatArray = np.array(values, dtype=np.float64)
        return out
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name}: expected numbers, got {values!r}") from exc

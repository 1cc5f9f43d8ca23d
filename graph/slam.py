"""Landmark SLAM as a factor graph, solved online by iSAM2.

The problem is the EKF's (``ekf/``), written as a graph (Dellaert & Kaess, *Factor Graphs for
Robot Perception*, 2017, chapters 2-5; Kaess et al., "iSAM2: Incremental smoothing and mapping
using the Bayes tree", IJRR 2012):

- variables ``X(i)`` (``Pose2``, one per keyframe) and ``L(j)`` (``Point2``, one per landmark),
  keys from ``gtsam.symbol_shorthand``;
- a ``PriorFactorPose2`` on ``X(0)``: the initial world-frame covariance rotated into GTSAM's
  body-frame tangent space (:func:`~twinslam.graph.noise.world_to_tangent_cov`);
- a ``BetweenFactorPose2`` between consecutive keyframes: the composition of the same
  :class:`OdometryStep`\\ s the EKF predicts with (:mod:`twinslam.graph.keyframes`), its
  covariance expressed in the tangent space at the end of the increment
  (:func:`~twinslam.graph.noise.increment_tangent_cov`);
- a ``BearingRangeFactor2D`` per associated observation, noise from the observation's own
  (range, bearing) covariance in GTSAM's (bearing, range) order, optionally robust;
- a ``PoseRotationPrior2D`` per structural-compass heading (:meth:`GraphSlam.update_heading`).

**iSAM2 use.**  Each ``update`` receives only the new factors and values of one keyframe (the
accumulated graph is kept separately for the batch smoother and for rebuilding); while running
only the latest pose is read (``calculateEstimatePose2``); the whole estimate is read at the end.

**Association.**  The same front-end policies as the EKF, fed with this graph's own candidate
belief (:mod:`twinslam.graph.belief`), unless ``update`` is given the decisions.

**Batch.**  :meth:`GraphSlam.batch` solves the whole kept graph by Levenberg-Marquardt and, if
configured, re-checks the online matches and places rejected observations
(:mod:`twinslam.graph.batch`).

**Failures.**  Everything is validated before GTSAM sees it (:class:`GraphInputError`); a
``RuntimeError`` from GTSAM (e.g. an indeterminant system from an under-constrained landmark) is
translated into :class:`GraphSolveError` after iSAM2 is rebuilt from the kept factors and
values (:mod:`twinslam.graph.isam`).  Either way the graph is unchanged.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from twinslam.frontend.association import Association, AssociationPolicy, LandmarkBelief
from twinslam.frontend.association.belief import LandmarkKinds
from twinslam.frontend.association.duplicates import merge_diagnostics
from twinslam.frontend.backend import diagnostics_of
from twinslam.frontend.checks import check_covariance, require_finite, require_positive
from twinslam.frontend.consistency import ConsistencyRecord
from twinslam.frontend.lines import HeadingObservation
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import (
    Decision,
    Estimate,
    FloatArray,
    IntArray,
    ObservationOutcome,
    Observations,
    OdometryStep,
    TrajectoryPoint,
    UpdateReport,
)
from twinslam.graph.batch import GraphBatchSolution, HeldRecord, smooth
from twinslam.graph.belief import PreGate, candidate_belief, matched_outcome
from twinslam.graph.config import GraphConfig, RobustKernel
from twinslam.graph.errors import (
    GraphBrokenError,
    GraphInputError,
    GraphSolveError,
    describe_gtsam_error,
)
from twinslam.graph.isam import KeptIsam2
from twinslam.graph.keyframes import KeyframePolicy, PendingOdometry, check_step
from twinslam.graph.merging import GraphMerger
from twinslam.graph.noise import (
    floor_covariance,
    from_gtsam,
    range_bearing_factor,
    tangent_to_world_cov,
    to_gtsam,
    world_to_tangent_cov,
)
from twinslam.graph.residuals import ResidualMonitor
from twinslam.graph.solution import read_landmarks, read_trajectory

__all__ = ["GraphConfig", "GraphSlam", "RobustKernel"]

log = logging.getLogger(__name__)


class GraphSlam:
    """iSAM2 landmark graph implementing the :class:`~twinslam.frontend.backend.Backend` protocol
    and the ``HeadingUpdates``, ``Smoother`` and ``ConsistencyReport`` capabilities (the last:
    its landmark factors' normalised residuals, :mod:`twinslam.graph.residuals`, report only).

    ``initial_cov`` is the world-frame ``[x, y, theta]`` covariance of ``initial_pose`` (the
    same the EKF starts from; positive semi-definite, zero variances floored at
    ``increment_cov_floor``).  ``policy`` associates observations with this graph's belief
    unless ``update`` is given associations (shared-association mode).
    """

    name = "graph"

    def __init__(
        self,
        config: GraphConfig | None = None,
        *,
        initial_pose: Pose2,
        initial_cov: FloatArray,
        policy: AssociationPolicy,
    ) -> None:
        self.config = config or GraphConfig()
        self._policy = policy
        self._keyframes = KeyframePolicy(
            self.config.keyframe_distance_m, self.config.keyframe_angle_rad
        )
        self._pre_gate = PreGate(self.config.candidate_gate_m, self.config.candidate_sigmas)
        require_finite(
            "initial_pose", error=GraphInputError,
            x=initial_pose.x, y=initial_pose.y, theta=initial_pose.theta,
        )
        # positive semi-definite like the EKF's; an exactly known direction (zero variance) is
        # floored as the odometry is (a Gaussian prior cannot hold an infinite information)
        cov_w = floor_covariance(
            check_covariance(initial_cov, 3, "initial_cov", definite=False, error=GraphInputError),
            self.config.increment_cov_floor,
        )
        self._kept = KeptIsam2(self.config)
        self._stamps: list[int | None] = [None]  # keyframe stamps; X(0)'s known at first data
        self._latest = initial_pose  # estimate of the last keyframe
        self._pending = PendingOdometry()
        self._odom_pose = initial_pose
        self._odom_stamp_ns: int | None = None
        self._stamp_ns: int | None = None
        self._landmark_ids: list[int] = []  # L(j) holds landmark id _landmark_ids[j]
        self._landmark_index: dict[int, int] = {}
        self._kinds = LandmarkKinds()
        # landmarks mapped twice: merged after each update (graph/merging.py)
        self._merger = (
            GraphMerger(self.config.merge_gate_d2)
            if self.config.merge_gate_d2 is not None and policy.name != "known"
            else None
        )
        self._record = HeldRecord()  # what the batch smoother revisits
        self._version = 0
        self._estimate_cache: tuple[int, Estimate] | None = None
        self._solution_cache: (
            tuple[int, FloatArray, tuple[IntArray, FloatArray, FloatArray]] | None
        ) = None
        self._residuals = ResidualMonitor(self.config.consistency)  # report only
        #: Wall time [s] of the last iSAM2 update together with the latest-pose estimate.
        self.last_isam_s = 0.0

        graph = gtsam.NonlinearFactorGraph()
        graph.add(
            gtsam.PriorFactorPose2(
                X(0),
                to_gtsam(initial_pose),
                gtsam.noiseModel.Gaussian.Covariance(world_to_tangent_cov(initial_pose, cov_w)),
            )
        )
        values = gtsam.Values()
        values.insert(X(0), to_gtsam(initial_pose))
        self._solve(graph, values)
        self._commit(graph, values)

    # ----------------------------------------------------------------------------------------
    # Backend protocol
    # ----------------------------------------------------------------------------------------

    def predict(self, step: OdometryStep) -> None:
        """Compose ``step`` into the odometry since the last keyframe; add a pose when due."""
        check_step(step, self._odom_stamp_ns)
        pending = self._pending.add(step)
        first_stamp = self._stamps[0] if self._stamps[0] is not None else step.prev_stamp_ns
        if self._keyframes.due(pending):
            graph, values = self._keyframe_factors(pending)
            t0 = time.perf_counter()
            self._solve(graph, values)
            self._commit_keyframe(graph, values, step.stamp_ns)
            self.last_isam_s = time.perf_counter() - t0
            self._pending = PendingOdometry()
        else:
            self._pending = pending
        self._stamps[0] = first_stamp
        self._odom_pose = step.odom_pose
        self._odom_stamp_ns = step.stamp_ns
        self._stamp_ns = max(step.stamp_ns, self._stamp_ns or step.stamp_ns)
        self._version += 1

    def update(
        self, observations: Observations, associations: Sequence[Association] | None = None
    ) -> UpdateReport:
        """Add a keyframe at this time (if the robot moved) and a factor per associated observation.

        With ``associations`` given (shared-association mode) they are used as they are, under
        the one rule of :meth:`Observations.check_associations` (a ``MATCHED`` id must be mapped
        before this batch; a ``NEW`` id is used for the new landmark, or one is assigned when
        ``None``).  Raises :class:`GraphInputError` / :class:`GraphSolveError` with the graph
        unchanged.
        """
        obs = observations
        obs.validate(error=GraphInputError)
        stamp = self._odom_stamp_ns if self._odom_stamp_ns is not None else obs.stamp_ns
        new_keyframe = not self._pending.empty
        pose = self._latest @ self._pending.delta
        belief: LandmarkBelief | None
        if associations is None:
            sensor_ids = set(obs.ids.tolist()) if obs.ids is not None else set()
            belief = self._belief(pose, sensor_ids, obs)
            chosen = obs.check_associations(
                list(self._policy.associate(obs, belief)), self._landmark_index,
                error=GraphInputError, source=f"policy {self._policy.name!r}",
            )
        else:
            chosen = obs.check_associations(
                associations, self._landmark_index,
                error=GraphInputError, source="given associations",
            )
            matched = {
                a.landmark_id
                for a in chosen
                if a.decision is Decision.MATCHED and a.landmark_id is not None
            }
            belief = self._belief(pose, matched) if matched else None

        graph, values, pose_key = self._open_keyframe(new_keyframe)
        points = obs.points()
        # First the landmarks this update creates (first observation of each id seeds it) ...
        created: dict[int, int] = {}  # landmark id -> index j, made in this update
        new_ids: dict[int, int] = {}  # observation index -> landmark id, for NEW decisions
        next_id = max(self._landmark_ids, default=-1) + 1
        for a in chosen:
            if a.decision is not Decision.NEW:
                continue
            lid = a.landmark_id if a.landmark_id is not None else next_id
            if lid not in created:
                self._kinds.add(lid, obs, a.index)
                created[lid] = len(self._landmark_ids) + len(created)
                values.insert(L(created[lid]), pose.apply(points[a.index]))
            new_ids[a.index] = lid
            next_id = max(next_id, lid + 1)
        # ... then one factor per associated observation.
        outcomes: list[ObservationOutcome] = []
        matched_at: list[tuple[int, int, int]] = []  # (observation, landmark index, factor)
        judged: list[tuple[gtsam.BearingRangeFactor2D, int, int]] = []  # matched, for residuals
        for a in chosen:
            i = a.index
            if a.decision is Decision.REJECTED:
                outcomes.append(ObservationOutcome(i, Decision.REJECTED, a.landmark_id))
                continue
            if a.decision is Decision.MATCHED:
                assert a.landmark_id is not None  # checked by check_associations
                lid, j = a.landmark_id, self._landmark_index[a.landmark_id]
                outcomes.append(matched_outcome(i, lid, obs, belief))
                matched_at.append((i, j, graph.size()))
            else:
                lid = new_ids[i]
                j = created[lid]
                outcomes.append(ObservationOutcome(i, Decision.NEW, lid))
            r, b = float(obs.range_m[i]), float(obs.bearing_rad[i])
            factor = self._factor(pose_key, L(j), r, b, obs.cov[i])
            graph.add(factor)
            if a.decision is Decision.MATCHED:
                judged.append((factor, pose_key, L(j)))

        if graph.size() > 0:
            self._apply(graph, values, created, new_keyframe, pose_key, stamp)
            self._residuals.observe(self._isam, obs.stamp_ns, judged)
        if self._holds(associations):
            base = self._kept.graph.size() - graph.size()  # _commit appended them in order
            recheck = [(i, j, base + t) for i, j, t in matched_at]
            self._record.add_frame(
                obs, outcomes, pose_key, self._landmark_index,
                recheck if self.config.batch_recheck_matches else (),
            )
        if self._merger is not None and associations is None:
            assert belief is not None
            self._merge_duplicates(obs.stamp_ns, outcomes, belief)
        self._advance_to(obs.stamp_ns)
        return UpdateReport(obs.stamp_ns, tuple(outcomes))

    def heading(self) -> tuple[float, float]:
        """The heading estimate and its variance at the current time: the last keyframe's
        marginal heading variance (the same in GTSAM's body frame and the world frame) plus
        that of the odometry since (heading variance adds under composition)."""
        pose = self._latest @ self._pending.delta
        var = float(self._isam.marginalCovariance(self._last_key())[2, 2])
        if not self._pending.empty:
            var += float(self._pending.cov[2, 2])
        return pose.theta, var

    def update_heading(self, heading: HeadingObservation) -> ObservationOutcome:
        """Add a direct measurement of the map-frame heading (a structural compass) as a
        ``PoseRotationPrior2D`` on the keyframe at this time (made if the robot moved): error
        ``Log(R(z)^-1 R(theta))`` with variance ``heading.var``, the factor-graph form of the
        EKF's scalar heading update.

        The outcome carries the innovation against the current estimate and the ``d2`` the
        compass gated with.  Raises :class:`GraphInputError` / :class:`GraphSolveError` with the
        graph unchanged.
        """
        z, var = float(heading.heading_rad), float(heading.var)
        owner = f"heading observation at {heading.stamp_ns} ns"
        require_finite(owner, error=GraphInputError, heading_rad=z)
        require_positive(owner, error=GraphInputError, var=var)
        stamp = self._odom_stamp_ns if self._odom_stamp_ns is not None else heading.stamp_ns
        new_keyframe = not self._pending.empty
        pose = self._latest @ self._pending.delta
        graph, values, pose_key = self._open_keyframe(new_keyframe)
        noise = gtsam.noiseModel.Isotropic.Sigma(1, math.sqrt(var))
        graph.add(gtsam.PoseRotationPrior2D(pose_key, gtsam.Rot2(z), noise))
        self._apply(graph, values, {}, new_keyframe, pose_key, stamp)
        self._advance_to(heading.stamp_ns)
        y = wrap_angle(z - pose.theta)
        return ObservationOutcome(
            -1, Decision.MATCHED, None, np.array([y]), None, heading.mahalanobis_sq
        )

    def estimate(self) -> Estimate:
        """Current pose (last keyframe composed with the odometry since), map and marginals.

        ``pose_cov`` is world-frame ``[x, y, theta]``: the keyframe's body-frame marginal,
        propagated through the pending odometry, rotated by the current heading.
        """
        if self._estimate_cache is not None and self._estimate_cache[0] == self._version:
            return self._estimate_cache[1]
        # the iSAM2 part (keyframe marginal, map) changes only when iSAM2 does
        if self._solution_cache is None or self._solution_cache[0] != self._kept.solves:
            landmarks = self._landmarks(
                lambda j: np.asarray(self._isam.calculateEstimatePoint2(L(j))),
                lambda j: np.asarray(self._isam.marginalCovariance(L(j))),
            )
            cov_last = np.asarray(self._isam.marginalCovariance(self._last_key()))
            self._solution_cache = (self._kept.solves, cov_last, landmarks)
        _, cov_last, (ids, points, covs) = self._solution_cache
        pose, cov = self._pending.carry(self._latest, cov_last)
        est = self._make_estimate(pose, cov, ids, points, covs)
        self._estimate_cache = (self._version, est)
        return est

    def trajectory(self) -> list[TrajectoryPoint]:
        """The current smoothed keyframe trajectory (iSAM2), world-frame marginal covariances."""
        values = self._isam.calculateEstimate()
        return self._trajectory_from(values, lambda k: np.asarray(self._isam.marginalCovariance(k)))

    def batch(self) -> GraphBatchSolution:
        """Levenberg-Marquardt over the whole graph, warm-started from iSAM2's estimate, with
        the re-check and re-association :class:`GraphConfig` asks for
        (:func:`~twinslam.graph.batch.smooth`).  The iSAM2 state is not changed; marginals come
        from ``gtsam.Marginals`` at the solution."""
        try:
            s = smooth(
                self.config, self._kept.graph, self._isam.calculateEstimate(), self._record,
                self._landmark_ids, self._factor, self._active(),
            )
        except RuntimeError as exc:
            message = describe_gtsam_error(exc, dict(enumerate(self._landmark_ids)))
            raise GraphSolveError(f"batch solve failed: {message}") from exc
        last = self._last_key()
        latest = from_gtsam(s.values.atPose2(last))
        pose, cov = self._pending.carry(latest, np.asarray(s.marginals.marginalCovariance(last)))
        ids, points, covs = self._landmarks(
            lambda j: np.asarray(s.values.atPoint2(L(j))),
            lambda j: np.asarray(s.marginals.marginalCovariance(L(j))),
        )
        trajectory = self._trajectory_from(
            s.values, lambda k: np.asarray(s.marginals.marginalCovariance(k))
        )
        return GraphBatchSolution(
            tuple(trajectory),
            self._make_estimate(pose, cov, ids, points, covs),
            s.diagnostics,
            s.reassociated,
            s.unmatched,
        )

    # ----------------------------------------------------------------------------------------
    # inspection
    # ----------------------------------------------------------------------------------------

    def belief(self, observations: Observations | None = None) -> LandmarkBelief:
        """The belief association policies get: at the current pose, with ``H Sigma H^T``.

        With ``observations`` only the candidates of the Euclidean pre-gate (and landmarks whose
        id the sensor reports) are included, as in :meth:`update`; without, every landmark.
        """
        pose = self._latest @ self._pending.delta
        if observations is None:
            return self._belief(pose, set(self._landmark_ids))
        observations.validate(error=GraphInputError)
        ids = set(observations.ids.tolist()) if observations.ids is not None else set()
        return self._belief(pose, ids, observations)

    @property
    def keyframe_count(self) -> int:
        return len(self._stamps)

    def consistency(self) -> ConsistencyRecord:
        """The monitor of the landmark factors' normalised residuals (report only,
        :mod:`twinslam.graph.residuals`)."""
        return self._residuals.record()

    def diagnostics(self) -> dict[str, float]:
        """The association policy's own counts (e.g. the joint searches cut short) and the
        merges of duplicate landmarks (:func:`merge_diagnostics`)."""
        merges = merge_diagnostics(self._merger.merges) if self._merger is not None else {}
        return {**diagnostics_of(self._policy), **merges}

    @property
    def landmark_count(self) -> int:
        return len(self._active())

    def factor_graph(self) -> gtsam.NonlinearFactorGraph:
        """A copy of every factor given to iSAM2 (prior, odometry, landmarks), in order."""
        out: gtsam.NonlinearFactorGraph = self._kept.graph.clone()
        return out

    def seed_values(self) -> gtsam.Values:
        """A copy of every variable's initial guess (what iSAM2 received)."""
        return gtsam.Values(self._kept.seeds)

    def isam_factor_count(self) -> int:
        """Number of factors iSAM2 holds (equals ``factor_graph().size()``: no duplicates)."""
        return int(self._isam.getFactorsUnsafe().nrFactors())

    def pose_key(self, index: int) -> int:
        """GTSAM key of keyframe ``index``."""
        if not 0 <= index < len(self._stamps):
            raise GraphInputError(f"no keyframe {index} (have {len(self._stamps)})")
        return int(X(index))

    def landmark_key(self, landmark_id: int) -> int:
        """GTSAM key of the landmark with id ``landmark_id``."""
        if landmark_id not in self._landmark_index:
            raise GraphInputError(f"no landmark with id {landmark_id}")
        return int(L(self._landmark_index[landmark_id]))

    # ----------------------------------------------------------------------------------------
    # building and solving
    # ----------------------------------------------------------------------------------------

    @property
    def _isam(self) -> gtsam.ISAM2:
        return self._kept.isam

    def _last_key(self) -> int:
        return int(X(len(self._stamps) - 1))

    def _belief(
        self, pose: Pose2, wanted_ids: set[int], obs: Observations | None = None
    ) -> LandmarkBelief:
        """The candidate belief at ``pose`` (:func:`~twinslam.graph.belief.candidate_belief`);
        with ``obs`` the pre-gate adds the landmarks near an observation."""
        return self._kinds.label(candidate_belief(
            self._isam, self._landmark_ids, self._last_key(), self._pending, pose, wanted_ids,
            obs, self._pre_gate if obs is not None else None,
            self._merger.merged if self._merger is not None else (),
        ))

    def _active(self) -> list[int]:
        """Indices ``j`` of the landmarks ``L(j)`` in the map (not merged into another)."""
        n = len(self._landmark_ids)
        return self._merger.active(n) if self._merger is not None else list(range(n))

    def _merge_duplicates(
        self, stamp_ns: int, outcomes: Sequence[ObservationOutcome], belief: LandmarkBelief
    ) -> None:
        """Record the frame's landmarks; merge the duplicates among the landmarks near it (its
        belief's candidates and what it observed) by equality factors
        (:mod:`twinslam.graph.merging`).  A merge iSAM2 refuses is logged and not made."""
        merger = self._merger
        assert merger is not None
        seen = [
            o.landmark_id for o in outcomes
            if o.decision is not Decision.REJECTED and o.landmark_id is not None
        ]
        merger.observed(seen)
        index = self._landmark_index
        near = {index[int(i)] for i in belief.landmark_ids} | {index[i] for i in seen}
        pairs = merger.pairs(
            self._isam, self._landmark_ids, self._kinds.of(self._landmark_ids), near
        )
        if not pairs:
            return
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for kept, removed, _ in pairs:
            graph.add(merger.factor(kept, removed))
        try:
            self._solve(graph, values)
        except GraphSolveError as exc:
            log.warning("merging landmarks %s failed: %s", pairs, exc)
            return
        self._commit(graph, values)
        self._latest = from_gtsam(self._isam.calculateEstimatePose2(self._last_key()))
        for kept, removed, d2 in pairs:
            merger.commit(stamp_ns, self._landmark_ids, kept, removed, d2)
            del self._landmark_index[self._landmark_ids[removed]]
        self._version += 1

    def _holds(self, associations: Sequence[Association] | None) -> bool:
        """Whether rejected observations are kept for the batch re-association."""
        return (
            self.config.batch_reassociation_gate_d2 > 0
            and associations is None
            and self._policy.name != "known"
        )

    def _factor(
        self, pose_key: int, landmark_key: int, range_m: float, bearing_rad: float, cov: FloatArray
    ) -> gtsam.BearingRangeFactor2D:
        c = self.config
        return range_bearing_factor(
            pose_key, landmark_key, range_m, bearing_rad, cov, c.robust_kernel, c.robust_k
        )

    def _open_keyframe(
        self, new_keyframe: bool
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, int]:
        """The new factors and values of an update and the key of the pose they attach to: a
        new keyframe after the pending odometry, or the last keyframe if the robot has not
        moved since."""
        if new_keyframe:
            graph, values = self._keyframe_factors(self._pending)
            return graph, values, X(len(self._stamps))
        return gtsam.NonlinearFactorGraph(), gtsam.Values(), self._last_key()

    def _keyframe_factors(
        self, pending: PendingOdometry
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """Between factor and seed for a new keyframe after ``pending`` (nothing is applied)."""
        k = len(self._stamps)
        cov = floor_covariance(pending.cov, self.config.increment_cov_floor)
        graph = gtsam.NonlinearFactorGraph()
        graph.add(
            gtsam.BetweenFactorPose2(
                X(k - 1), X(k), to_gtsam(pending.delta), gtsam.noiseModel.Gaussian.Covariance(cov)
            )
        )
        values = gtsam.Values()
        values.insert(X(k), to_gtsam(self._latest @ pending.delta))
        return graph, values

    def _apply(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        created: dict[int, int],
        new_keyframe: bool,
        pose_key: int,
        stamp_ns: int,
    ) -> None:
        """Solve with the new factors and keep them (or raise with the graph unchanged)."""
        t0 = time.perf_counter()
        self._solve(graph, values, created)
        if new_keyframe:
            self._commit_keyframe(graph, values, stamp_ns, landmarks=created)
        else:
            self._commit(graph, values, landmarks=created)
            self._latest = from_gtsam(self._isam.calculateEstimatePose2(pose_key))
        self.last_isam_s = time.perf_counter() - t0
        self._pending = PendingOdometry()

    def _solve(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        created: dict[int, int] | None = None,
    ) -> None:
        """One iSAM2 update with only the new factors/values (:class:`KeptIsam2`); on failure
        the graph is as before and :class:`GraphSolveError` is raised.  ``created`` maps the
        ids of landmarks new in this update to their index (for messages)."""
        names = {j: lid for lid, j in (created or {}).items()}
        names.update(enumerate(self._landmark_ids))
        try:
            self._kept.update(graph, values, names)
        except GraphSolveError as exc:
            self._version += 1
            if self._kept.graph.size() > 0 and not isinstance(exc, GraphBrokenError):
                self._latest = from_gtsam(self._isam.calculateEstimatePose2(self._last_key()))
            raise

    def _commit(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        landmarks: dict[int, int] | None = None,
    ) -> None:
        self._kept.keep(graph, values)
        for lid, j in sorted((landmarks or {}).items(), key=lambda kv: kv[1]):
            assert j == len(self._landmark_ids)
            self._landmark_index[lid] = j
            self._landmark_ids.append(lid)

    def _commit_keyframe(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        stamp_ns: int,
        landmarks: dict[int, int] | None = None,
    ) -> None:
        self._commit(graph, values, landmarks)
        self._stamps.append(stamp_ns)
        self._latest = from_gtsam(self._isam.calculateEstimatePose2(self._last_key()))

    # ----------------------------------------------------------------------------------------
    # reading a solution
    # ----------------------------------------------------------------------------------------

    def _advance_to(self, stamp_ns: int) -> None:
        if self._stamps[0] is None:
            self._stamps[0] = stamp_ns
        self._stamp_ns = max(stamp_ns, self._stamp_ns or stamp_ns)
        self._version += 1

    def _make_estimate(
        self, pose: Pose2, cov: FloatArray, ids: IntArray, points: FloatArray, covs: FloatArray
    ) -> Estimate:
        """An :class:`Estimate` from a pose with its tangent-space covariance and landmarks."""
        return Estimate(
            self._stamp_ns or 0,
            pose,
            tangent_to_world_cov(pose, cov),
            ids,
            points,
            covs,
            pose @ self._odom_pose.inverse(),
            self._kinds.of(ids),
        )

    def _landmarks(
        self, position: Callable[[int], FloatArray], covariance: Callable[[int], FloatArray]
    ) -> tuple[IntArray, FloatArray, FloatArray]:
        active = self._active()
        return read_landmarks(
            [self._landmark_ids[j] for j in active],
            lambda k: position(active[k]),
            lambda k: covariance(active[k]),
        )

    def _trajectory_from(
        self, values: gtsam.Values, covariance: Callable[[int], FloatArray]
    ) -> list[TrajectoryPoint]:
        return read_trajectory(
            values, covariance, self._stamps, self._latest, self._pending, self._odom_stamp_ns
        )

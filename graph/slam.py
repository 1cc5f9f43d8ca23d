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
  (:func:`~twinslam.graph.noise.increment_tangent_cov`); with ``odometry_calibration`` on, the
  same error against the calibrated increment, on the keyframes and one calibration variable
  ``C`` with its prior (:mod:`twinslam.graph.odometry_calibration`), in iSAM2 and the batch
  smoother or in the batch smoother only (:mod:`twinslam.graph.odometry_model`);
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

**Bookkeeping.**  The keyframes and landmarks made so far, the iSAM2 that solves for them, and
the merging of landmarks mapped twice are :class:`~twinslam.graph.variables.GraphVariables`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from twinslam.frontend.association import Association, AssociationPolicy, LandmarkBelief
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
from twinslam.graph.errors import GraphInputError, GraphSolveError, describe_gtsam_error
from twinslam.graph.keyframes import KeyframePolicy
from twinslam.graph.merging import GraphMerger
from twinslam.graph.noise import (
    floor_covariance,
    from_gtsam,
    range_bearing_factor,
    to_gtsam,
    world_to_tangent_cov,
)
from twinslam.graph.residuals import ResidualMonitor
from twinslam.graph.variables import GraphVariables

__all__ = ["GraphConfig", "GraphSlam", "RobustKernel"]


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
        # landmarks mapped twice: merged after each update (graph/merging.py)
        merger = (
            GraphMerger(self.config.merge_gate_d2)
            if self.config.merge_gate_d2 is not None and policy.name != "known"
            else None
        )
        self._vars = GraphVariables(self.config, initial_pose, merger)  # keyframes, landmarks
        self._record = HeldRecord()  # what the batch smoother revisits
        self._estimate_cache: tuple[int, Estimate] | None = None
        self._solution_cache: (
            tuple[int, FloatArray, tuple[IntArray, FloatArray, FloatArray]] | None
        ) = None
        self._residuals = ResidualMonitor(self.config.consistency)  # report only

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
        self._vars.odometry.start(graph, values)  # the calibration variable, if estimated
        self._vars.solve(graph, values)
        self._vars.commit(graph, values)

    @property
    def last_isam_s(self) -> float:
        """Wall time [s] of the last iSAM2 update together with the latest-pose estimate."""
        return self._vars.last_isam_s

    # ----------------------------------------------------------------------------------------
    # Backend protocol
    # ----------------------------------------------------------------------------------------

    def predict(self, step: OdometryStep) -> None:
        """Compose ``step`` into the odometry since the last keyframe; add a pose when due."""
        v = self._vars
        step.validate(error=GraphInputError, previous_end_ns=v.odom_stamp_ns)
        pending = v.pending.add(step)
        first_stamp = v.stamps[0] if v.stamps[0] is not None else step.prev_stamp_ns
        if self._keyframes.due(pending):
            v.add_keyframe(pending, step.stamp_ns)  # a between factor from the last keyframe
        else:
            v.pending = pending
        v.stamps[0] = first_stamp
        v.took_odometry(step)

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
        obs, v = observations, self._vars
        obs.validate(error=GraphInputError)
        stamp = v.odom_stamp_ns if v.odom_stamp_ns is not None else obs.stamp_ns
        new_keyframe = not v.pending.empty
        pose = v.pose
        belief: LandmarkBelief | None
        if associations is None:
            sensor_ids = set(obs.ids.tolist()) if obs.ids is not None else set()
            belief = self._belief(pose, sensor_ids, obs)
            chosen = obs.check_associations(
                list(self._policy.associate(obs, belief)), v.landmark_index,
                error=GraphInputError, source=f"policy {self._policy.name!r}",
            )
        else:
            chosen = obs.check_associations(
                associations, v.landmark_index,
                error=GraphInputError, source="given associations",
            )
            matched = {
                a.landmark_id
                for a in chosen
                if a.decision is Decision.MATCHED and a.landmark_id is not None
            }
            belief = self._belief(pose, matched) if matched else None

        graph, values, pose_key = v.open_keyframe(new_keyframe)
        # First the landmarks this update creates (first observation of each id seeds it) ...
        created, new_ids = v.new_landmarks(chosen, obs, pose, values)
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
                lid, j = a.landmark_id, v.landmark_index[a.landmark_id]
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
            v.apply(graph, values, created, new_keyframe, pose_key, stamp)
            self._residuals.observe(self._isam, obs.stamp_ns, judged)
        if self._holds(associations):
            base = v.kept.graph.size() - graph.size()  # commit appended them in order
            recheck = [(i, j, base + t) for i, j, t in matched_at]
            self._record.add_frame(
                obs, outcomes, pose_key, v.landmark_index,
                recheck if self.config.batch_recheck_matches else (),
            )
        if v.merger is not None and associations is None:
            assert belief is not None
            v.merge_duplicates(obs.stamp_ns, outcomes, belief)
        v.advance_to(obs.stamp_ns)
        return UpdateReport(obs.stamp_ns, tuple(outcomes))

    def heading(self) -> tuple[float, float]:
        """The heading estimate and its variance at the current time: the last keyframe's
        marginal heading variance (the same in GTSAM's body frame and the world frame) plus
        that of the odometry since (heading variance adds under composition)."""
        v = self._vars
        pose = v.pose
        var = float(self._isam.marginalCovariance(v.last_key())[2, 2])
        if not v.pending.empty:
            var += float(v.pending.cov[2, 2])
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
        v = self._vars
        stamp = v.odom_stamp_ns if v.odom_stamp_ns is not None else heading.stamp_ns
        new_keyframe = not v.pending.empty
        pose = v.pose
        graph, values, pose_key = v.open_keyframe(new_keyframe)
        noise = gtsam.noiseModel.Isotropic.Sigma(1, math.sqrt(var))
        graph.add(gtsam.PoseRotationPrior2D(pose_key, gtsam.Rot2(z), noise))
        v.apply(graph, values, {}, new_keyframe, pose_key, stamp)
        v.advance_to(heading.stamp_ns)
        y = wrap_angle(z - pose.theta)
        return ObservationOutcome(
            -1, Decision.MATCHED, None, np.array([y]), None, heading.mahalanobis_sq
        )

    def estimate(self) -> Estimate:
        """Current pose (last keyframe composed with the odometry since), map and marginals.

        ``pose_cov`` is world-frame ``[x, y, theta]``: the keyframe's body-frame marginal,
        propagated through the pending odometry, rotated by the current heading.
        """
        v = self._vars
        if self._estimate_cache is not None and self._estimate_cache[0] == v.version:
            return self._estimate_cache[1]
        # the iSAM2 part (keyframe marginal, map) changes only when iSAM2 does
        if self._solution_cache is None or self._solution_cache[0] != v.kept.solves:
            landmarks = v.landmarks(
                lambda j: np.asarray(self._isam.calculateEstimatePoint2(L(j))),
                lambda j: np.asarray(self._isam.marginalCovariance(L(j))),
            )
            cov_last = np.asarray(self._isam.marginalCovariance(v.last_key()))
            self._solution_cache = (v.kept.solves, cov_last, landmarks)
        _, cov_last, (ids, points, covs) = self._solution_cache
        pose, cov = v.pending.carry(v.latest, cov_last)
        est = v.estimate(pose, cov, ids, points, covs)
        self._estimate_cache = (v.version, est)
        return est

    def trajectory(self) -> list[TrajectoryPoint]:
        """The current smoothed keyframe trajectory (iSAM2), world-frame marginal covariances."""
        values = self._isam.calculateEstimate()
        return self._vars.trajectory(
            values, lambda k: np.asarray(self._isam.marginalCovariance(k))
        )

    def batch(self) -> GraphBatchSolution:
        """Levenberg-Marquardt over the whole graph, warm-started from iSAM2's estimate, with
        the re-check and re-association :class:`GraphConfig` asks for
        (:func:`~twinslam.graph.batch.smooth`).  The iSAM2 state is not changed; marginals come
        from ``gtsam.Marginals`` at the solution."""
        v = self._vars
        graph, start = v.odometry.batch_problem(v.kept.graph, self._isam.calculateEstimate())
        try:
            s = smooth(
                self.config, graph, start, self._record, v.landmark_ids, self._factor, v.active()
            )
        except RuntimeError as exc:
            message = describe_gtsam_error(exc, dict(enumerate(v.landmark_ids)))
            raise GraphSolveError(f"batch solve failed: {message}") from exc
        last = v.last_key()
        latest = from_gtsam(s.values.atPose2(last))
        pose, cov = v.pending.carry(latest, np.asarray(s.marginals.marginalCovariance(last)))
        ids, points, covs = v.landmarks(
            lambda j: np.asarray(s.values.atPoint2(L(j))),
            lambda j: np.asarray(s.marginals.marginalCovariance(L(j))),
        )
        trajectory = v.trajectory(s.values, lambda k: np.asarray(s.marginals.marginalCovariance(k)))
        return GraphBatchSolution(
            tuple(trajectory),
            v.estimate(pose, cov, ids, points, covs),
            {**s.diagnostics, **v.odometry.batch_report(s.values, s.marginals)},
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
        pose = self._vars.pose
        if observations is None:
            return self._belief(pose, set(self._vars.landmark_ids))
        observations.validate(error=GraphInputError)
        ids = set(observations.ids.tolist()) if observations.ids is not None else set()
        return self._belief(pose, ids, observations)

    @property
    def keyframe_count(self) -> int:
        return len(self._vars.stamps)

    def consistency(self) -> ConsistencyRecord:
        """The monitor of the landmark factors' normalised residuals (report only,
        :mod:`twinslam.graph.residuals`)."""
        return self._residuals.record()

    def diagnostics(self) -> dict[str, float]:
        """The association policy's own counts (e.g. the joint searches cut short), the
        merges of duplicate landmarks (:func:`merge_diagnostics`) and iSAM2's extra updates
        (``GraphConfig.extra_updates``) and, with ``GraphConfig.odometry_calibration`` on,
        iSAM2's estimate of the odometry calibration and its marginal standard deviations
        (:meth:`CalibrationEstimate.as_dict`)."""
        merger = self._vars.merger
        merges = merge_diagnostics(merger.merges) if merger is not None else {}
        extra = {"isam_extra_updates": float(self._vars.kept.extra_updates)}
        calibration = self._vars.odometry.online_report(self._isam)
        return {**diagnostics_of(self._policy), **merges, **extra, **calibration}

    @property
    def landmark_count(self) -> int:
        return len(self._vars.active())

    def factor_graph(self) -> gtsam.NonlinearFactorGraph:
        """A copy of every factor given to iSAM2 (prior, odometry, landmarks), in order."""
        out: gtsam.NonlinearFactorGraph = self._vars.kept.graph.clone()
        return out

    def seed_values(self) -> gtsam.Values:
        """A copy of every variable's initial guess (what iSAM2 received)."""
        return gtsam.Values(self._vars.kept.seeds)

    def isam_factor_count(self) -> int:
        """Number of factors iSAM2 holds (equals ``factor_graph().size()``: no duplicates)."""
        return int(self._isam.getFactorsUnsafe().nrFactors())

    def pose_key(self, index: int) -> int:
        """GTSAM key of keyframe ``index``."""
        if not 0 <= index < len(self._vars.stamps):
            raise GraphInputError(f"no keyframe {index} (have {len(self._vars.stamps)})")
        return int(X(index))

    def landmark_key(self, landmark_id: int) -> int:
        """GTSAM key of the landmark with id ``landmark_id``."""
        if landmark_id not in self._vars.landmark_index:
            raise GraphInputError(f"no landmark with id {landmark_id}")
        return int(L(self._vars.landmark_index[landmark_id]))

    # ----------------------------------------------------------------------------------------
    # association and factors
    # ----------------------------------------------------------------------------------------

    @property
    def _isam(self) -> gtsam.ISAM2:
        return self._vars.isam

    def _belief(
        self, pose: Pose2, wanted_ids: set[int], obs: Observations | None = None
    ) -> LandmarkBelief:
        """The candidate belief at ``pose`` (:func:`~twinslam.graph.belief.candidate_belief`);
        with ``obs`` the pre-gate adds the landmarks near an observation."""
        v = self._vars
        return v.kinds.label(candidate_belief(
            self._isam, v.landmark_ids, v.last_key(), v.pending, pose, wanted_ids,
            obs, self._pre_gate if obs is not None else None,
            v.merger.merged if v.merger is not None else (),
        ))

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

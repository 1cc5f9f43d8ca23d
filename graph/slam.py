"""Landmark SLAM as a factor graph, solved online by iSAM2 and, at the end, by batch LM.

The problem is the EKF's (``ekf/``), written as a graph (Dellaert & Kaess, "Factor Graphs for
Robot Perception", 2017, chapters 2-5; Kaess et al., "iSAM2", IJRR 2012):

- variables ``X(i)`` (``Pose2``, one per keyframe) and ``L(j)`` (``Point2``, one per landmark),
  keys from ``gtsam.symbol_shorthand``;
- a ``PriorFactorPose2`` on ``X(0)``: the initial world-frame covariance rotated into GTSAM's
  body-frame tangent space (:func:`~twinslam.graph.noise.world_to_tangent_cov`);
- a ``BetweenFactorPose2`` between consecutive keyframes: the composition of the same
  :class:`OdometryStep`\\ s the EKF predicts with, its covariance propagated to first order and
  expressed in the tangent space at the end of the increment
  (:func:`~twinslam.graph.noise.compound_increment`);
- a ``BearingRangeFactor2D`` per associated observation, noise from the observation's own
  (range, bearing) covariance in GTSAM's (bearing, range) order, optionally robust.

**iSAM2 use.**  Each ``update`` receives only the new factors and values of one keyframe (the
accumulated graph is kept separately for the batch solver and for rebuilding); while running only
the latest pose is read (``calculateEstimatePose2``); the whole estimate is read at the end.

**Association.**  The same front-end policies as the EKF, fed with this graph's own belief.  For
a new observation batch the belief covers *candidate* landmarks only: those whose current
estimate lies within a Euclidean pre-gate (``candidate_gate_m`` widened by ``candidate_sigmas``
times the pose's own uncertainty) of some observation's map-frame point, plus any landmark whose
id the sensor reports.  One ``jointMarginalCovariance`` of the
latest keyframe and the candidates gives the joint covariance ``Sigma`` (body tangent for the
pose); the odometry since that keyframe is propagated into it (``Sigma <- J Sigma J^T + C``,
``J = blkdiag(Ad(D^-1), I)``).  Then ``hph_j = H_j Sigma H_j^T`` with the range-bearing Jacobians
``H_j`` in the same chart (:func:`~twinslam.graph.noise.range_bearing_jacobians`), and
``joint_hph`` stacks the rows of several candidates over the same ``Sigma``, cross terms
included (for JCBB).  Cost per observation batch: one ``jointMarginalCovariance`` over ``1 + k``
keys (GTSAM builds the joint from Bayes-tree shortcuts and eliminates it; cubic in ``k`` only
for the small dense joint; measured here at about the cost of the iSAM2 update itself, 0.2-1 ms,
and cheaper than ``k`` separate pairwise joints), one ``marginalCovariance`` of the last keyframe
(the root of the tree: cheap) for the pre-gate's width, one ``calculateEstimatePoint2`` per mapped
landmark (~1 us each once the update's delta is computed), and vectorised 2x5 products.  It is
computed once per batch and shared by every observation of the batch and by ``joint_hph``.

**Failures.**  Everything is validated before GTSAM sees it (:class:`GraphInputError`); a
``RuntimeError`` from GTSAM (e.g. an indeterminant system from an under-constrained landmark) is
translated into :class:`GraphSolveError`, and since a failed ``ISAM2.update`` cannot be rolled
back, iSAM2 is rebuilt from the kept factors and values.  Either way the graph is unchanged.
"""

from __future__ import annotations

import logging
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from twinslam.frontend.association import Association, AssociationPolicy, LandmarkBelief
from twinslam.frontend.errors import ConfigError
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
from twinslam.graph.calibration import SCALE_KEY, scaled_factor, with_range_scale
from twinslam.graph.errors import GraphInputError, GraphSolveError
from twinslam.graph.keyframes import KeyframePolicy, PendingOdometry
from twinslam.graph.noise import (
    adjoint,
    check_covariance,
    check_covariances_2x2,
    floor_covariance,
    from_gtsam,
    range_bearing_jacobians_many,
    range_bearing_noise,
    robust,
    tangent_to_world_cov,
    to_gtsam,
    world_to_tangent_cov,
)
from twinslam.graph.reassociation import FitCriteria, HeldObservation, place, unmatch

log = logging.getLogger(__name__)

RobustKernel = Literal["none", "huber", "cauchy"]

_SYMBOL = re.compile(r"Symbol: ([a-zA-Z])(\d+)")


@dataclass(frozen=True)
class GraphConfig:
    """Parameters of the graph back end (defaults in code; YAML overrides via ``config.build``).

    - ``keyframe_distance_m`` / ``keyframe_angle_rad``: a pose is added when the robot has
      travelled / turned this much since the last one (besides one at every observation time).
    - ``relinearize_threshold`` / ``relinearize_skip``: iSAM2's relinearisation (a variable whose
      linear delta exceeds the threshold is relinearised, checked every ``skip`` updates).
    - ``candidate_gate_m`` / ``candidate_sigmas``: Euclidean pre-gate of the association
      belief (module docstring): a landmark is a candidate within ``candidate_gate_m`` plus
      ``candidate_sigmas`` times the pose's position and heading uncertainty of an observation's
      map-frame point; keep it above the reach of the association gates (10 sigmas matches a
      new-landmark gate of ``d2 = 100``).
    - ``robust_kernel`` / ``robust_k``: optional M-estimator on landmark factors, threshold in
      sigmas (1.345 is Huber's 95 %-efficiency value).
    - ``increment_cov_floor``: smallest eigenvalue [m^2 or rad^2] of an odometry factor's and
      of the prior's covariance (:func:`~twinslam.graph.noise.floor_covariance`).
    - ``batch_*``: Levenberg-Marquardt stopping rules of :meth:`GraphSlam.batch`.
    - ``factorization``: how iSAM2 eliminates: ``"qr"`` (Householder on the Jacobian) or
      ``"cholesky"`` (of the Hessian, which squares the condition number).  On real data an
      odometry interval of (nearly) zero length floors a factor's covariance at
      ``increment_cov_floor``, and Cholesky then reports an indeterminant system where QR does
      not: on MR.CLAM robot 3 Cholesky refused 84 updates, QR none.
    - ``batch_range_scale_std``: above 0, the batch smoother also estimates one range scale
      ``s`` of the whole run (every range is ``(1 + s)`` times the true one; zero-mean prior of
      this standard deviation; :mod:`twinslam.graph.calibration`).  iSAM2 is unchanged.
    - ``batch_reassociation_gate_d2`` / ``batch_reassociation_margin_d2``: with the gate above
      0, the observations the association policy rejected are offered again to the batch
      smoother, each placed with the one landmark it fits within the gate by at least the
      margin over every other (:mod:`twinslam.graph.reassociation`), in up to
      ``batch_reassociation_rounds`` rounds of placing and solving again.  Only where the graph
      associates itself with a policy other than ``known`` (an id the sensor reports names its
      landmark; given associations are kept as they are).
    - ``batch_recheck_matches``: with the re-association on, the observations the policy
      matched online are judged first by the same test at the first batch solution; one that
      does not fit its own landmark best by the margin (within the gate) is taken out and
      held with the rejected ones, which the placement then offers to every landmark
      (:mod:`twinslam.graph.reassociation`, "Matches judged again").
    - ``batch_reassociation_range_variance_scale`` / ``..._bearing_variance_scale``: the
      re-association's test (and the re-check's) takes each observation's range and bearing
      variance as these fractions of its factor's (1 by default).  Where the measurement
      covariance is inflated for errors correlated between successive sightings, the
      fractions undo the inflation: the factors must not count correlated sightings as
      independent, but the test asks how far one measurement lies from a landmark.
    """

    keyframe_distance_m: float = 0.2
    keyframe_angle_rad: float = 0.2
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 10
    candidate_gate_m: float = 2.0
    candidate_sigmas: float = 10.0
    robust_kernel: RobustKernel = "none"
    robust_k: float = 1.345
    increment_cov_floor: float = 1e-12
    batch_max_iterations: int = 100
    batch_relative_error_tol: float = 1e-10
    batch_absolute_error_tol: float = 1e-12
    factorization: Literal["qr", "cholesky"] = "qr"
    batch_range_scale_std: float = 0.0
    batch_reassociation_gate_d2: float = 0.0
    batch_reassociation_margin_d2: float = 4.0
    batch_reassociation_rounds: int = 1
    batch_recheck_matches: bool = False
    batch_reassociation_range_variance_scale: float = 1.0
    batch_reassociation_bearing_variance_scale: float = 1.0

    def __post_init__(self) -> None:
        positive = {
            "keyframe_distance_m": self.keyframe_distance_m,
            "keyframe_angle_rad": self.keyframe_angle_rad,
            "relinearize_threshold": self.relinearize_threshold,
            "candidate_gate_m": self.candidate_gate_m,
            "candidate_sigmas": self.candidate_sigmas,
            "robust_k": self.robust_k,
            "increment_cov_floor": self.increment_cov_floor,
            "batch_reassociation_range_variance_scale": (
                self.batch_reassociation_range_variance_scale
            ),
            "batch_reassociation_bearing_variance_scale": (
                self.batch_reassociation_bearing_variance_scale
            ),
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"GraphConfig.{name} must be a positive number, got {value!r}")
        for name, ivalue in (
            ("relinearize_skip", self.relinearize_skip),
            ("batch_max_iterations", self.batch_max_iterations),
            ("batch_reassociation_rounds", self.batch_reassociation_rounds),
        ):
            if ivalue < 1:
                raise ConfigError(f"GraphConfig.{name} must be >= 1, got {ivalue!r}")
        for name in (
            "batch_relative_error_tol",
            "batch_absolute_error_tol",
            "batch_range_scale_std",
            "batch_reassociation_gate_d2",
            "batch_reassociation_margin_d2",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"GraphConfig.{name} must be a number >= 0, got {value!r}")
        if not isinstance(self.batch_recheck_matches, bool):
            raise ConfigError(
                "GraphConfig.batch_recheck_matches must be true or false, "
                f"got {self.batch_recheck_matches!r}"
            )
        if self.robust_kernel not in ("none", "huber", "cauchy"):
            raise ConfigError(
                f"GraphConfig.robust_kernel must be none, huber or cauchy, "
                f"got {self.robust_kernel!r}"
            )


@dataclass(frozen=True)
class BatchResult:
    """Levenberg-Marquardt over the whole graph, warm-started from iSAM2's estimate.

    ``trajectory`` holds every keyframe (and the current pose if odometry arrived after the
    last keyframe) with world-frame marginal covariances; ``estimate`` the final pose and map;
    ``initial_error`` / ``final_error`` are the graph's nonlinear error ``0.5 sum |r_i|^2``
    (whitened) at the warm start and at the solution.  ``range_scale`` / ``range_scale_std``:
    the estimated range scale ``s`` and its marginal standard deviation when
    ``GraphConfig.batch_range_scale_std`` turned the calibration on (else ``None``).
    ``reassociated``: ``(stamp_ns, observation index, landmark id)`` of every observation the
    policy had rejected that the smoother placed (``batch_reassociation_gate_d2``); then
    ``iterations`` counts the first solve's and ``final_error`` is the error of the final graph
    (which holds those factors too).  ``unmatched``: ``(stamp_ns, observation index, landmark
    id)`` of every online match the smoother took out (``batch_recheck_matches``); one it then
    placed again is in ``reassociated`` too, with the landmark it went to.
    """

    trajectory: list[TrajectoryPoint]
    estimate: Estimate
    iterations: int
    initial_error: float
    final_error: float
    range_scale: float | None = None
    range_scale_std: float | None = None
    reassociated: tuple[tuple[int, int, int], ...] = ()
    unmatched: tuple[tuple[int, int, int], ...] = ()


class GraphSlam:
    """iSAM2 landmark graph implementing the :class:`~twinslam.frontend.backend.Backend` protocol.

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
        if not all(math.isfinite(v) for v in (initial_pose.x, initial_pose.y, initial_pose.theta)):
            raise GraphInputError(f"initial_pose is not finite: {initial_pose}")
        # positive semi-definite like the EKF's; an exactly known direction (zero variance) is
        # floored as the odometry is (a Gaussian prior cannot hold an infinite information)
        cov_w = floor_covariance(
            check_covariance(initial_cov, 3, "initial_cov", definite=False),
            self.config.increment_cov_floor,
        )
        self._isam_params = gtsam.ISAM2Params()
        self._isam_params.setRelinearizeThreshold(self.config.relinearize_threshold)
        self._isam_params.relinearizeSkip = self.config.relinearize_skip
        if self.config.factorization == "qr":
            self._isam_params.setFactorization("QR")
        self._isam = gtsam.ISAM2(self._isam_params)

        self._graph = gtsam.NonlinearFactorGraph()  # every factor given to iSAM2, kept
        self._seeds = gtsam.Values()  # every value's initial guess, kept
        self._stamps: list[int | None] = [None]  # keyframe stamps; X(0)'s known at first data
        self._latest = initial_pose  # estimate of the last keyframe
        self._pending = PendingOdometry()
        self._odom_pose = initial_pose
        self._odom_stamp_ns: int | None = None
        self._stamp_ns: int | None = None
        self._landmark_ids: list[int] = []  # L(j) holds landmark id _landmark_ids[j]
        self._landmark_index: dict[int, int] = {}
        # the batch smoother's re-association: rejected observations and, per frame (update),
        # the landmark indices it observed
        self._held: list[HeldObservation] = []
        self._claimed: dict[int, set[int]] = {}  # frame number -> landmark indices
        # online matches, for batch_recheck_matches: (observation, landmark index, its factor's
        # index in _graph)
        self._matches: list[tuple[HeldObservation, int, int]] = []
        self._version = 0
        self._estimate_cache: tuple[int, Estimate] | None = None
        self._solves = 0  # successful iSAM2 updates and rebuilds
        self._solution_cache: (
            tuple[int, FloatArray, tuple[IntArray, FloatArray, FloatArray]] | None
        ) = None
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
        self._check_step(step)
        pending = self._pending.add(step)
        first_stamp = self._stamps[0] if self._stamps[0] is not None else step.prev_stamp_ns
        if self._keyframes.due(pending):
            graph, values, _ = self._keyframe_factors(pending)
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

        With ``associations`` given (shared-association mode) they are used as they are: a
        ``MATCHED`` id must be mapped, a ``NEW`` id is used for the new landmark (or assigned
        when ``None``).  Raises :class:`GraphInputError` / :class:`GraphSolveError` with the
        graph unchanged.
        """
        obs = observations
        self._check_observations(obs)
        if associations is not None:
            self._check_associations(obs, associations, "given associations")
        stamp = self._odom_stamp_ns if self._odom_stamp_ns is not None else obs.stamp_ns
        new_keyframe = not self._pending.empty
        pose = self._latest @ self._pending.delta
        belief: LandmarkBelief | None
        if associations is None:
            sensor_ids = set(obs.ids.tolist()) if obs.ids is not None else set()
            belief = self._belief(obs, pose, sensor_ids)
            chosen = list(self._policy.associate(obs, belief))
            self._check_associations(obs, chosen, f"policy {self._policy.name!r}")
        else:
            chosen = list(associations)
            matched = {
                a.landmark_id
                for a in chosen
                if a.decision is Decision.MATCHED and a.landmark_id is not None
            }
            belief = self._belief(obs, pose, matched, pre_gate=False) if matched else None

        graph, values, pose_key = self._open_keyframe(new_keyframe)
        points = obs.points()
        ordered = sorted(chosen, key=lambda a: a.index)
        # First the landmarks this update creates (first observation of each id seeds it) ...
        created: dict[int, int] = {}  # landmark id -> index j, made in this update
        new_ids: dict[int, int] = {}  # observation index -> landmark id, for NEW decisions
        next_id = max(self._landmark_ids, default=-1) + 1
        for a in ordered:
            if a.decision is not Decision.NEW:
                continue
            lid = a.landmark_id if a.landmark_id is not None else next_id
            if lid not in created:
                created[lid] = len(self._landmark_ids) + len(created)
                values.insert(L(created[lid]), pose.apply(points[a.index]))
            new_ids[a.index] = lid
            next_id = max(next_id, lid + 1)
        # ... then one factor per associated observation.
        outcomes: list[ObservationOutcome] = []
        matched_at: list[tuple[int, int, int]] = []  # (observation, landmark index, factor)
        for a in ordered:
            i = a.index
            if a.decision is Decision.REJECTED:
                outcomes.append(ObservationOutcome(i, Decision.REJECTED, a.landmark_id))
                continue
            if a.decision is Decision.MATCHED:
                assert a.landmark_id is not None  # checked by _check_associations
                lid = a.landmark_id
                outcomes.append(self._matched_outcome(i, lid, obs, belief))
            else:
                lid = new_ids[i]
                outcomes.append(ObservationOutcome(i, Decision.NEW, lid))
            j = created[lid] if lid in created else self._landmark_index[lid]
            if a.decision is Decision.MATCHED:
                matched_at.append((i, j, graph.size()))
            graph.add(self._landmark_factor(pose_key, L(j), obs, i))

        if graph.size() > 0:
            self._apply(graph, values, created, new_keyframe, pose_key, stamp)
        if self._holds(associations):
            frame = self._hold(obs, outcomes, pose_key)
            if self.config.batch_recheck_matches:
                base = self._graph.size() - graph.size()  # _commit appended them in order
                for i, j, t in matched_at:
                    self._matches.append((self._observation(obs, i, frame, pose_key), j, base + t))
        self._advance_to(obs.stamp_ns)
        return UpdateReport(obs.stamp_ns, tuple(outcomes))

    def _holds(self, associations: Sequence[Association] | None) -> bool:
        """Whether rejected observations are kept for the batch re-association."""
        return (
            self.config.batch_reassociation_gate_d2 > 0
            and associations is None
            and self._policy.name != "known"
        )

    def _hold(self, obs: Observations, outcomes: list[ObservationOutcome], pose_key: int) -> int:
        """Keep this frame's rejected observations and the landmarks it observed; returns the
        frame's number."""
        frame = len(self._claimed)
        self._claimed[frame] = {
            self._landmark_index[o.landmark_id]
            for o in outcomes
            if o.decision is not Decision.REJECTED and o.landmark_id is not None
        }
        for o in outcomes:
            if o.decision is Decision.REJECTED:
                self._held.append(self._observation(obs, o.index, frame, pose_key))
        return frame

    @staticmethod
    def _observation(obs: Observations, i: int, frame: int, pose_key: int) -> HeldObservation:
        return HeldObservation(
            obs.stamp_ns,
            i,
            frame,
            pose_key,
            float(obs.range_m[i]),
            float(obs.bearing_rad[i]),
            np.array(obs.cov[i], dtype=np.float64),
        )

    def heading(self) -> tuple[float, float]:
        """The heading estimate and its variance at the current time: the last keyframe's
        marginal heading variance (the same in GTSAM's body frame and the world frame) plus
        that of the odometry since (heading variance adds under composition)."""
        pose = self._latest @ self._pending.delta
        last = X(len(self._stamps) - 1)
        var = float(self._isam.marginalCovariance(last)[2, 2])  # X(0)'s prior is solved at start
        if not self._pending.empty:
            var += float(self._pending.cov[2, 2])
        return pose.theta, var

    def update_heading(self, heading: HeadingObservation) -> ObservationOutcome:
        """Add a direct measurement of the map-frame heading (the structural compass, seed 002
        section 5.2.2) as a ``PoseRotationPrior2D`` on the keyframe at this time (made if the
        robot moved): error ``Log(R(z)^-1 R(theta))`` with variance ``heading.var``, the
        factor-graph form of the EKF's scalar heading update.

        The outcome carries the innovation against the current estimate and the ``d2`` the
        compass gated with.  Raises :class:`GraphInputError` / :class:`GraphSolveError` with the
        graph unchanged.
        """
        z, var = float(heading.heading_rad), float(heading.var)
        if not (math.isfinite(z) and math.isfinite(var) and var > 0.0):
            raise GraphInputError(
                f"heading observation at {heading.stamp_ns} ns: value {z} and variance {var} "
                "must be finite with a positive variance"
            )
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
        if self._solution_cache is None or self._solution_cache[0] != self._solves:
            last = len(self._stamps) - 1
            landmarks = self._landmarks(
                lambda j: np.asarray(self._isam.calculateEstimatePoint2(L(j))),
                lambda j: np.asarray(self._isam.marginalCovariance(L(j))),
            )
            cov_last = np.asarray(self._isam.marginalCovariance(X(last)))
            self._solution_cache = (self._solves, cov_last, landmarks)
        _, cov_last, (ids, points, covs) = self._solution_cache
        pose, cov = self._propagate_pending(self._latest, cov_last)
        est = self._make_estimate(pose, cov, ids, points, covs)
        self._estimate_cache = (self._version, est)
        return est

    def trajectory(self) -> list[TrajectoryPoint]:
        """The current smoothed keyframe trajectory (iSAM2), world-frame marginal covariances."""
        values = self._isam.calculateEstimate()
        return self._trajectory_from(values, lambda k: np.asarray(self._isam.marginalCovariance(k)))

    # ----------------------------------------------------------------------------------------
    # batch smoother and inspection
    # ----------------------------------------------------------------------------------------

    def _lm_params(self) -> gtsam.LevenbergMarquardtParams:
        """Levenberg-Marquardt settings, eliminating the same way as iSAM2 does."""
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.config.batch_max_iterations)
        if self.config.factorization == "qr":
            params.setLinearSolverType("MULTIFRONTAL_QR")
        return params

    def batch(self) -> BatchResult:
        """Levenberg-Marquardt over the whole graph, warm-started from iSAM2's estimate.

        The iSAM2 state is not changed.  Marginals come from ``gtsam.Marginals`` at the solution.
        """
        calibrate = self.config.batch_range_scale_std > 0
        params = self._lm_params()
        params.setRelativeErrorTol(self.config.batch_relative_error_tol)
        params.setAbsoluteErrorTol(self.config.batch_absolute_error_tol)
        graph, start = self._graph, self._isam.calculateEstimate()
        if calibrate:  # built once; factors added later are wrapped the same way
            graph, start = with_range_scale(graph, start, self.config.batch_range_scale_std)

        def solve(
            graph: gtsam.NonlinearFactorGraph, start: gtsam.Values
        ) -> tuple[gtsam.Values, gtsam.Marginals, int]:
            optimizer = gtsam.LevenbergMarquardtOptimizer(graph, start, params)
            result = optimizer.optimize()
            return result, gtsam.Marginals(graph, result), int(optimizer.iterations())

        initial_error = float(graph.error(start))
        try:
            result, marginals, iterations = solve(graph, start)
            graph, result, marginals, placed, unmatched = self._reassociate(
                graph, result, marginals, solve, calibrate
            )
        except RuntimeError as exc:
            raise GraphSolveError(f"batch solve failed: {self._describe(exc)}") from exc
        scale = scale_std = None
        if calibrate:
            scale = float(result.atVector(SCALE_KEY)[0])
            scale_std = math.sqrt(float(marginals.marginalCovariance(SCALE_KEY)[0, 0]))
        last = len(self._stamps) - 1
        latest = from_gtsam(result.atPose2(X(last)))
        cov_last = np.asarray(marginals.marginalCovariance(X(last)))
        pose, cov = self._propagate_pending(latest, cov_last)
        ids, points, covs = self._landmarks(
            lambda j: np.asarray(result.atPoint2(L(j))),
            lambda j: np.asarray(marginals.marginalCovariance(L(j))),
        )
        est = self._make_estimate(pose, cov, ids, points, covs)
        traj = self._trajectory_from(result, lambda k: np.asarray(marginals.marginalCovariance(k)))
        return BatchResult(
            traj,
            est,
            iterations,
            initial_error,
            float(graph.error(result)),
            scale,
            scale_std,
            placed,
            unmatched,
        )

    def _reassociate(
        self,
        graph: gtsam.NonlinearFactorGraph,
        result: gtsam.Values,
        marginals: gtsam.Marginals,
        solve: Callable[
            [gtsam.NonlinearFactorGraph, gtsam.Values],
            tuple[gtsam.Values, gtsam.Marginals, int],
        ],
        calibrate: bool,
    ) -> tuple[
        gtsam.NonlinearFactorGraph,
        gtsam.Values,
        gtsam.Marginals,
        tuple[tuple[int, int, int], ...],
        tuple[tuple[int, int, int], ...],
    ]:
        """Judge the online matches again (``batch_recheck_matches``), then place held
        observations in a copy of ``graph`` and solve again, round after round
        (:mod:`~twinslam.graph.reassociation`); the placed factors share the range scale when
        ``calibrate``.  Returns the graph, the solution, what was placed and what was taken out."""
        held = list(self._held)
        claimed = {frame: set(js) for frame, js in self._claimed.items()}
        landmarks = list(range(len(self._landmark_ids)))
        unmatched: list[tuple[int, int, int]] = []
        criteria = FitCriteria(
            self.config.batch_reassociation_gate_d2,
            self.config.batch_reassociation_margin_d2,
            self.config.candidate_gate_m,
            (
                self.config.batch_reassociation_range_variance_scale,
                self.config.batch_reassociation_bearing_variance_scale,
            ),
        )
        if self._matches:
            matches = [(o, j) for o, j, _ in self._matches]
            out = unmatch(matches, result, marginals, landmarks, criteria)
            if out:
                # factor f of _graph is factor f of graph (with_range_scale keeps the order and
                # appends the scale prior), so the range-scaled factors are shared, not rebuilt
                assert graph.size() == self._graph.size() + int(calibrate)
                drop = {self._matches[m][2] for m in out}
                given, graph = graph, gtsam.NonlinearFactorGraph()
                for f in range(given.size()):
                    if f not in drop:
                        graph.push_back(given.at(f))
                for m in out:
                    o, j, _ = self._matches[m]
                    claimed[o.frame].discard(j)
                    held.append(o)
                    unmatched.append((o.stamp_ns, o.index, self._landmark_ids[j]))
                result, marginals, _ = solve(graph, result)
                log.info("batch re-check took out %d of %d matches", len(out), len(self._matches))
        if not held:
            return graph, result, marginals, (), tuple(sorted(unmatched))
        given, graph = graph, gtsam.NonlinearFactorGraph()
        graph.push_back(given)  # shares the factors (a range-scaled CustomFactor has no clone)
        placed: list[tuple[int, int, int]] = []
        for _ in range(self.config.batch_reassociation_rounds):
            chosen = place(held, result, marginals, landmarks, claimed, criteria)
            if not chosen:
                break
            for h, j in sorted(chosen.items()):
                o = held[h]
                factor = self._range_bearing_factor(
                    o.pose_key, L(j), o.range_m, o.bearing_rad, o.cov
                )
                graph.add(scaled_factor(factor) if calibrate else factor)
                claimed.setdefault(o.frame, set()).add(j)
                placed.append((o.stamp_ns, o.index, self._landmark_ids[j]))
            held = [o for h, o in enumerate(held) if h not in chosen]
            result, marginals, _ = solve(graph, result)
        log.info(
            "batch re-association placed %d of %d held observations", len(placed), len(held)
        )
        return graph, result, marginals, tuple(sorted(placed)), tuple(sorted(unmatched))

    def belief(self, observations: Observations | None = None) -> LandmarkBelief:
        """The belief association policies get: at the current pose, with ``H Sigma H^T``.

        With ``observations`` only the candidates of the Euclidean pre-gate (and landmarks whose
        id the sensor reports) are included, as in :meth:`update`; without, every landmark.
        """
        pose = self._latest @ self._pending.delta
        if observations is None:
            return self._belief(None, pose, set(self._landmark_ids), pre_gate=False)
        self._check_observations(observations)
        ids = set(observations.ids.tolist()) if observations.ids is not None else set()
        return self._belief(observations, pose, ids)

    @property
    def keyframe_count(self) -> int:
        return len(self._stamps)

    @property
    def landmark_count(self) -> int:
        return len(self._landmark_ids)

    def factor_graph(self) -> gtsam.NonlinearFactorGraph:
        """A copy of every factor given to iSAM2 (prior, odometry, landmarks), in order."""
        out: gtsam.NonlinearFactorGraph = self._graph.clone()
        return out

    def seed_values(self) -> gtsam.Values:
        """A copy of every variable's initial guess (what iSAM2 received)."""
        return gtsam.Values(self._seeds)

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
    # internals
    # ----------------------------------------------------------------------------------------

    def _open_keyframe(
        self, new_keyframe: bool
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, int]:
        """The new factors and values of an update and the key of the pose they attach to: a
        new keyframe after the pending odometry, or the last keyframe if the robot has not
        moved since."""
        if new_keyframe:
            graph, values, _ = self._keyframe_factors(self._pending)
            return graph, values, X(len(self._stamps))
        return gtsam.NonlinearFactorGraph(), gtsam.Values(), X(len(self._stamps) - 1)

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
        )

    def _keyframe_factors(
        self, pending: PendingOdometry
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, Pose2]:
        """Between factor and seed for a new keyframe after ``pending`` (nothing is applied)."""
        k = len(self._stamps)
        seed = self._latest @ pending.delta
        cov = floor_covariance(pending.cov, self.config.increment_cov_floor)
        graph = gtsam.NonlinearFactorGraph()
        graph.add(
            gtsam.BetweenFactorPose2(
                X(k - 1), X(k), to_gtsam(pending.delta), gtsam.noiseModel.Gaussian.Covariance(cov)
            )
        )
        values = gtsam.Values()
        values.insert(X(k), to_gtsam(seed))
        return graph, values, seed

    def _landmark_factor(
        self, pose_key: int, landmark_key: int, obs: Observations, i: int
    ) -> gtsam.BearingRangeFactor2D:
        return self._range_bearing_factor(
            pose_key, landmark_key, float(obs.range_m[i]), float(obs.bearing_rad[i]), obs.cov[i]
        )

    def _range_bearing_factor(
        self, pose_key: int, landmark_key: int, range_m: float, bearing_rad: float, cov: FloatArray
    ) -> gtsam.BearingRangeFactor2D:
        noise = robust(range_bearing_noise(cov), self.config.robust_kernel, self.config.robust_k)
        return gtsam.BearingRangeFactor2D(
            pose_key, landmark_key, gtsam.Rot2(bearing_rad), range_m, noise
        )

    def _solve(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        created: dict[int, int] | None = None,
    ) -> None:
        """One iSAM2 update with only the new factors/values; on failure rebuild and raise.

        ``created`` maps the ids of landmarks new in this update to their index (for messages).
        """
        self._check_keys(graph, values)
        try:
            self._isam.update(graph, values)
            self._solves += 1
        except RuntimeError as exc:
            message = self._describe(exc, created or {})
            log.warning("iSAM2 update failed (%s); rebuilding from the kept graph", message)
            self._rebuild()
            raise GraphSolveError(
                f"GTSAM rejected the update ({message}); the new factors were dropped and the "
                "graph is as before"
            ) from exc

    def _commit(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        landmarks: dict[int, int] | None = None,
    ) -> None:
        self._graph.push_back(graph)
        self._seeds.insert(values)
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
        self._latest = from_gtsam(self._isam.calculateEstimatePose2(X(len(self._stamps) - 1)))

    def _rebuild(self) -> None:
        """A fresh iSAM2 from the kept factors, linearised at their LM solution (or the seeds)."""
        values = self._seeds
        try:
            params = self._lm_params()
            values = gtsam.LevenbergMarquardtOptimizer(self._graph, self._seeds, params).optimize()
        except RuntimeError:
            log.warning("LM on the kept graph failed; rebuilding iSAM2 from the seeds")
        self._isam = gtsam.ISAM2(self._isam_params)
        self._isam.update(self._graph, values)
        self._version += 1
        self._solves += 1
        if self._graph.size() > 0:
            self._latest = from_gtsam(self._isam.calculateEstimatePose2(X(len(self._stamps) - 1)))

    def _check_keys(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """Every key of every new factor must have a value (in iSAM2 or new), none twice."""
        new_keys = values.keys()
        for key in new_keys:
            if self._isam.valueExists(key):
                raise GraphInputError(f"variable {gtsam.DefaultKeyFormatter(key)} already exists")
        for f in range(graph.size()):
            factor_keys = graph.at(f).keys()
            for key in factor_keys:
                if not (values.exists(key) or self._isam.valueExists(key)):
                    raise GraphInputError(
                        f"factor on {gtsam.DefaultKeyFormatter(key)}, which has no value"
                    )

    def _describe(self, exc: RuntimeError, created: dict[int, int] | None = None) -> str:
        """GTSAM's message, naming our landmark id / keyframe instead of a raw symbol."""
        text = " ".join(str(exc).split())
        m = _SYMBOL.search(text)
        if m:
            chr_, idx = m.group(1), int(m.group(2))
            if chr_ == "l":
                names = {j: lid for lid, j in (created or {}).items()}
                names.update(enumerate(self._landmark_ids))
                lid = names.get(idx, f"(index {idx})")
                return f"indeterminant system near landmark id {lid}: under-constrained"
            if chr_ == "x":
                return f"indeterminant system near keyframe {idx}: under-constrained pose"
        return text[:300]

    def _propagate_pending(
        self, latest: Pose2, cov_tangent: FloatArray
    ) -> tuple[Pose2, FloatArray]:
        """Keyframe pose/tangent covariance carried through the odometry since that keyframe."""
        if self._pending.empty:
            return latest, cov_tangent
        ad = adjoint(self._pending.delta.inverse())
        cov = ad @ cov_tangent @ ad.T + self._pending.cov
        return latest @ self._pending.delta, 0.5 * (cov + cov.T)

    def _landmarks(
        self,
        position: Callable[[int], FloatArray],
        covariance: Callable[[int], FloatArray],
    ) -> tuple[IntArray, FloatArray, FloatArray]:
        m = len(self._landmark_ids)
        ids = np.array(self._landmark_ids, dtype=np.int64)
        points = np.zeros((m, 2))
        covs = np.zeros((m, 2, 2))
        for j in range(m):
            points[j] = position(j)
            covs[j] = covariance(j)
        return ids, points, covs

    def _trajectory_from(
        self, values: gtsam.Values, covariance: Callable[[int], FloatArray]
    ) -> list[TrajectoryPoint]:
        out: list[TrajectoryPoint] = []
        last_cov = np.zeros((3, 3))
        pose = self._latest
        for i, stamp in enumerate(self._stamps):
            pose = from_gtsam(values.atPose2(X(i)))
            last_cov = covariance(X(i))
            out.append(
                TrajectoryPoint(
                    stamp if stamp is not None else 0, pose, tangent_to_world_cov(pose, last_cov)
                )
            )
        if not self._pending.empty and self._odom_stamp_ns is not None:
            cur, cov = self._propagate_pending(pose, last_cov)
            out.append(TrajectoryPoint(self._odom_stamp_ns, cur, tangent_to_world_cov(cur, cov)))
        return out

    def _belief(
        self,
        obs: Observations | None,
        pose: Pose2,
        wanted_ids: set[int],
        *,
        pre_gate: bool = True,
    ) -> LandmarkBelief:
        """The map as the association policy needs it, at ``pose`` (module docstring)."""
        m = len(self._landmark_ids)
        positions = np.zeros((m, 2))
        for j in range(m):
            positions[j] = self._isam.calculateEstimatePoint2(L(j))
        mask = np.array([lid in wanted_ids for lid in self._landmark_ids], dtype=bool)
        if pre_gate and obs is not None and m and len(obs):
            pts = pose.apply(obs.points())
            dist = np.linalg.norm(positions[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
            mask |= dist <= self._gate_m(obs)
        cand = np.flatnonzero(mask)
        k = len(cand)
        ids = np.array([self._landmark_ids[j] for j in cand], dtype=np.int64)
        if k == 0:
            return LandmarkBelief(
                pose, ids, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)), _no_joint
            )
        # one joint marginal of the last keyframe and every candidate, carried to ``pose``
        keys = [X(len(self._stamps) - 1)] + [L(int(j)) for j in cand]
        sigma = np.asarray(self._isam.jointMarginalCovariance(keys).fullMatrix())
        if not self._pending.empty:
            t = np.eye(3 + 2 * k)
            t[:3, :3] = adjoint(self._pending.delta.inverse())
            sigma = t @ sigma @ t.T
            sigma[:3, :3] += self._pending.cov
        predicted, h_pose, h_l = range_bearing_jacobians_many(pose, positions[cand])
        rows = np.concatenate([h_pose, h_l], axis=2)  # (k, 2, 5): [H_pose | H_l]
        cols = np.zeros((k, 5), dtype=np.int64)
        cols[:, 1], cols[:, 2] = 1, 2
        cols[:, 3] = 3 + 2 * np.arange(k)
        cols[:, 4] = cols[:, 3] + 1
        blocks = sigma[cols[:, :, None], cols[:, None, :]]  # (k, 5, 5) joint of (pose, L_c)
        hph = np.einsum("kad,kde,kbe->kab", rows, blocks, rows)
        hph = 0.5 * (hph + np.swapaxes(hph, 1, 2))

        def joint_hph(indices: Sequence[int]) -> FloatArray:
            sel = list(indices)
            h = np.zeros((2 * len(sel), 3 + 2 * k))
            for r, c in enumerate(sel):
                h[2 * r : 2 * r + 2, :3] = h_pose[c]
                h[2 * r : 2 * r + 2, 3 + 2 * c : 5 + 2 * c] = h_l[c]
            out: FloatArray = h @ sigma @ h.T
            return 0.5 * (out + out.T)

        return LandmarkBelief(pose, ids, positions[cand], predicted, hph, joint_hph)

    def _gate_m(self, obs: Observations) -> float:
        """Radius of the Euclidean pre-gate: ``candidate_gate_m`` widened by the pose's own
        uncertainty, ``candidate_sigmas * (sigma_xy + r_max sigma_theta)``, with ``sigma_xy``
        the largest position standard deviation and ``r_max`` the longest observed range (one
        cheap marginal: the last keyframe sits at the root of the Bayes tree)."""
        cov = np.asarray(self._isam.marginalCovariance(X(len(self._stamps) - 1)))
        _, cov = self._propagate_pending(self._latest, cov)
        sigma_xy = math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2])[-1]), 0.0))
        sigma_th = math.sqrt(max(float(cov[2, 2]), 0.0))
        r_max = float(np.max(obs.range_m))
        return self.config.candidate_gate_m + self.config.candidate_sigmas * (
            sigma_xy + r_max * sigma_th
        )

    def _matched_outcome(
        self, i: int, lid: int, obs: Observations, belief: LandmarkBelief | None
    ) -> ObservationOutcome:
        """Innovation ``z - h(x)``, ``S = H Sigma H^T + R`` and ``d2`` at the belief's point."""
        if belief is None:
            return ObservationOutcome(i, Decision.MATCHED, lid)
        where = np.flatnonzero(belief.landmark_ids == lid)
        if len(where) == 0:
            return ObservationOutcome(i, Decision.MATCHED, lid)
        c = int(where[0])
        z_hat = belief.predicted[c]
        y = np.array([obs.range_m[i] - z_hat[0], wrap_angle(float(obs.bearing_rad[i] - z_hat[1]))])
        s = belief.hph[c] + obs.cov[i]
        det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
        d2 = float((s[1, 1] * y[0] ** 2 - 2.0 * s[0, 1] * y[0] * y[1] + s[0, 0] * y[1] ** 2) / det)
        return ObservationOutcome(i, Decision.MATCHED, lid, y, s, d2)

    def _check_step(self, step: OdometryStep) -> None:
        d = step.delta
        where = f"odometry step at {step.stamp_ns} ns"
        if not all(math.isfinite(v) for v in (d.x, d.y, d.theta)):
            raise GraphInputError(f"{where}: increment is not finite: {d}")
        check_covariance(step.cov, 3, where, definite=False)
        if step.stamp_ns < step.prev_stamp_ns:
            raise GraphInputError(
                f"{where}: ends before it starts (prev_stamp_ns {step.prev_stamp_ns})"
            )
        if self._odom_stamp_ns is not None and step.prev_stamp_ns < self._odom_stamp_ns:
            raise GraphInputError(
                f"{where}: starts at {step.prev_stamp_ns} ns, before the previous step ended "
                f"({self._odom_stamp_ns} ns)"
            )
        o = step.odom_pose
        if not all(math.isfinite(v) for v in (o.x, o.y, o.theta)):
            raise GraphInputError(f"{where}: odom_pose is not finite: {o}")

    def _check_observations(self, obs: Observations) -> None:
        where = f"observations at {obs.stamp_ns} ns"
        r = np.asarray(obs.range_m, dtype=np.float64)
        b = np.asarray(obs.bearing_rad, dtype=np.float64)
        c = np.asarray(obs.cov, dtype=np.float64)
        k = len(r)
        if r.shape != (k,) or b.shape != (k,):
            raise GraphInputError(f"{where}: range_m and bearing_rad must both have shape ({k},)")
        if c.shape != (k, 2, 2):
            raise GraphInputError(f"{where}: cov must have shape ({k}, 2, 2), got {c.shape}")
        if obs.ids is not None and np.shape(obs.ids) != (k,):
            raise GraphInputError(f"{where}: ids must have shape ({k},)")
        if k == 0:
            return
        for name, arr in (("range_m", r), ("bearing_rad", b), ("cov", c)):
            bad = ~np.isfinite(arr.reshape(k, -1)).all(axis=1)
            if bad.any():
                raise GraphInputError(
                    f"{where}: {name} of observation {int(np.flatnonzero(bad)[0])} is not finite"
                )
        if (r <= 0).any():
            i = int(np.flatnonzero(r <= 0)[0])
            raise GraphInputError(f"{where}: range_m of observation {i} is {r[i]} (must be > 0)")
        check_covariances_2x2(c, where)

    def _check_associations(
        self, obs: Observations, associations: Sequence[Association], source: str
    ) -> None:
        where = f"observations at {obs.stamp_ns} ns: {source}"
        indices = sorted(a.index for a in associations)
        if indices != list(range(len(obs))):
            raise GraphInputError(
                f"{where}: expected one association per observation 0..{len(obs) - 1}, "
                f"got indices {indices}"
            )
        new_ids = {
            a.landmark_id
            for a in associations
            if a.decision is Decision.NEW and a.landmark_id is not None
        }
        for a in associations:
            if a.decision is Decision.MATCHED:
                if a.landmark_id is None:
                    raise GraphInputError(f"{where}: observation {a.index} MATCHED without an id")
                if a.landmark_id not in self._landmark_index and a.landmark_id not in new_ids:
                    raise GraphInputError(
                        f"{where}: observation {a.index} MATCHED to landmark id "
                        f"{a.landmark_id}, which is not in the map"
                    )
            elif a.decision is Decision.NEW and a.landmark_id in self._landmark_index:
                raise GraphInputError(
                    f"{where}: observation {a.index} NEW with landmark id {a.landmark_id}, "
                    "which is already mapped"
                )


def _no_joint(indices: Sequence[int]) -> FloatArray:
    """``joint_hph`` of an empty belief: only the empty selection exists."""
    if len(indices):
        raise GraphInputError(f"no landmark candidates to select {list(indices)} from")
    return np.zeros((0, 0))

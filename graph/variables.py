"""The online graph's variables and their bookkeeping beside iSAM2.

:class:`~twinslam.graph.slam.GraphSlam` states the model (which factors join which variables);
this module keeps the variables it has made and the iSAM2 that solves for them:

- keyframe poses ``X(i)``, ``i < len(stamps)``, keyframe ``i`` at time ``stamps[i]`` (``X(0)``'s
  is set at the first data); ``latest`` is iSAM2's estimate of the last one and ``pending`` the
  odometry since (:class:`~twinslam.graph.keyframes.PendingOdometry`), so the current pose is
  ``latest @ pending.delta``;
- landmarks ``L(j)``, ``j < len(landmark_ids)``, landmark ``L(j)`` with id ``landmark_ids[j]``
  and ``landmark_index`` the inverse map, ``kinds`` the kind of each (from the observation that
  made it); a landmark mapped twice is merged into the first by an equality factor and leaves
  the index and the map, staying a variable (:mod:`twinslam.graph.merging`);
- ``kept``: iSAM2 with every factor and seed it was given (:class:`~twinslam.graph.isam.KeptIsam2`).

Each change is one iSAM2 update with only the new factors and values (:meth:`solve`; on
failure the graph is as before), then kept and recorded (:meth:`commit`, :meth:`commit_keyframe`);
:meth:`apply` does both for an update of one keyframe.  ``version`` counts the changes of the
estimate, for the caches of the estimate.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence

import gtsam
from gtsam.symbol_shorthand import L, X

from twinslam.frontend.association import Association, LandmarkBelief
from twinslam.frontend.association.belief import LandmarkKinds
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import (
    Decision,
    Estimate,
    FloatArray,
    IntArray,
    ObservationOutcome,
    Observations,
    OdometryStep,
    TrajectoryPoint,
)
from twinslam.graph.config import GraphConfig
from twinslam.graph.errors import GraphBrokenError, GraphSolveError
from twinslam.graph.isam import KeptIsam2
from twinslam.graph.keyframes import PendingOdometry
from twinslam.graph.merging import GraphMerger
from twinslam.graph.noise import floor_covariance, from_gtsam, tangent_to_world_cov, to_gtsam
from twinslam.graph.odometry_model import odometry_model
from twinslam.graph.solution import read_landmarks, read_trajectory

log = logging.getLogger(__name__)


class GraphVariables:
    """The keyframes and landmarks of the online graph and the kept iSAM2 (module docstring).

    ``odom_pose`` / ``odom_stamp_ns`` are the odometry pose and time of the last step taken,
    ``stamp_ns`` the latest time of any data; ``last_isam_s`` the wall time [s] of the last
    iSAM2 update together with the latest-pose estimate.  ``merger`` (if any) finds the
    landmarks mapped twice (:meth:`merge_duplicates`).
    """

    def __init__(
        self, config: GraphConfig, initial_pose: Pose2, merger: GraphMerger | None = None
    ) -> None:
        self.config = config
        self.merger = merger
        #: how odometry becomes factors (:mod:`twinslam.graph.odometry_model`)
        self.odometry = odometry_model(
            config.odometry_calibration, config.odometry_calibration_online
        )
        self.kept = KeptIsam2(config)
        self.stamps: list[int | None] = [None]  # keyframe stamps; X(0)'s known at first data
        self.latest = initial_pose  # estimate of the last keyframe
        self.pending = PendingOdometry()
        self.odom_pose = initial_pose
        self.odom_stamp_ns: int | None = None
        self.stamp_ns: int | None = None
        self.landmark_ids: list[int] = []  # L(j) holds landmark id landmark_ids[j]
        self.landmark_index: dict[int, int] = {}
        self.kinds = LandmarkKinds()
        self.version = 0
        self.last_isam_s = 0.0

    @property
    def isam(self) -> gtsam.ISAM2:
        return self.kept.isam

    def last_key(self) -> int:
        return int(X(len(self.stamps) - 1))

    @property
    def pose(self) -> Pose2:
        """The current pose: the last keyframe's estimate composed with the pending odometry."""
        return self.latest @ self.pending.delta

    # ----------------------------------------------------------------------------------------
    # building and solving
    # ----------------------------------------------------------------------------------------

    def open_keyframe(
        self, new_keyframe: bool
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, int]:
        """The new factors and values of an update and the key of the pose they attach to: a
        new keyframe after the pending odometry, or the last keyframe if the robot has not
        moved since."""
        if new_keyframe:
            graph, values = self.keyframe_factors(self.pending)
            return graph, values, X(len(self.stamps))
        return gtsam.NonlinearFactorGraph(), gtsam.Values(), self.last_key()

    def keyframe_factors(
        self, pending: PendingOdometry
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """Between factor and seed for a new keyframe after ``pending`` (nothing is applied)."""
        k = len(self.stamps)
        cov = floor_covariance(pending.cov, self.config.increment_cov_floor)
        graph = gtsam.NonlinearFactorGraph()
        noise = gtsam.noiseModel.Gaussian.Covariance(cov)
        graph.add(self.odometry.between(X(k - 1), X(k), pending.delta, pending.duration_s, noise))
        values = gtsam.Values()
        values.insert(X(k), to_gtsam(self.latest @ pending.delta))
        return graph, values

    def new_landmarks(
        self, chosen: Sequence[Association], obs: Observations, pose: Pose2, values: gtsam.Values
    ) -> tuple[dict[int, int], dict[int, int]]:
        """The landmarks the ``NEW`` decisions create, each seeded in ``values`` at its first
        observation seen from ``pose`` and of that observation's kind: ``(landmark id -> index
        j, observation index -> landmark id)``.  A ``NEW`` without an id gets the next free one."""
        points = obs.points()
        created: dict[int, int] = {}  # landmark id -> index j, made in this update
        new_ids: dict[int, int] = {}  # observation index -> landmark id, for NEW decisions
        next_id = max(self.landmark_ids, default=-1) + 1
        for a in chosen:
            if a.decision is not Decision.NEW:
                continue
            lid = a.landmark_id if a.landmark_id is not None else next_id
            if lid not in created:
                self.kinds.add(lid, obs, a.index)
                created[lid] = len(self.landmark_ids) + len(created)
                values.insert(L(created[lid]), pose.apply(points[a.index]))
            new_ids[a.index] = lid
            next_id = max(next_id, lid + 1)
        return created, new_ids

    def active(self) -> list[int]:
        """Indices ``j`` of the landmarks ``L(j)`` in the map (not merged into another)."""
        n = len(self.landmark_ids)
        return self.merger.active(n) if self.merger is not None else list(range(n))

    def merge_duplicates(
        self, stamp_ns: int, outcomes: Sequence[ObservationOutcome], belief: LandmarkBelief
    ) -> None:
        """Record the frame's landmarks; merge the duplicates among the landmarks near it (its
        belief's candidates and what it observed) by the merger's equality factors, solved and
        kept; the removed landmarks leave ``landmark_index``.  A merge iSAM2 refuses is logged
        and not made (the graph is as before)."""
        merger = self.merger
        assert merger is not None
        seen = [
            o.landmark_id
            for o in outcomes
            if o.decision is not Decision.REJECTED and o.landmark_id is not None
        ]
        merger.observed(seen)
        index = self.landmark_index
        near = {index[int(i)] for i in belief.landmark_ids} | {index[i] for i in seen}
        pairs = merger.pairs(self.isam, self.landmark_ids, self.kinds.of(self.landmark_ids), near)
        if not pairs:
            return
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for kept, removed, _ in pairs:
            graph.add(merger.factor(kept, removed))
        try:
            self.solve(graph, values)
        except GraphSolveError as exc:
            log.warning("merging landmarks %s failed: %s", pairs, exc)
            return
        self.commit(graph, values)
        self.latest = from_gtsam(self.isam.calculateEstimatePose2(self.last_key()))
        for kept, removed, d2 in pairs:
            merger.commit(stamp_ns, self.landmark_ids, kept, removed, d2)
            del self.landmark_index[self.landmark_ids[removed]]
        self.version += 1

    def add_keyframe(self, pending: PendingOdometry, stamp_ns: int) -> None:
        """A new keyframe at ``stamp_ns`` after ``pending``, solved and kept (or raise with the
        graph unchanged); the odometry pending since it is then empty."""
        graph, values = self.keyframe_factors(pending)
        t0 = time.perf_counter()
        self.solve(graph, values)
        self.commit_keyframe(graph, values, stamp_ns)
        self.last_isam_s = time.perf_counter() - t0
        self.pending = PendingOdometry()

    def apply(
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
        self.solve(graph, values, created)
        if new_keyframe:
            self.commit_keyframe(graph, values, stamp_ns, landmarks=created)
        else:
            self.commit(graph, values, landmarks=created)
            self.latest = from_gtsam(self.isam.calculateEstimatePose2(pose_key))
        self.last_isam_s = time.perf_counter() - t0
        self.pending = PendingOdometry()

    def solve(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        created: dict[int, int] | None = None,
    ) -> None:
        """One iSAM2 update with only the new factors/values (:class:`KeptIsam2`); on failure
        the graph is as before and :class:`GraphSolveError` is raised.  ``created`` maps the
        ids of landmarks new in this update to their index (for messages)."""
        names = {j: lid for lid, j in (created or {}).items()}
        names.update(enumerate(self.landmark_ids))
        try:
            self.kept.update(graph, values, names)
        except GraphSolveError as exc:
            self.version += 1
            if self.kept.graph.size() > 0 and not isinstance(exc, GraphBrokenError):
                self.latest = from_gtsam(self.isam.calculateEstimatePose2(self.last_key()))
            raise

    def commit(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        landmarks: dict[int, int] | None = None,
    ) -> None:
        """Keep the factors and values iSAM2 took, and record the landmarks they created."""
        self.kept.keep(graph, values)
        for lid, j in sorted((landmarks or {}).items(), key=lambda kv: kv[1]):
            assert j == len(self.landmark_ids)
            self.landmark_index[lid] = j
            self.landmark_ids.append(lid)

    def commit_keyframe(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        stamp_ns: int,
        landmarks: dict[int, int] | None = None,
    ) -> None:
        """:meth:`commit`, and record the new keyframe at ``stamp_ns``."""
        self.commit(graph, values, landmarks)
        self.stamps.append(stamp_ns)
        self.latest = from_gtsam(self.isam.calculateEstimatePose2(self.last_key()))

    # ----------------------------------------------------------------------------------------
    # time and reading
    # ----------------------------------------------------------------------------------------

    def took_odometry(self, step: OdometryStep) -> None:
        """Record ``step`` as the last odometry taken."""
        self.odom_pose = step.odom_pose
        self.odom_stamp_ns = step.stamp_ns
        self.stamp_ns = max(step.stamp_ns, self.stamp_ns or step.stamp_ns)
        self.version += 1

    def advance_to(self, stamp_ns: int) -> None:
        """Record data at ``stamp_ns`` (the first data also dates ``X(0)``)."""
        if self.stamps[0] is None:
            self.stamps[0] = stamp_ns
        self.stamp_ns = max(stamp_ns, self.stamp_ns or stamp_ns)
        self.version += 1

    def estimate(
        self, pose: Pose2, cov: FloatArray, ids: IntArray, points: FloatArray, covs: FloatArray
    ) -> Estimate:
        """An :class:`Estimate` from a pose with its tangent-space covariance and landmarks."""
        return Estimate(
            self.stamp_ns or 0,
            pose,
            tangent_to_world_cov(pose, cov),
            ids,
            points,
            covs,
            pose @ self.odom_pose.inverse(),
            self.kinds.of(ids),
        )

    def landmarks(
        self, position: Callable[[int], FloatArray], covariance: Callable[[int], FloatArray]
    ) -> tuple[IntArray, FloatArray, FloatArray]:
        """``(ids, positions, covariances)`` of the landmarks in the map (:meth:`active`),
        ``position(j)`` / ``covariance(j)`` reading ``L(j)``."""
        active = self.active()
        return read_landmarks(
            [self.landmark_ids[j] for j in active],
            lambda k: position(active[k]),
            lambda k: covariance(active[k]),
        )

    def trajectory(
        self, values: gtsam.Values, covariance: Callable[[int], FloatArray]
    ) -> list[TrajectoryPoint]:
        """Every keyframe of ``values`` and the current pose (:func:`read_trajectory`)."""
        return read_trajectory(
            values, covariance, self.stamps, self.latest, self.pending, self.odom_stamp_ns
        )

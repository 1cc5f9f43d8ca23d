"""EKF SLAM for point landmarks observed by range and bearing: the project's reference back end.

The algorithm is EKF SLAM with unknown correspondences (Thrun, Burgard & Fox, *Probabilistic
Robotics*, 2005, section 10.3, table 10.2), with a body-frame odometry increment for the
velocity command and the correspondence test delegated to the front end's association policy.
State and covariance, map frame, metres and radians::

    mu = [x, y, theta, (k, b,) (s,) m1_x, m1_y, m2_x, m2_y, ...],     Sigma: (d + 2m) x (d + 2m)

The robot block (``d`` entries) is the pose, then, where the filter carries them, the odometry
calibration ``c = (k, b)`` (``EkfConfig.odometry_calibration``) and the range scale ``s``
(``EkfConfig.range_scale_std``); :mod:`twinslam.ekf.robot_block` owns the prediction of the
whole block, :mod:`twinslam.ekf.range_scale` the measurement's dependence on ``s``, and
:class:`~twinslam.ekf.covariance.StateGaussian` says where each landmark sits.

Each cycle:

1. **Predict** (:meth:`EkfSlam.predict`, table 10.2's prediction): ``mu_r <- mu_r (+) u``,
   ``Sigma_rr <- F_x Sigma_rr F_x^T + F_u Sigma_u F_u^T``, ``Sigma_rm <- F_x Sigma_rm``.
2. **Associate** (:meth:`EkfSlam.update`): the policy decides each observation (matched to a
   landmark, new, or rejected) on :meth:`EkfSlam.belief`, the predicted measurements and
   ``H Sigma H^T`` of every landmark; table 10.2's maximum-likelihood test against every
   landmark and a new-landmark threshold is one such policy.
3. **Update** each matched observation: ``S = H Sigma H^T + R``, ``K = Sigma H^T S^-1``,
   ``mu <- mu + K (z - h(mu))``, ``Sigma <- Sigma - K S K^T``.
4. **Augment** the state with each new landmark by the inverse measurement model.

The models and their Jacobians are in :mod:`twinslam.ekf.models`.  Where the Jacobians are
evaluated is a strategy (:mod:`twinslam.ekf.linearisation`: textbook, first estimates,
observability constrained), and so are the update of the matched observations, what happens to
rejected ambiguous ones and the merging of duplicates (:mod:`twinslam.ekf.variants`).  The
storage of ``mu`` and ``Sigma`` (growable buffers, ``Sigma`` in its lower triangle) is
:class:`twinslam.ekf.covariance.StateGaussian`.

Cost with ``n = d + 2m``: a prediction O(n) (only the robot rows change); a matched observation
O(n) for ``S`` and ``Sigma H^T`` (``H`` has five non-zero columns) and O(n^2) for the rank-2
downdate of ``Sigma``, done in place; a new landmark O(n).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

import numpy as np

from twinslam.ekf import models
from twinslam.ekf.belief import predicted_belief
from twinslam.ekf.config import EkfConfig
from twinslam.ekf.covariance import StateGaussian, check_pose_covariance
from twinslam.ekf.errors import EkfInputError
from twinslam.ekf.linearisation import make_linearisation
from twinslam.ekf.lost import LostFilter
from twinslam.ekf.range_scale import make_range_model
from twinslam.ekf.robot_block import make_robot_block
from twinslam.ekf.variants import make_variants
from twinslam.frontend.association import AssociationPolicy, LandmarkBelief
from twinslam.frontend.association.belief import LandmarkKinds
from twinslam.frontend.association.duplicates import merge_diagnostics
from twinslam.frontend.backend import diagnostics_of
from twinslam.frontend.checks import require_finite, require_positive
from twinslam.frontend.consistency import ConsistencyRecord
from twinslam.frontend.lines import HeadingObservation
from twinslam.frontend.odometry_calibration import CalibrationEstimate
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import (
    Association,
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

__all__ = ["EkfConfig", "EkfSlam"]

log = logging.getLogger(__name__)


class EkfSlam:
    """EKF SLAM with range-bearing point landmarks; implements the front end's ``Backend`` and
    the capabilities ``HeadingUpdates``, ``Diagnostics`` and ``ConsistencyReport`` (its NIS
    monitor; during an inconsistency episode the filter acts as :mod:`twinslam.ekf.lost` says).

    ``initial_pose`` is ``T_map_base`` at the start with covariance ``initial_cov`` (3x3, world
    frame, positive semi-definite); ``policy`` is the association policy asked at every update
    unless associations are passed in ("shared association" mode).  ``initial_odom_pose`` is
    ``T_odom_base`` at the start (default: ``initial_pose``, i.e. map and odom coincide).

    Updates are sequential, one observation at a time, in the order: all matched observations
    (index order), then the new landmarks (index order), so that new landmarks are placed from
    the corrected pose.  The policy decides every observation of a batch against the belief
    before the batch; each update is then linearised at the current (already partly corrected)
    state, which for independent measurement noise equals the joint update of the batch up to
    relinearisation.  The innovation, ``S`` and ``d2`` reported per observation are those of
    its linearisation point, so under a consistent filter the reported ``d2`` are independent
    chi-square(2) draws (the NIS).
    """

    name = "ekf"

    def __init__(
        self,
        config: EkfConfig | None = None,
        *,
        initial_pose: Pose2,
        initial_cov: FloatArray,
        policy: AssociationPolicy,
        initial_odom_pose: Pose2 | None = None,
    ) -> None:
        self.config = cfg = config or EkfConfig()
        cov0 = check_pose_covariance(initial_cov, "EkfSlam initial_cov")
        self._policy = policy
        pose0 = initial_pose.as_array()
        self._robot = make_robot_block(cfg.odometry_calibration, cfg.range_scale_std)
        self._range = make_range_model(self._robot.range_scale_index)
        robot0, robot_cov0 = self._robot.prior(pose0, cov0)
        self._state = StateGaussian(
            robot0, robot_cov0, capacity=cfg.initial_capacity, growth_factor=cfg.growth_factor
        )
        self._lin = make_linearisation(cfg.jacobians, pose0)
        # the variants beside this core (ekf/variants.py)
        variants = make_variants(cfg, self._state, self._correct, self._range, policy.name)
        self._matched = variants.matched
        self._ambiguous = variants.ambiguous
        self._merger = variants.merger
        # the consistency monitor and what the filter does when it is lost (ekf/lost.py)
        self._lost = LostFilter(cfg.consistency, cfg.lost, self._state, self._range)
        self._ids: list[int] = []
        self._index_of: dict[int, int] = {}
        self._kinds = LandmarkKinds()
        self._next_id = 0
        self._odom_pose = initial_odom_pose if initial_odom_pose is not None else initial_pose
        self._stamp_ns: int | None = None
        self._trajectory: list[TrajectoryPoint] = []
        self._version = 0

    # ----------------------------------------------------------------------------------------
    # read-only views
    # ----------------------------------------------------------------------------------------

    @property
    def landmark_count(self) -> int:
        return len(self._ids)

    @property
    def mixture_updates(self) -> int:
        """Rejected observations used in a mixture update so far (``EkfConfig.ambiguous``)."""
        return int(self._ambiguous.diagnostics().get("mixture_updates", 0))

    def diagnostics(self) -> Mapping[str, float]:
        """``{"mixture_updates": n}`` when the mixture update is on, ``{"close_iterated": n}``
        (observations the close-landmark rule iterated), the association policy's own
        counts (e.g. the joint searches cut short), and the odometry calibration's estimate
        when it is carried (:meth:`calibration`)."""
        calibration = self.calibration()
        scale = self.range_scale()
        return {
            **(calibration.as_dict() if calibration is not None else {}),
            **({"range_scale": scale[0], "range_scale_std": scale[1]} if scale else {}),
            **self._ambiguous.diagnostics(),
            **diagnostics_of(self._matched),
            **diagnostics_of(self._policy),
            **(merge_diagnostics(self._merger.merges) if self._merger is not None else {}),
        }

    def consistency(self) -> ConsistencyRecord:
        """The consistency monitor's record: its window tests and inconsistency episodes
        (:class:`~twinslam.frontend.consistency.ConsistencyReport`)."""
        return self._lost.record()

    def calibration(self) -> CalibrationEstimate | None:
        """The odometry calibration ``(k, b)`` and its standard deviations now, or ``None``
        when the filter does not carry it (``EkfConfig.odometry_calibration``)."""
        st = self._state
        d = st.robot_dim
        return self._robot.estimate(st.mean[:d], st.robot_full())

    def range_scale(self) -> tuple[float, float] | None:
        """The range scale ``s`` and its standard deviation now, or ``None`` when the filter
        does not carry it (``EkfConfig.range_scale_std``, :mod:`twinslam.ekf.range_scale`)."""
        i = self._robot.range_scale_index
        if i is None:
            return None
        return float(self._state.mean[i]), math.sqrt(max(self._state.variance(i), 0.0))

    @property
    def dim(self) -> int:
        """Length of the state vector, ``d + 2 m`` (``d``: the robot block's entries)."""
        return self._state.dim

    @property
    def capacity(self) -> int:
        """Landmarks the preallocated buffers hold before the next reallocation."""
        return self._state.capacity

    @property
    def state(self) -> FloatArray:
        """A copy of the state vector ``[x, y, theta, (k, b,) (s,) m1_x, m1_y, ...]``."""
        return self._state.mean.copy()

    @property
    def covariance(self) -> FloatArray:
        """A copy of the dense ``dim x dim`` covariance."""
        return self._state.dense()

    @property
    def landmark_ids(self) -> IntArray:
        """Ids in state order (landmark ``k`` occupies state entries ``d + 2k, d + 2k + 1``,
        ``d`` the robot block's entries)."""
        return np.array(self._ids, dtype=np.int64)

    def pose(self) -> Pose2:
        """The map-frame robot pose ``T_map_base``."""
        x = self._state.mean
        return Pose2(float(x[0]), float(x[1]), float(x[2]))

    def belief(self) -> LandmarkBelief:
        """The map as an association policy needs it, at the current pose
        (:func:`twinslam.ekf.belief.predicted_belief`); its ``joint_hph`` refuses
        (:class:`EkfError`) once the filter has changed since this belief was made."""
        version = self._version

        def current() -> bool:
            return self._version == version

        ids = self.landmark_ids
        return predicted_belief(
            self._state, self._lin, self._range, self.pose(), ids, self._kinds.of(ids), current
        )

    # ----------------------------------------------------------------------------------------
    # Backend protocol: predict, associate + update + augment, estimate
    # ----------------------------------------------------------------------------------------

    def predict(self, step: OdometryStep) -> None:
        """Propagate with one body-frame odometry increment (see :func:`models.motion`).

        ``mu_r <- mu_r (+) delta``; ``Sigma_rr <- F_x Sigma_rr F_x^T + F_u Sigma_u F_u^T`` with
        ``Sigma_u`` the step's own covariance (from the front end's wheel or velocity noise
        model: no tuned process noise); ``Sigma_rm <- F_x Sigma_rm``.  O(n).  With the odometry
        calibration the increment is first corrected by it over the step's span
        ``dt = (stamp_ns - prev_stamp_ns) / 1e9`` and ``F_x`` gains its columns
        (:mod:`twinslam.ekf.robot_block`).
        """
        cov_u = step.validate(error=EkfInputError)
        delta = step.delta.as_array()
        self._check_time(step.stamp_ns, "odometry step")

        if not self._trajectory:
            self._record(step.prev_stamp_ns)
        st = self._state
        x = st.mean
        d = st.robot_dim
        dt_s = (step.stamp_ns - step.prev_stamp_ns) / 1e9
        new, f, q = self._robot.motion(x[:d], delta, dt_s, cov_u, self._lin)
        x[:d] = new
        st.propagate_robot(f, q)
        self._odom_pose = step.odom_pose
        self._stamp_ns = step.stamp_ns
        self._version += 1
        self._record(step.stamp_ns)

    def update(
        self, observations: Observations, associations: Sequence[Association] | None = None
    ) -> UpdateReport:
        """Associate (unless ``associations`` are given), correct with every matched
        observation, augment the state with every new one, then hand the rejected ones to the
        ambiguous-observation strategy.

        Every input is validated before the state is touched
        (:meth:`Observations.validate`, :meth:`Observations.check_associations`); a bad
        observation, covariance or association raises :class:`EkfInputError` and leaves the
        filter as it was.
        """
        obs = observations
        obs.validate(error=EkfInputError)
        self._check_time(obs.stamp_ns, "observations")
        prior: LandmarkBelief | None = None  # the belief the filter's own policy decides on
        if associations is None:
            prior = self.belief()
            associations = self._policy.associate(obs, prior)
        plan = obs.check_associations(associations, self._index_of.keys(), error=EkfInputError)
        if self._lost.lost:
            plan = self._lost.screen(obs, plan, self._index_of)

        matched = [a for a in plan if a.decision is Decision.MATCHED]
        new = [a for a in plan if a.decision is Decision.NEW]
        outcomes = [
            ObservationOutcome(a.index, Decision.REJECTED, a.landmark_id)
            for a in plan
            if a.decision is Decision.REJECTED
        ]
        outcomes += self._update_matched(obs, matched)
        outcomes += [self._augment(obs, a) for a in new]
        if prior is not None:
            self._ambiguous.resolve(obs, outcomes, prior)
        outcomes.sort(key=lambda o: o.index)
        if self._merger is not None:
            self._merge_duplicates(obs.stamp_ns, outcomes)
        self._lost.observe(obs.stamp_ns, outcomes)

        self._stamp_ns = obs.stamp_ns
        self._version += 1
        self._record(obs.stamp_ns)
        if new:
            log.debug(
                "%d ns: %d new landmarks (%d in the map)", obs.stamp_ns, len(new), len(self._ids)
            )
        return UpdateReport(obs.stamp_ns, tuple(outcomes))

    def heading(self) -> tuple[float, float]:
        """The map-frame heading estimate and its variance (what the compass gates against)."""
        return float(self._state.mean[2]), self._state.variance(2)

    def update_heading(self, heading: HeadingObservation) -> ObservationOutcome:
        """Correct with a direct measurement of the map-frame heading (the structural compass:
        the direction of walls against the map's): ``z = theta + v``, ``H = e_3``,
        ``S = Sigma_thth + var``.

        The scalar update ``Sigma -= w w^T`` with ``w = Sigma e_3 / sqrt(S)`` uses the same
        in-place downdate as the landmark updates.  Returns the innovation, ``S`` and ``d2``.
        """
        z, var = float(heading.heading_rad), float(heading.var)
        where = f"heading observation at {heading.stamp_ns} ns"
        require_finite(where, error=EkfInputError, heading_rad=z)
        require_positive(where, error=EkfInputError, var=var)
        self._check_time(heading.stamp_ns, "heading observation")
        st = self._state
        n = st.dim
        x = st.mean
        col = st.column(2)
        s = float(col[2]) + var
        y = wrap_angle(z - float(x[2]))
        root = math.sqrt(s)
        w = (col / root).reshape(n, 1)
        x += w[:, 0] * (y / root)
        x[2] = wrap_angle(float(x[2]))
        st.downdate(w)
        self._stamp_ns = heading.stamp_ns
        self._version += 1
        self._record(heading.stamp_ns)
        return ObservationOutcome(
            -1, Decision.MATCHED, None, np.array([y]), np.array([[s]]), y * y / s
        )

    def estimate(self) -> Estimate:
        """The current belief: map-frame pose, world-frame pose covariance, landmarks and their
        2x2 covariances, and ``T_map_odom = T_map_base @ inverse(T_odom_base)``."""
        st = self._state
        pose = self.pose()
        return Estimate(
            stamp_ns=self._stamp_ns if self._stamp_ns is not None else 0,
            pose=pose,
            pose_cov=st.robot_block(),
            landmark_ids=self.landmark_ids,
            landmarks=st.mean[st.robot_dim :].reshape(st.landmarks, 2).copy(),
            landmark_covs=st.landmark_blocks(),
            map_to_odom=pose @ self._odom_pose.inverse(),
            landmark_kinds=self._kinds.of(self._ids),
        )

    def trajectory(self) -> list[TrajectoryPoint]:
        """The filter's history: one point per distinct stamp, the belief after the last predict
        or update at that stamp (the first point is the initial pose at the first step's start)."""
        return list(self._trajectory)

    # ----------------------------------------------------------------------------------------
    # the correction and the augmentation
    # ----------------------------------------------------------------------------------------

    def _update_matched(
        self, obs: Observations, matched: Sequence[Association]
    ) -> list[ObservationOutcome]:
        """The matched observations, one at a time (the poorly linearised ones iterated,
        :class:`CloseLandmarkRule`), or jointly by the iterated update."""
        landmarks = [self._index_of[a.landmark_id] for a in matched if a.landmark_id is not None]
        return self._matched(obs, matched, landmarks)

    def _correct(self, j: int, obs: Observations, i: int) -> tuple[FloatArray, FloatArray, float]:
        """Correct with observation ``i`` of the landmark at state index ``j``; returns the
        innovation ``y``, its covariance ``S`` and ``d2 = y^T S^-1 y``.

        ``S = H Sigma H^T + R``, ``K = Sigma H^T S^-1``, ``mu <- mu + K y``,
        ``Sigma <- Sigma - K S K^T``, written as ``Sigma <- Sigma - W W^T`` with
        ``W = Sigma H^T L^-T`` and ``S = L L^T`` (2x2 Cholesky).  ``H`` touches the five
        columns ``(0, 1, 2, a, a + 1)``, so ``Sigma H^T`` costs O(n).

        Why this form and not Joseph's ``(I - K H) Sigma (I - K H)^T + K R K^T`` (Bucy &
        Joseph, 1968): the two are equal for the optimal gain, and restricted to the columns
        ``H`` touches Joseph's form is the rank-4 update ``Sigma - K A^T - A K^T + K S K^T``
        (``A = Sigma H^T``), whose only advantage -- errors in ``K`` enter to second order --
        buys nothing here, where ``K`` comes from a 2x2 Cholesky solve with ``S >= R > 0``
        (relative error ~ eps cond(S)); its four n x n terms are no more positive definite than
        ours in floating point.  The downdate subtracts a PSD matrix bounded by the prior
        (``W W^T <= Sigma`` since ``S >= H Sigma H^T``), and symmetry holds by construction
        (:meth:`StateGaussian.downdate`).  The tests check positive definiteness over long,
        noisy runs.
        """
        st = self._state
        x = st.mean
        a = st.offset(j)
        px, py, th = float(x[0]), float(x[1]), float(x[2])
        dx, dy = float(x[a]) - px, float(x[a + 1]) - py
        q = max(dx * dx + dy * dy, models.MIN_SQUARED_RANGE_M2)
        r = math.sqrt(q)
        h, r_pred = self._range.one(x, self._lin.measurement(j, dx, dy, q, r), r)
        extra = self._range.columns
        cols = [0, 1, 2, a, a + 1, *extra]
        pht = st.landmark_columns(a, extra) @ h.T  # (n, 2) = Sigma H^T
        s = h @ pht[cols] + obs.cov[i]  # H Sigma_cc H^T + R
        s = 0.5 * (s + s.T)
        y = np.array(
            [
                float(obs.range_m[i]) - r_pred,
                wrap_angle(float(obs.bearing_rad[i]) - (math.atan2(dy, dx) - th)),
            ]
        )
        return y, s, st.update_2d(pht, s, y, "innovation covariance")

    def _augment(self, obs: Observations, a: Association) -> ObservationOutcome:
        """Append a landmark from observation ``a.index`` (inverse measurement model).

        ``m = g(mu_r, z)``; ``Sigma_mm = G_r Sigma_rr G_r^T + G_z R G_z^T``;
        ``Sigma_m,: = G_r Sigma_r,:``.  With ``landmark_init = "placeholder"``:
        ``Sigma_mm = v I``, no cross terms, then the observation as an update.
        """
        i = a.index
        landmark_id = a.landmark_id
        if landmark_id is None:
            while self._next_id in self._index_of:
                self._next_id += 1
            landmark_id = self._next_id
        self._next_id = max(self._next_id, landmark_id + 1)

        st = self._state
        n = st.dim
        mean, g_r, g_z, g_e = self._range.inverse(
            st.mean, float(obs.range_m[i]), float(obs.bearing_rad[i])
        )
        g_r = self._lin.augmentation(mean, g_r)
        if self.config.landmark_init == "inverse":
            p_mm = g_r @ st.robot_block() @ g_r.T + g_z @ obs.cov[i] @ g_z.T
            cross = g_r @ st.robot_rows()
            extra = list(self._range.columns)
            if extra:  # the range scale's column of the inverse model, G_e
                p_e = st.columns(extra)  # (n, e)
                cross += g_e @ p_e.T
                p_re = g_r @ p_e[:3] @ g_e.T
                p_mm += g_e @ p_e[extra] @ g_e.T + p_re + p_re.T
            st.append_landmark(mean, cross, 0.5 * (p_mm + p_mm.T))
        else:
            v = self.config.placeholder_variance_m2
            st.append_landmark(mean, np.zeros((2, n)), v * np.eye(2))
        j = len(self._ids)
        self._ids.append(landmark_id)
        self._index_of[landmark_id] = j
        self._kinds.add(landmark_id, obs, i)
        if self.config.landmark_init == "inverse":
            return ObservationOutcome(i, Decision.NEW, landmark_id)
        y, s, d2 = self._correct(j, obs, i)
        return ObservationOutcome(i, Decision.NEW, landmark_id, y, s, d2)

    def _merge_duplicates(self, stamp_ns: int, outcomes: Sequence[ObservationOutcome]) -> None:
        """Record the frame's landmarks, merge the map's duplicates (:mod:`twinslam.ekf.merging`)
        and drop the removed landmarks' ids."""
        assert self._merger is not None
        self._merger.observed(
            o.landmark_id for o in outcomes
            if o.decision is not Decision.REJECTED and o.landmark_id is not None
        )
        for j in self._merger.merge(stamp_ns, self._ids, self._kinds.of(self._ids)):
            del self._ids[j]
            self._lin.remove(j)
            self._index_of = {lid: k for k, lid in enumerate(self._ids)}

    # ----------------------------------------------------------------------------------------
    # bookkeeping
    # ----------------------------------------------------------------------------------------

    def _record(self, stamp_ns: int) -> None:
        point = TrajectoryPoint(stamp_ns, self.pose(), self._state.robot_block())
        if self._trajectory and self._trajectory[-1].stamp_ns == stamp_ns:
            self._trajectory[-1] = point
        else:
            self._trajectory.append(point)

    def _check_time(self, stamp_ns: int, what: str) -> None:
        if self._stamp_ns is not None and stamp_ns < self._stamp_ns:
            raise EkfInputError(
                f"{what} at {stamp_ns} ns is older than the filter ({self._stamp_ns} ns): "
                "samples must be processed in time order"
            )

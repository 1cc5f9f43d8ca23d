"""EKF SLAM for point landmarks observed by range and bearing: the project's reference back end.

State and covariance (DESIGN.md, "Contracts")::

    x = [x, y, theta, m1_x, m1_y, m2_x, m2_y, ...]        (map frame, metres / radians)
    P = dense (3 + 2m) x (3 + 2m) covariance of x

The models and their Jacobians are in :mod:`twinslam.ekf.models` (Thrun, Burgard & Fox,
*Probabilistic Robotics*, sections 10.2-10.3).  The loop is the one of seed 000 ("EKF SLAM Loop"):
every :class:`OdometryStep` predicts, every batch of :class:`Observations` is associated by the
front end's policy against this filter's own :class:`LandmarkBelief` and then corrects.

Cost of each operation, with ``n = 3 + 2m``:

- ``predict``: only the robot rows and columns change, ``P_rr = F P_rr F^T + Q`` and
  ``P_mr = P_mr F^T`` (O(n)); the landmark block is untouched.
- one matched observation: ``H`` has five non-zero columns ``c = (0, 1, 2, j, j + 1)``, so
  ``S = H P_cc H^T + R`` and ``P H^T = P[:, c] H_c^T`` cost O(n); the covariance update is a
  single rank-2 downdate done in place by BLAS on the lower triangle of the preallocated ``P``
  (O(n^2): half the matrix read and written once, no n x n temporary).
- a new landmark: inverse measurement model, O(n) new rows and columns.

``P`` lives in the lower triangle (entries ``(i, j)``, ``i >= j``) of a preallocated square
buffer whose capacity grows geometrically (factor ``growth_factor``), so adding a landmark copies
nothing in the common case and the occasional reallocation is amortised O(n) per landmark.
Everything that reads ``P`` reads that triangle (mirroring where it needs a full row or block);
the upper triangle of the buffer is never read.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.lib.stride_tricks import as_strided

from twinslam.ekf import models
from twinslam.ekf._blas import downdate_lower
from twinslam.ekf.errors import EkfError, EkfInputError
from twinslam.frontend.association import (
    Association,
    AssociationPolicy,
    LandmarkBelief,
    innovations,
)
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.lines import HeadingObservation
from twinslam.frontend.noise import scale_variances
from twinslam.frontend.se2 import Pose2, wrap_angle, wrap_angles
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

log = logging.getLogger(__name__)

#: Relative tolerance for "symmetric" when checking a covariance handed to the filter.
_SYMMETRY_RTOL = 1e-9


@dataclass(frozen=True)
class EkfConfig:
    """Options of :class:`EkfSlam`.

    - ``landmark_init``: ``"inverse"`` (default) initialises a new landmark from the inverse
      measurement model with its proper covariance ``G_r P_rr G_r^T + G_z R G_z^T`` and cross
      terms ``G_r P_r,:``; ``"placeholder"`` puts the landmark at the inverse-model mean with an
      uncorrelated ``placeholder_variance_m2 * I`` covariance and then applies the observation as
      an ordinary update (what several course implementations do; it loses ~9 of the 16 digits
      in that update, kept for comparison only).
    - ``placeholder_variance_m2``: the variance used by ``"placeholder"`` [m^2].
    - ``initial_capacity``: landmarks the covariance buffer holds before it first grows.
    - ``growth_factor``: capacity multiplier when the buffer is full (> 1).
    - ``iterations``: ``1`` (default) is the ordinary EKF: one observation at a time, each
      linearised once.  ``N > 1`` switches to the iterated EKF (Gauss-Newton on the posterior
      mode, Bell & Cathey 1993; Bar-Shalom, Li & Kirubarajan 2001, section 10.3.2): all matched
      observations of a batch are stacked into one joint update and relinearised up to ``N``
      times (see :meth:`EkfSlam._update_iterated`).  It matters when an update corrects a large
      error (a loop closed after a long stretch without landmarks), where one linearisation at
      the prior mean puts the mean in the wrong place and shrinks the covariance too much.
    - ``iteration_tol``: the iterated update stops when no state entry moved more than this
      (metres or radians) in an iteration.
    - ``jacobians``: where the Jacobians are evaluated.  ``"current"`` (default) is the
      textbook EKF: at the latest estimate.  ``"first_estimates"`` is the first-estimates
      Jacobian EKF (FEJ-EKF; Huang, Mourikis & Roumeliotis, "Observability-based rules for
      designing consistent EKF SLAM estimators", IJRR 29(5), 2010): each landmark's measurement
      Jacobian is evaluated at the landmark's *first* estimate and the robot's propagated
      (pre-update) position, and the propagation Jacobian uses the difference of propagated
      positions, ``F_x[:2, 2] = J (p_{k+1|k} - p_{k|k-1})``; a new landmark's initialisation
      Jacobian takes its heading column at the propagated position too (see
      :meth:`EkfSlam._add_landmark`).  The textbook EKF linearises the
      same landmark at different points over time and so gains information along directions
      no range-bearing measurement observes -- a rotation and translation of the whole map --
      and its heading variance shrinks below anything the data supports (over-confident after a
      long drift, the classic EKF SLAM inconsistency).  With first estimates the linearised
      system keeps those three unobservable directions.  The innovation is still
      ``z - h(x)`` at the current estimate.  It is a one-linearisation method: it cannot be
      combined with ``iterations > 1``.  ``"observability_constrained"`` (OC-EKF, the same
      paper's recommendation; Hesch, Kottas, Bowman & Roumeliotis, IEEE T-RO 30(1), 2014, for
      the projection) propagates as FEJ does but takes each measurement Jacobian at the current
      estimate and then moves it, by the least change (Frobenius norm), onto the Jacobians that
      are blind to the three unobservable directions *as FEJ's linearisation sees them* (robot
      at its propagated position, landmark at its first estimate;
      :func:`twinslam.ekf.models.constrain_observability`).  It keeps FEJ's consistency where
      a landmark's first estimate was poor: FEJ then linearises far from where the landmark
      is believed to be (a landmark first seen under a heading error of 20 degrees, observed
      again from 2 m), the OC-EKF as close to it as the constraint allows.  One
      linearisation, like FEJ.
    - ``ambiguous``: what the filter does with an observation its (unknown-association) policy
      rejected because it could not tell neighbouring landmarks apart.  ``"reject"`` (default):
      nothing, as the policy said.  ``"mixture"``: the Gaussian-sum update (Alspach & Sorenson,
      IEEE TAC 17(4), 1972; the collapse is the one of the probabilistic data association
      filter, Bar-Shalom, Daum & Huang, IEEE CSM 29(6), 2009): one EKF update per candidate
      landmark, weighted by its likelihood ``N(y_j; 0, S_j)``, collapsed into one Gaussian by
      moment matching (the mean of the updated means; the mean of the updated covariances plus
      the spread of the means).  The candidates are the landmarks no other observation of the
      frame took with ``d2 < ambiguous_gate_d2`` on the belief the policy decided the frame on.
      The update is made only when there are at least two, all within ``ambiguous_radius_m`` of
      the likeliest, and the gate reaches no farther than ``ambiguous_max_extent_m`` from it
      (``sqrt(gate * max(S_rr, r^2 S_bb))`` of the likeliest candidate's ``S``): a wider gate
      could hold a landmark the map does not have, whose observation the mixture would then
      give to the wrong cluster.  Only with the filter's own unknown-association policy (with
      known association a rejected observation is a misread id).
      :attr:`EkfSlam.mixture_updates` counts them; the update report keeps the policy's
      ``REJECTED``.  One linearisation per candidate: not with ``iterations > 1``.
    - ``ambiguous_range_variance_scale`` / ``ambiguous_bearing_variance_scale``: the mixture's
      weights take the observation's range and bearing variance as these fractions of the
      covariance it updates with (1 by default): where that covariance is inflated for errors
      correlated between successive sightings (which must not count as independent
      information), the fractions undo the inflation, because a weight asks how likely this
      one measurement is from each candidate, which its own spread answers.  The updates, and
      the choice of candidates, keep the observation's covariance.
    """

    landmark_init: Literal["inverse", "placeholder"] = "inverse"
    placeholder_variance_m2: float = 1e9
    initial_capacity: int = 32
    growth_factor: float = 2.0
    iterations: int = 1
    iteration_tol: float = 1e-6
    jacobians: Literal["current", "first_estimates", "observability_constrained"] = "current"
    ambiguous: Literal["reject", "mixture"] = "reject"
    ambiguous_gate_d2: float = 16.0
    ambiguous_radius_m: float = 0.5
    ambiguous_max_extent_m: float = math.inf
    ambiguous_range_variance_scale: float = 1.0
    ambiguous_bearing_variance_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.landmark_init not in ("inverse", "placeholder"):
            raise ConfigError(
                f"ekf.landmark_init must be 'inverse' or 'placeholder', got {self.landmark_init!r}"
            )
        v = self.placeholder_variance_m2
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"ekf.placeholder_variance_m2 must be positive, got {v!r}")
        if self.initial_capacity < 1:
            raise ConfigError(f"ekf.initial_capacity must be >= 1, got {self.initial_capacity}")
        g = self.growth_factor
        if not (math.isfinite(g) and g > 1.0):
            raise ConfigError(f"ekf.growth_factor must be > 1, got {g!r}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ConfigError(f"ekf.iterations must be an integer >= 1, got {self.iterations!r}")
        tol = self.iteration_tol
        if not (math.isfinite(tol) and tol > 0):
            raise ConfigError(f"ekf.iteration_tol must be positive, got {tol!r}")
        if self.jacobians not in ("current", "first_estimates", "observability_constrained"):
            raise ConfigError(
                "ekf.jacobians must be 'current', 'first_estimates' or "
                f"'observability_constrained', got {self.jacobians!r}"
            )
        if self.jacobians != "current" and self.iterations > 1:
            raise ConfigError(
                f"ekf.jacobians = {self.jacobians!r} linearises once per update; it cannot be "
                f"combined with ekf.iterations = {self.iterations} (use 1)"
            )
        if self.ambiguous not in ("reject", "mixture"):
            raise ConfigError(
                f"ekf.ambiguous must be 'reject' or 'mixture', got {self.ambiguous!r}"
            )
        if self.ambiguous == "mixture" and self.iterations > 1:
            raise ConfigError(
                "ekf.ambiguous = 'mixture' updates once per candidate landmark; it cannot be "
                f"combined with ekf.iterations = {self.iterations} (use 1)"
            )
        gate = self.ambiguous_gate_d2
        if not (math.isfinite(gate) and gate > 0):
            raise ConfigError(f"ekf.ambiguous_gate_d2 must be positive, got {gate!r}")
        radius = self.ambiguous_radius_m
        if not (math.isfinite(radius) and radius >= 0):
            raise ConfigError(f"ekf.ambiguous_radius_m must be >= 0, got {radius!r}")
        extent = self.ambiguous_max_extent_m
        if math.isnan(extent) or extent <= 0:
            raise ConfigError(
                f"ekf.ambiguous_max_extent_m must be positive (or .inf), got {extent!r}"
            )
        for name in ("ambiguous_range_variance_scale", "ambiguous_bearing_variance_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"ekf.{name} must be positive, got {value!r}")


def _check_psd3(cov: FloatArray, what: str) -> FloatArray:
    """A finite symmetric positive semi-definite 3x3 matrix, or :class:`EkfInputError`.

    Every predict checks its step's covariance, so the common case is written in scalars (a
    3x3 LDL^T of the symmetric part shifted by ``1e-12`` of its scale, ~10x cheaper than the
    numpy calls); only a matrix that fails it gets the eigenvalue test."""
    c = np.asarray(cov, dtype=np.float64)
    if c.shape != (3, 3):
        raise EkfInputError(f"{what}: expected a 3x3 covariance, got shape {c.shape}")
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = c.tolist()
    values = (a00, a01, a02, a10, a11, a12, a20, a21, a22)
    if not all(math.isfinite(v) for v in values):
        raise EkfInputError(f"{what}: covariance has non-finite entries {c.tolist()}")
    scale = max(max(abs(v) for v in values), 1e-300)
    tol = _SYMMETRY_RTOL * scale
    if abs(a01 - a10) > tol or abs(a02 - a20) > tol or abs(a12 - a21) > tol:
        raise EkfInputError(f"{what}: covariance is not symmetric {c.tolist()}")
    s01, s02, s12 = 0.5 * (a01 + a10), 0.5 * (a02 + a20), 0.5 * (a12 + a21)
    shift = 1e-12 * scale
    d0 = a00 + shift
    if d0 > 0.0:
        l10, l20 = s01 / d0, s02 / d0
        d1 = a11 + shift - l10 * s01
        if d1 > 0.0:
            r12 = s12 - l20 * s01
            d2 = a22 + shift - l20 * s02 - r12 * r12 / d1
            if d2 > 0.0:
                return c
    low = float(np.linalg.eigvalsh(0.5 * (c + c.T))[0])
    if low < -1e-12 * scale:
        raise EkfInputError(
            f"{what}: covariance is not positive semi-definite (smallest eigenvalue {low:.3g})"
        )
    return c


class EkfSlam:
    """EKF SLAM with range-bearing point landmarks; implements the front end's ``Backend``.

    ``initial_pose`` is ``T_map_base`` at the start with covariance ``initial_cov`` (3x3, world
    frame, positive semi-definite); ``policy`` is the association policy asked at every update
    unless associations are passed in ("shared association" mode).  ``initial_odom_pose`` is
    ``T_odom_base`` at the start (default: ``initial_pose``, i.e. map and odom coincide).

    Updates are sequential, one observation at a time, in the order: all matched observations
    (index order), then the new landmarks (index order), so that new landmarks are placed from the
    corrected pose.  The policy decides every observation of a batch against the belief before
    the batch; each update is then linearised at the current (already partly corrected) state,
    which for independent measurement noise equals the batch update up to relinearisation
    (and that relinearisation is a small gain).  The innovation,
    ``S`` and ``d2`` reported per observation are those of that linearisation point, so the
    reported ``d2`` are independent chi-square(2) draws under a consistent filter (NIS).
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
        self.config = config or EkfConfig()
        cov0 = _check_psd3(initial_cov, "EkfSlam initial_cov")
        self._policy = policy
        self._cap = self.config.initial_capacity
        dim = 3 + 2 * self._cap
        self._x: FloatArray = np.zeros(dim)
        self._pbuf: FloatArray = np.zeros((dim, dim))
        self._x[:3] = initial_pose.as_array()
        self._pbuf[:3, :3] = 0.5 * (cov0 + cov0.T)
        # FEJ's propagation serves FEJ and OC; the measurement Jacobian is FEJ's (at the first
        # estimates) or OC's (the current one, projected; see EkfConfig.jacobians)
        self._fej_propagation = self.config.jacobians != "current"
        self._fej_jacobian = self.config.jacobians == "first_estimates"
        self._oc = self.config.jacobians == "observability_constrained"
        # the mixture update serves the filter's own unknown-association policy only
        self._mixture = self.config.ambiguous == "mixture" and policy.name != "known"
        # first-estimates bookkeeping: every landmark's first estimate, and the robot position
        # as last propagated (before the updates at that stamp)
        self._first: FloatArray = np.zeros((self._cap, 2))
        self._lin_xy: FloatArray = self._x[:2].copy()
        self._ids: list[int] = []
        self._index_of: dict[int, int] = {}
        self._next_id = 0
        self._odom_pose = initial_odom_pose if initial_odom_pose is not None else initial_pose
        self._stamp_ns: int | None = None
        self._trajectory: list[TrajectoryPoint] = []
        self._version = 0
        self._mixture_updates = 0

    # ----------------------------------------------------------------------------------------
    # read-only views
    # ----------------------------------------------------------------------------------------

    @property
    def landmark_count(self) -> int:
        return len(self._ids)

    @property
    def mixture_updates(self) -> int:
        """Rejected observations the filter used in a Gaussian-sum update so far
        (``EkfConfig.ambiguous = "mixture"``)."""
        return self._mixture_updates

    @property
    def dim(self) -> int:
        """Length of the state vector, ``3 + 2 m``."""
        return 3 + 2 * len(self._ids)

    @property
    def capacity(self) -> int:
        """Landmarks the preallocated buffers hold before the next reallocation."""
        return self._cap

    @property
    def state(self) -> FloatArray:
        """A copy of the state vector ``[x, y, theta, m1_x, m1_y, ...]``."""
        out: FloatArray = self._x[: self.dim].copy()
        return out

    @property
    def covariance(self) -> FloatArray:
        """A copy of the dense ``dim x dim`` covariance."""
        n = self.dim
        lower = np.tril(self._pbuf[:n, :n])
        out: FloatArray = lower + np.tril(lower, -1).T
        return out

    @property
    def landmark_ids(self) -> IntArray:
        """Ids in state order (landmark ``k`` occupies state entries ``3 + 2k, 4 + 2k``)."""
        return np.array(self._ids, dtype=np.int64)

    def pose(self) -> Pose2:
        """The map-frame robot pose ``T_map_base``."""
        return Pose2(float(self._x[0]), float(self._x[1]), float(self._x[2]))

    def _robot_cov(self) -> FloatArray:
        """The 3x3 robot block ``P_rr`` (a symmetric copy made from the lower triangle)."""
        out: FloatArray = self._pbuf[:3, :3].copy()
        out[0, 1], out[0, 2], out[1, 2] = out[1, 0], out[2, 0], out[2, 1]
        return out

    def _landmark_blocks(self) -> FloatArray:
        """The ``(m, 2, 2)`` landmark diagonal blocks of ``P`` (symmetric copies, O(m))."""
        m = len(self._ids)
        item = self._pbuf.itemsize
        dim = self._pbuf.shape[0]
        view: FloatArray = as_strided(
            self._pbuf[3:, 3:],
            shape=(m, 2, 2),
            strides=(2 * (dim + 1) * item, dim * item, item),
            writeable=False,
        )
        out: FloatArray = view.copy()
        out[:, 0, 1] = out[:, 1, 0]
        return out

    def belief(self) -> LandmarkBelief:
        """The map as an association policy needs it, at the current pose.

        ``hph[j] = H_j P H_j^T`` from the robot block, the robot-landmark cross block and the
        landmark's own block (the five columns ``H_j`` touches).  ``joint_hph`` stacks several
        landmarks with their cross terms; it refuses (:class:`EkfError`) once the filter has
        changed since this belief was made.
        """
        m = len(self._ids)
        n = 3 + 2 * m
        x = self._x
        p = self._pbuf
        positions = x[3:n].reshape(m, 2).copy()
        z, h_r, h_m = models.observe_many(x[:3], positions)
        if self._oc:  # the update's own Jacobians (see EkfConfig.jacobians)
            h_r, h_m = models.constrain_observability(h_r, h_m, self._lin_xy, self._first[:m])
        elif self._fej_jacobian:  # the update's own Jacobians (z stays at the current estimate)
            lin = np.array([self._lin_xy[0], self._lin_xy[1], x[2]])
            _, h_r, h_m = models.observe_many(lin, self._first[:m])
        p_rr = self._robot_cov()
        p_rm = p[3:n, :3].reshape(m, 2, 3).transpose(0, 2, 1)  # (m, 3, 2), from P_mr
        p_mm = self._landmark_blocks()
        h_r_t = h_r.transpose(0, 2, 1)
        h_m_t = h_m.transpose(0, 2, 1)
        cross = h_r @ p_rm @ h_m_t
        hph = h_r @ p_rr @ h_r_t + cross + cross.transpose(0, 2, 1) + h_m @ p_mm @ h_m_t
        hph = 0.5 * (hph + hph.transpose(0, 2, 1))
        version = self._version

        def joint_hph(indices: Sequence[int]) -> FloatArray:
            if self._version != version:
                raise EkfError("joint_hph called on a belief the filter has moved past")
            idx = [int(i) for i in indices]
            for i in idx:
                if not 0 <= i < m:
                    raise EkfError(f"joint_hph: landmark index {i} outside 0..{m - 1}")
            k = len(idx)
            cols = [0, 1, 2]
            h = np.zeros((2 * k, 3 + 2 * k))
            for row, i in enumerate(idx):
                cols += [3 + 2 * i, 4 + 2 * i]
                h[2 * row : 2 * row + 2, :3] = h_r[i]
                h[2 * row : 2 * row + 2, 3 + 2 * row : 5 + 2 * row] = h_m[i]
            c = np.asarray(cols)
            sub = self._pbuf[np.ix_(c, c)]
            sub = np.where(c[:, None] >= c[None, :], sub, sub.T)  # lower triangle only
            out: FloatArray = h @ sub @ h.T
            return 0.5 * (out + out.T)

        return LandmarkBelief(
            pose=self.pose(),
            landmark_ids=self.landmark_ids,
            positions=positions,
            predicted=z,
            hph=hph,
            joint_hph=joint_hph,
        )

    # ----------------------------------------------------------------------------------------
    # Backend protocol
    # ----------------------------------------------------------------------------------------

    def predict(self, step: OdometryStep) -> None:
        """Propagate with one body-frame odometry increment (see :func:`models.motion`).

        ``x_r' = x_r (+) delta``; ``P_rr' = F_x P_rr F_x^T + F_u Sigma_u F_u^T`` with ``Sigma_u``
        the step's own covariance (from the front end's wheel/velocity noise model: no tuned Q);
        ``P_rm' = F_x P_rm``.  O(n).
        """
        delta = step.delta.as_array()
        if not np.all(np.isfinite(delta)):
            raise EkfInputError(
                f"odometry step at {step.stamp_ns} ns: delta is not finite {delta.tolist()}"
            )
        odom = step.odom_pose.as_array()
        if not np.all(np.isfinite(odom)):
            raise EkfInputError(
                f"odometry step at {step.stamp_ns} ns: odom_pose is not finite {odom.tolist()}"
            )
        cov_u = _check_psd3(step.cov, f"odometry step at {step.stamp_ns} ns")
        if step.stamp_ns < step.prev_stamp_ns:
            raise EkfInputError(
                f"odometry step ends at {step.stamp_ns} ns before it starts "
                f"({step.prev_stamp_ns} ns)"
            )
        self._check_time(step.stamp_ns, "odometry step")

        if not self._trajectory:
            self._record(step.prev_stamp_ns)
        n = self.dim
        p = self._pbuf
        new, f_x, f_u = models.motion(self._x[:3], delta)
        if self._fej_propagation:
            f_x[0, 2] = -(float(new[1]) - float(self._lin_xy[1]))
            f_x[1, 2] = float(new[0]) - float(self._lin_xy[0])
            self._lin_xy = new[:2].copy()
        self._x[:3] = new
        p_rr = f_x @ self._robot_cov() @ f_x.T + f_u @ cov_u @ f_u.T
        p[:3, :3] = 0.5 * (p_rr + p_rr.T)
        if n > 3:
            p_mr = p[3:n, :3]  # P_mr' = P_mr F_x^T, i.e. P_rm' = F_x P_rm
            p_mr[...] = p_mr @ f_x.T
        self._odom_pose = step.odom_pose
        self._stamp_ns = step.stamp_ns
        self._version += 1
        self._record(step.stamp_ns)

    def update(
        self, observations: Observations, associations: Sequence[Association] | None = None
    ) -> UpdateReport:
        """Associate (unless ``associations`` are given) and correct with every observation.

        Every input is validated before the state is touched; a bad observation, covariance or
        association raises :class:`EkfInputError` and leaves the filter as it was.
        """
        self._check_observations(observations)
        self._check_time(observations.stamp_ns, "observations")
        prior: LandmarkBelief | None = None  # the belief the filter's own policy decides on
        if associations is None:
            prior = self.belief()
            associations = self._policy.associate(observations, prior)
        plan = self._check_associations(observations, associations)

        outcomes: list[ObservationOutcome] = []
        matched = [a for a in plan if a.decision is Decision.MATCHED]
        new = [a for a in plan if a.decision is Decision.NEW]
        for a in plan:
            if a.decision is Decision.REJECTED:
                outcomes.append(ObservationOutcome(a.index, Decision.REJECTED, a.landmark_id))
        if self.config.iterations > 1 and matched:
            outcomes.extend(self._update_iterated(observations, matched))
        for a in matched if self.config.iterations == 1 else ():
            assert a.landmark_id is not None  # checked in _check_associations
            y, s, d2 = self._update_one(self._index_of[a.landmark_id], observations, a.index)
            outcomes.append(ObservationOutcome(a.index, Decision.MATCHED, a.landmark_id, y, s, d2))
        for a in new:
            outcomes.append(self._add_landmark(observations, a))
        if self._mixture and prior is not None:
            taken = {o.landmark_id for o in outcomes if o.decision is not Decision.REJECTED}
            for o in outcomes:
                if o.decision is Decision.REJECTED:
                    self._update_mixture(observations, o.index, prior, taken)
        outcomes.sort(key=lambda o: o.index)

        self._stamp_ns = observations.stamp_ns
        self._version += 1
        self._record(observations.stamp_ns)
        if new:
            log.debug(
                "%d ns: %d new landmarks (%d in the map)",
                observations.stamp_ns,
                len(new),
                len(self._ids),
            )
        return UpdateReport(observations.stamp_ns, tuple(outcomes))

    def heading(self) -> tuple[float, float]:
        """The map-frame heading estimate and its variance (what the compass gates against)."""
        return float(self._x[2]), float(self._pbuf[2, 2])

    def update_heading(self, heading: HeadingObservation) -> ObservationOutcome:
        """Correct with a direct measurement of the map-frame heading (the structural compass,
        seed 002 section 5.2.2): ``z = theta + v``, ``H = e_3``, ``S = P_thth + var``.

        The scalar update ``P -= w w^T`` with ``w = P e_3 / sqrt(S)`` uses the same in-place
        downdate as the landmark updates.  Returns the innovation, ``S`` and ``d2``.
        """
        z, var = float(heading.heading_rad), float(heading.var)
        if not (math.isfinite(z) and math.isfinite(var) and var > 0.0):
            raise EkfInputError(
                f"heading observation at {heading.stamp_ns} ns: value {z} and variance {var} "
                "must be finite with a positive variance"
            )
        self._check_time(heading.stamp_ns, "heading observation")
        n = self.dim
        p = self._pbuf[:n, :n]
        col = np.empty(n)
        col[:3] = p[2, :3]  # P is kept in its lower triangle
        col[3:] = p[3:n, 2]
        s = float(col[2]) + var
        y = wrap_angle(z - float(self._x[2]))
        root = math.sqrt(s)
        w = (col / root).reshape(n, 1)
        self._x[:n] += w[:, 0] * (y / root)
        self._x[2] = wrap_angle(float(self._x[2]))
        downdate_lower(p, w)
        self._stamp_ns = heading.stamp_ns
        self._version += 1
        self._record(heading.stamp_ns)
        return ObservationOutcome(
            -1, Decision.MATCHED, None, np.array([y]), np.array([[s]]), y * y / s
        )

    def estimate(self) -> Estimate:
        """The current belief: map-frame pose, world-frame pose covariance, landmarks and their
        2x2 covariances, and ``T_map_odom = T_map_base @ inverse(T_odom_base)``."""
        m = len(self._ids)
        pose = self.pose()
        return Estimate(
            stamp_ns=self._stamp_ns if self._stamp_ns is not None else 0,
            pose=pose,
            pose_cov=self._robot_cov(),
            landmark_ids=self.landmark_ids,
            landmarks=self._x[3 : 3 + 2 * m].reshape(m, 2).copy(),
            landmark_covs=self._landmark_blocks(),
            map_to_odom=pose @ self._odom_pose.inverse(),
        )

    def trajectory(self) -> list[TrajectoryPoint]:
        """The filter's history: one point per distinct stamp, the belief after the last predict
        or update at that stamp (the first point is the initial pose at the first step's start)."""
        return list(self._trajectory)

    # ----------------------------------------------------------------------------------------
    # internals
    # ----------------------------------------------------------------------------------------

    def _record(self, stamp_ns: int) -> None:
        point = TrajectoryPoint(stamp_ns, self.pose(), self._robot_cov())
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

    def _check_observations(self, obs: Observations) -> None:
        where = f"observations at {obs.stamp_ns} ns"
        r = np.asarray(obs.range_m, dtype=np.float64)
        b = np.asarray(obs.bearing_rad, dtype=np.float64)
        cov = np.asarray(obs.cov, dtype=np.float64)
        k = len(r)
        if r.shape != (k,) or b.shape != (k,):
            raise EkfInputError(
                f"{where}: range_m {r.shape} and bearing_rad {b.shape} must be equal 1-D arrays"
            )
        if cov.shape != (k, 2, 2):
            raise EkfInputError(f"{where}: cov must have shape ({k}, 2, 2), got {cov.shape}")
        if obs.ids is not None and np.asarray(obs.ids).shape != (k,):
            raise EkfInputError(f"{where}: ids must have shape ({k},)")
        for i in range(k):
            if not (math.isfinite(r[i]) and math.isfinite(b[i])):
                raise EkfInputError(
                    f"{where}: observation {i} is not finite (range_m={r[i]}, bearing_rad={b[i]})"
                )
            if r[i] <= 0.0:
                raise EkfInputError(f"{where}: observation {i} has range_m={r[i]} (must be > 0)")
        if not np.all(np.isfinite(cov)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(cov), axis=(1, 2)))[0])
            raise EkfInputError(f"{where}: cov[{bad}] is not finite {cov[bad].tolist()}")
        asym = np.abs(cov[:, 0, 1] - cov[:, 1, 0])
        scale = np.maximum(np.max(np.abs(cov), axis=(1, 2)), 1e-300)
        det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
        ok = (asym <= _SYMMETRY_RTOL * scale) & (cov[:, 0, 0] > 0) & (det > 0)
        if not np.all(ok):
            bad = int(np.flatnonzero(~ok)[0])
            raise EkfInputError(
                f"{where}: cov[{bad}] is not symmetric positive definite {cov[bad].tolist()}"
            )

    def _check_associations(
        self, obs: Observations, associations: Sequence[Association]
    ) -> list[Association]:
        """One association per observation, matches to mapped ids, new ids not yet mapped."""
        where = f"associations for observations at {obs.stamp_ns} ns"
        k = len(obs)
        by_index: dict[int, Association] = {}
        new_ids: set[int] = set()
        for a in associations:
            if not 0 <= a.index < k:
                raise EkfInputError(f"{where}: index {a.index} outside 0..{k - 1}")
            if a.index in by_index:
                raise EkfInputError(f"{where}: observation {a.index} associated twice")
            by_index[a.index] = a
            if a.decision is Decision.MATCHED:
                if a.landmark_id is None or a.landmark_id not in self._index_of:
                    raise EkfInputError(
                        f"{where}: observation {a.index} matched to landmark {a.landmark_id}, "
                        "which is not in the map"
                    )
            elif a.decision is Decision.NEW and a.landmark_id is not None:
                if a.landmark_id in self._index_of or a.landmark_id in new_ids:
                    raise EkfInputError(
                        f"{where}: observation {a.index} would create landmark {a.landmark_id}, "
                        "which already exists"
                    )
                new_ids.add(a.landmark_id)
        missing = sorted(set(range(k)) - set(by_index))
        if missing:
            raise EkfInputError(f"{where}: no decision for observations {missing}")
        return [by_index[i] for i in range(k)]

    def _update_one(
        self, j: int, obs: Observations, i: int
    ) -> tuple[FloatArray, FloatArray, float]:
        """Correct with observation ``i`` of landmark (state index) ``j``.

        Covariance update: ``P <- P - K S K^T`` with ``K = P H^T S^-1``, written as
        ``P <- P - W W^T``, ``W = P H^T L^-T``, ``S = L L^T`` (2x2 Cholesky).  Why this form and
        not Joseph's ``(I - K H) P (I - K H)^T + K R K^T``: the two are equal for the optimal
        gain, and restricted to the columns ``H`` touches Joseph's form is the rank-4 update
        ``P - K A^T - A K^T + K S K^T`` (``A = P H^T``) whose only advantage -- errors in ``K``
        enter to second order -- buys nothing here, where ``K`` comes from a 2x2 Cholesky solve
        with ``S >= R > 0`` (relative error ~ eps cond(S)); its four n x n terms are no more PD
        than ours in floating point.  ``P`` is stored in its lower triangle, so the downdate
        ``P -= W W^T`` is an in-place BLAS update of half the matrix on the preallocated view
        (:func:`twinslam.ekf._blas.downdate_lower`: no n x n temporary, one read and one write of
        each stored entry) and symmetry holds by construction.  It subtracts a PSD matrix bounded
        by the prior (``W W^T <= P`` since ``S >= H P H^T``), and ``R > 0`` keeps ``S`` well
        conditioned.  The tests check positive definiteness over long, noisy runs.
        """
        n = self.dim
        x = self._x
        p = self._pbuf[:n, :n]
        a = 3 + 2 * j
        px, py, th = float(x[0]), float(x[1]), float(x[2])
        dx, dy = float(x[a]) - px, float(x[a + 1]) - py
        q = max(dx * dx + dy * dy, models.MIN_SQUARED_RANGE_M2)
        r = math.sqrt(q)
        hx, hy, hq, hr = dx, dy, q, r
        if self._fej_jacobian:  # Jacobian at the first estimates (see EkfConfig.jacobians)
            hx = float(self._first[j, 0]) - float(self._lin_xy[0])
            hy = float(self._first[j, 1]) - float(self._lin_xy[1])
            hq = max(hx * hx + hy * hy, models.MIN_SQUARED_RANGE_M2)
            hr = math.sqrt(hq)
        h = np.array(
            [
                [-hx / hr, -hy / hr, 0.0, hx / hr, hy / hr],
                [hy / hq, -hx / hq, -1.0, -hy / hq, hx / hq],
            ]
        )
        # models.constrain_observability for one landmark, in closed form: 3 us a call against
        # the array function's 16 us, once per matched observation
        if self._oc:
            ex = float(self._first[j, 0]) - float(self._lin_xy[0])
            ey = float(self._first[j, 1]) - float(self._lin_xy[1])
            norm = 1.0 + 0.5 * (ex * ex + ey * ey)
            w = np.array([0.5 * ey, -0.5 * ex, 1.0, -0.5 * ey, 0.5 * ex])
            h -= np.outer([(dy * ex - dx * ey) / r, (dx * ex + dy * ey) / q - 1.0], w / norm)
        cols = [0, 1, 2, a, a + 1]
        # the five columns H touches; above the diagonal they are read from the mirrored rows
        pc = p[:, cols]
        pc[0, 1] = p[1, 0]
        pc[:2, 2] = p[2, :2]
        pc[:a, 3] = p[a, :a]
        pc[: a + 1, 4] = p[a + 1, : a + 1]
        pht = pc @ h.T  # (n, 2) = P H^T
        s = h @ pht[cols] + obs.cov[i]  # H P_cc H^T + R
        s = 0.5 * (s + s.T)
        y = np.array(
            [
                float(obs.range_m[i]) - r,
                wrap_angle(float(obs.bearing_rad[i]) - (math.atan2(dy, dx) - th)),
            ]
        )
        # 2x2 Cholesky S = L L^T in closed form (a LAPACK call costs more than the arithmetic).
        s00, s10, s11 = float(s[0, 0]), float(s[1, 0]), float(s[1, 1])
        if s00 <= 0.0:
            raise EkfError(f"innovation covariance is not positive definite: {s.tolist()}")
        l00 = math.sqrt(s00)
        l10 = s10 / l00
        rest = s11 - l10 * l10
        if rest <= 0.0:
            raise EkfError(f"innovation covariance is not positive definite: {s.tolist()}")
        l11 = math.sqrt(rest)
        inv_lt = np.array([[1.0 / l00, -l10 / (l00 * l11)], [0.0, 1.0 / l11]])  # L^-T
        w = pht @ inv_lt  # W = P H^T L^-T, so K = W L^-1 and K S K^T = W W^T
        v0 = float(y[0]) / l00
        v1 = (float(y[1]) - l10 * v0) / l11  # v = L^-1 y
        x[:n] += w @ np.array([v0, v1])  # K y = W L^-1 y
        x[2] = wrap_angle(float(x[2]))
        downdate_lower(p, w)  # P -= W W^T in place, lower triangle
        return y, s, v0 * v0 + v1 * v1

    def _update_mixture(
        self, obs: Observations, i: int, prior: LandmarkBelief, taken: set[int | None]
    ) -> bool:
        """The Gaussian-sum update of rejected observation ``i`` over its candidate landmarks
        (``EkfConfig.ambiguous = "mixture"``; the conditions are there); ``True`` if made.

        The candidates are judged on ``prior``, the belief the policy judged the frame on (its
        innovations are already computed; its landmark indices are the state's, new landmarks
        being appended).  The updates start from the current state, after the frame's matches
        and new landmarks.

        Written here: GTSAM has no filter, and the collapse is a few lines of numpy.  Each
        candidate's update is :meth:`_update_one` from that state; the weights are the
        candidates' likelihoods there, ``exp(-d2_j / 2) / sqrt(det S_j)`` of those updates'
        innovations, with ``R`` in ``S_j`` scaled by ``EkfConfig.ambiguous_*_variance_scale``;
        the collapse is ``x = sum w_j x_j``, ``P = sum w_j (P_j + (x_j - x)(x_j - x)^T)``
        (heading differences wrapped).  ``P`` is combined on the stored lower triangles.
        """
        cfg = self.config
        inn = innovations(obs, prior)
        d2 = inn.d2[i]
        ids = prior.landmark_ids
        gated = np.flatnonzero(d2 < cfg.ambiguous_gate_d2)
        cands = [int(j) for j in gated if int(ids[j]) not in taken]
        if len(cands) < 2:
            return False
        best = min(cands, key=lambda j: float(d2[j]))
        spread = prior.positions[cands] - prior.positions[best]
        if float(np.max(np.hypot(spread[:, 0], spread[:, 1]))) > cfg.ambiguous_radius_m:
            return False
        s_best = inn.s[i, best]
        r = float(obs.range_m[i])
        reach = math.sqrt(cfg.ambiguous_gate_d2 * max(float(s_best[0, 0]), r * r * s_best[1, 1]))
        if reach > cfg.ambiguous_max_extent_m:
            return False
        r_cov = obs.cov[i]
        one = scale_variances(
            r_cov, cfg.ambiguous_range_variance_scale, cfg.ambiguous_bearing_variance_scale
        )
        r_less = r_cov - one  # what the weights take out of S
        n = self.dim
        x0 = self._x[:n].copy()
        p0 = self._pbuf[:n, :n].copy()
        means = np.empty((len(cands), n))
        covs = np.empty((len(cands), n, n))
        loglik = np.empty(len(cands))
        for k, j in enumerate(cands):
            self._x[:n] = x0
            self._pbuf[:n, :n] = p0
            y, s, _ = self._update_one(j, obs, i)
            means[k] = self._x[:n]
            covs[k] = self._pbuf[:n, :n]
            s_w = s - r_less
            det = float(s_w[0, 0] * s_w[1, 1] - s_w[0, 1] * s_w[1, 0])
            loglik[k] = -0.5 * float(y @ np.linalg.solve(s_w, y)) - 0.5 * math.log(det)
        w = np.exp(loglik - loglik.max())
        w /= w.sum()
        dev = means - means[0]
        dev[:, 2] = wrap_angles(dev[:, 2])
        shift = w @ dev
        dev -= shift
        self._x[:n] = means[0] + shift
        self._x[2] = wrap_angle(float(self._x[2]))
        self._pbuf[:n, :n] = np.einsum("k,kij->ij", w, covs) + (w[:, None] * dev).T @ dev
        self._mixture_updates += 1
        self._version += 1
        return True

    def _columns(self, cols: Sequence[int]) -> FloatArray:
        """Full columns ``P[:, cols]`` (``(n, c)``) read from the stored lower triangle."""
        n = self.dim
        p = self._pbuf[:n, :n]
        c = np.asarray(cols, dtype=np.int64)
        rows = np.arange(n)[:, None]
        out: FloatArray = np.where(rows >= c[None, :], p[:, c], p[c, :].T)
        return out

    def _update_iterated(
        self, obs: Observations, matched: Sequence[Association]
    ) -> list[ObservationOutcome]:
        """The iterated EKF update with every matched observation of the batch at once.

        With ``x0, P`` the prior and ``h`` the stacked range-bearing model of the ``k`` matched
        observations (``z``, block-diagonal ``R``), iterate from ``x_0 = x0``::

            H_i = dh/dx (x_i),  S_i = H_i P H_i^T + R,  K_i = P H_i^T S_i^-1
            x_{i+1} = x0 + K_i (z - h(x_i) - H_i (x0 - x_i))        (bearings wrapped)

        until a step moves no entry more than ``iteration_tol`` or ``iterations`` linearisations
        are spent; each step is a Gauss-Newton step on the negative log-posterior
        ``|x - x0|_P^2 + |z - h(x)|_R^2``.  Then ``P <- P - K S K^T`` with the last ``H``, as
        the rank-``2k`` downdate ``P -= W W^T``, ``W = P H^T L^-T``, ``S = L L^T``.  ``H``
        touches the robot and the ``k`` landmarks' columns only, so a step costs O(n k) and the
        downdate O(n^2 k).  The reported innovation, ``S`` and ``d2`` of each observation are
        those at the prior (its 2x2 block: the NIS of the first linearisation, as in
        :meth:`_update_one`).
        """
        n = self.dim
        x = self._x
        k = len(matched)
        cols = [0, 1, 2]
        for a in matched:
            assert a.landmark_id is not None  # checked in _check_associations
            j = 3 + 2 * self._index_of[a.landmark_id]
            cols += [j, j + 1]
        pc = self._columns(cols)  # (n, c)
        p_cc = pc[cols]
        rows = [a.index for a in matched]
        z = np.column_stack([obs.range_m[rows], obs.bearing_rad[rows]])
        r_blk = np.zeros((2 * k, 2 * k))
        for t, a in enumerate(matched):
            r_blk[2 * t : 2 * t + 2, 2 * t : 2 * t + 2] = obs.cov[a.index]
        x0 = x[:n].copy()
        xc0 = x0[cols]
        xc = xc0.copy()
        first: tuple[FloatArray, FloatArray] | None = None
        w = np.zeros((n, 2 * k))
        full = x0
        for _ in range(self.config.iterations):
            lm = np.column_stack([xc[3::2], xc[4::2]])
            zh, h_r, h_m = models.observe_many(xc[:3], lm)
            h = np.zeros((2 * k, len(cols)))
            for t in range(k):
                h[2 * t : 2 * t + 2, :3] = h_r[t]
                h[2 * t : 2 * t + 2, 3 + 2 * t : 5 + 2 * t] = h_m[t]
            y = z - zh
            y[:, 1] = wrap_angles(y[:, 1])
            dxc = xc - xc0
            dxc[2] = wrap_angle(float(dxc[2]))
            nu = y.reshape(-1) + h @ dxc
            s = h @ p_cc @ h.T + r_blk
            s = 0.5 * (s + s.T)
            try:
                chol = np.linalg.cholesky(s)
            except np.linalg.LinAlgError:
                raise EkfError("joint innovation covariance is not positive definite") from None
            if first is None:
                first = (y.copy(), s.copy())
            w = np.linalg.solve(chol, (pc @ h.T).T).T  # W = P H^T L^-T
            step = w @ np.linalg.solve(chol, nu)  # K nu = W L^-1 nu
            new_c = xc0 + step[cols]
            new_c[2] = wrap_angle(float(new_c[2]))
            moved = np.abs(new_c - xc)
            moved[2] = abs(wrap_angle(float(new_c[2] - xc[2])))
            xc = new_c
            full = x0 + step
            if float(np.max(moved)) <= self.config.iteration_tol:
                break
        x[:n] = full
        x[2] = wrap_angle(float(x[2]))
        downdate_lower(self._pbuf[:n, :n], np.ascontiguousarray(w))
        assert first is not None
        y0, s0 = first
        out = []
        for t, a in enumerate(matched):
            st = s0[2 * t : 2 * t + 2, 2 * t : 2 * t + 2]
            yt = y0[t]
            d2 = float(yt @ np.linalg.solve(st, yt))
            out.append(ObservationOutcome(a.index, Decision.MATCHED, a.landmark_id, yt, st, d2))
        return out

    def _grow(self, landmarks: int) -> None:
        """Make room for ``landmarks`` landmarks, reallocating geometrically when full."""
        if landmarks <= self._cap:
            return
        cap = max(landmarks, math.ceil(self._cap * self.config.growth_factor))
        n = self.dim
        dim = 3 + 2 * cap
        x = np.zeros(dim)
        pbuf = np.zeros((dim, dim))
        first = np.zeros((cap, 2))
        x[:n] = self._x[:n]
        pbuf[:n, :n] = self._pbuf[:n, :n]
        first[: len(self._ids)] = self._first[: len(self._ids)]
        self._x, self._pbuf, self._cap, self._first = x, pbuf, cap, first
        log.debug("covariance capacity grown to %d landmarks", cap)

    def _add_landmark(self, obs: Observations, a: Association) -> ObservationOutcome:
        """Append a landmark from observation ``a.index`` (inverse measurement model).

        ``m = g(x_r, z)``; ``P_mm = G_r P_rr G_r^T + G_z R G_z^T``; ``P_m,: = G_r P_r,:``.
        With ``landmark_init = "placeholder"``: ``P_mm = v I``, no cross terms, then an update.
        """
        i = a.index
        landmark_id = a.landmark_id
        if landmark_id is None:
            while self._next_id in self._index_of:
                self._next_id += 1
            landmark_id = self._next_id
        self._next_id = max(self._next_id, landmark_id + 1)

        n = self.dim
        self._grow(len(self._ids) + 1)
        x, p = self._x, self._pbuf
        r_i = obs.cov[i]
        mean, g_r, g_z = models.inverse_observe(
            x[:3], float(obs.range_m[i]), float(obs.bearing_rad[i])
        )
        if self._fej_propagation:
            # G_r's heading column at FEJ's linearisation point, J (m - p_{k|k-1}), not at the
            # updated position p_{k|k}: a rotation of everything about the origin moves the
            # robot by J p_{k|k-1} (as the FEJ Jacobians see it) and must move the new landmark
            # by J m, which needs G_r [J p_{k|k-1}; 1] = J m.  The two points differ when a match
            # of the same frame moved the robot (matches are applied first); at p_{k|k} the new
            # landmark's cross-covariance would claim knowledge of the map's global heading that
            # the next observation of it then turns into a jump (MR.CLAM robot 1, 3 m uncertain
            # after a long stretch without landmarks: error 0.28 -> 1.04 m on one with d2 0.3).
            g_r[0, 2] = -(float(mean[1]) - float(self._lin_xy[1]))
            g_r[1, 2] = float(mean[0]) - float(self._lin_xy[0])
        x[n : n + 2] = mean
        self._first[len(self._ids)] = mean
        if self.config.landmark_init == "inverse":
            p_rr = self._robot_cov()
            p_r = np.empty((3, n))  # the robot rows P_r,: of the full matrix
            p_r[:, :3] = p_rr
            p_r[:, 3:] = p[3:n, :3].T
            p[n : n + 2, :n] = g_r @ p_r  # P_m,: = G_r P_r,:
            p_mm = g_r @ p_rr @ g_r.T + g_z @ r_i @ g_z.T
            p[n : n + 2, n : n + 2] = 0.5 * (p_mm + p_mm.T)
        else:
            p[n : n + 2, :n] = 0.0
            p[n : n + 2, n : n + 2] = self.config.placeholder_variance_m2 * np.eye(2)
        j = len(self._ids)
        self._ids.append(landmark_id)
        self._index_of[landmark_id] = j
        if self.config.landmark_init == "inverse":
            return ObservationOutcome(i, Decision.NEW, landmark_id)
        y, s, d2 = self._update_one(j, obs, i)
        return ObservationOutcome(i, Decision.NEW, landmark_id, y, s, d2)

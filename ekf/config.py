"""Options of the EKF back end (:class:`twinslam.ekf.slam.EkfSlam`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from twinslam.ekf.linearisation import JacobianChoice
from twinslam.ekf.lost import LostConfig
from twinslam.frontend.checks import require_choice, require_nonnegative, require_positive
from twinslam.frontend.consistency import ConsistencyConfig
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.odometry_calibration import OdometryCalibrationConfig

_JACOBIANS = ("current", "first_estimates", "observability_constrained")


@dataclass(frozen=True)
class EkfConfig:
    """Options of :class:`~twinslam.ekf.slam.EkfSlam`.

    - ``landmark_init``: how a new landmark enters the state.  ``"inverse"`` (default): the
      state augmentation by the inverse measurement model, with its proper covariance
      ``G_r P_rr G_r^T + G_z R G_z^T`` and cross terms ``G_r P_r,:`` (Durrant-Whyte & Bailey,
      "Simultaneous localization and mapping: part I", IEEE RAM 13(2), 2006).
      ``"placeholder"``: at the inverse-model mean with an uncorrelated
      ``placeholder_variance_m2 * I`` covariance, then the observation as an ordinary update
      (Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005, tables 10.1-10.2, with a large
      finite variance for their infinite one; it loses about 9 of the 16 digits in that
      update).  Use it only to compare with implementations of that form.
    - ``placeholder_variance_m2``: the variance used by ``"placeholder"`` [m^2].
    - ``initial_capacity``: landmarks the state buffers hold before they first grow.
    - ``growth_factor``: capacity multiplier when the buffers are full (> 1).
    - ``iterations``: ``1`` (default) is the ordinary EKF: one observation at a time, each
      linearised once.  ``N > 1`` is the iterated EKF: the matched observations of a batch
      are stacked into one update and relinearised up to ``N`` times
      (:mod:`twinslam.ekf.iterated`).  Use it when updates correct large errors (loops closed
      after long stretches without landmarks), where one linearisation at the prior misplaces
      the mean and shrinks the covariance too much.
    - ``iteration_tol``: the iterated update stops when no state entry moved more than this
      (metres or radians) in an iteration.
    - ``jacobians``: where the Jacobians are evaluated (:mod:`twinslam.ekf.linearisation`).
      ``"current"``: at the latest estimate, the textbook EKF (Thrun et al. table 10.2; the
      form the one-step parity with a Gauss-Newton step holds for).
      ``"first_estimates"``: the FEJ-EKF (Huang, Mourikis & Roumeliotis, ICRA 2008 / ISER
      2008), which keeps the three unobservable directions of planar SLAM (a translation and a
      rotation of everything) unobservable in the linearised system, so that the heading
      variance does not shrink below what the data support.  ``"observability_constrained"``:
      the OC-EKF (Huang, Mourikis & Roumeliotis, IJRR 29(5), 2010), the same guarantee with
      Jacobians as close to the current estimate as it allows; prefer it to FEJ where first
      estimates can be poor (landmarks first seen from an uncertain pose).  It is the
      default: the textbook EKF claims heading information that the data do not hold, and
      after long stretches without landmarks that overconfidence shows as a pose error many
      of its own standard deviations wide (docs/drift.md).  Both linearise once: not with
      ``iterations > 1``.
    - ``ambiguous``: what the filter does with an observation its own (unknown-association)
      policy rejected because it could not tell neighbouring landmarks apart.  ``"reject"``
      (default): nothing, as the policy said.  ``"mixture"``: the Gaussian-sum update over
      the candidate landmarks, collapsed into one Gaussian (:mod:`twinslam.ekf.mixture`); use
      it where landmarks stand in clusters closer than the pose uncertainty, so that the
      policy holds back many observations.  Never with known association (a rejected
      observation is then a misread id) and not with ``iterations > 1`` (one linearisation per
      candidate).  The update report keeps the policy's ``REJECTED``;
      :meth:`EkfSlam.diagnostics` counts the mixture updates.  Its weights take one
      measurement's spread, :meth:`Observations.one_measurement_cov`.
    - ``ambiguous_gate_d2``: a landmark is a candidate when its ``d2`` is below this.
    - ``ambiguous_radius_m``: every candidate lies within this distance of the likeliest one.
    - ``ambiguous_max_extent_m``: the gate of the likeliest candidate reaches no farther than
      this (``.inf``: no bound); set it below the distance between landmark clusters.
    - ``close_iterations``: with ``iterations = 1``, an observation whose linearisation is poor
      (the second-order term of the measurement model over the prior is more than
      ``close_ratio`` of its innovation covariance: a landmark seen from close by while the
      pose is uncertain) is corrected by the iterated update with this many linearisations
      instead of one linear step (:mod:`twinslam.ekf.close_landmarks`); ``1`` (default):
      off, every observation takes the ordinary update.  With ``jacobians = "current"`` only: the
      iterated update relinearises at the current iterate, which would give back the
      information about the unobservable directions that FEJ and OC withhold.
    - ``close_ratio``: the threshold of that rule on ``lambda_max(S^-1 C2)``.
    - ``merge_gate_d2``: after every update the filter looks for landmarks it mapped twice
      (:mod:`twinslam.ekf.merging`): two landmarks of one kind that no frame observed together
      and whose difference passes ``d2 < merge_gate_d2`` against its joint covariance
      (chi-square, 2 dof) are merged by a constraint update, and the later one leaves the
      state.  ``None``: off.  Only with an unknown-association policy (known ids never map a
      landmark twice).  The test and its pre-filter:
      :mod:`twinslam.frontend.association.duplicates`.
    - ``consistency``: the monitor of the NIS of the accepted updates over a sliding window
      against its chi-square band (:mod:`twinslam.frontend.consistency`); its inconsistency
      episodes go to ``metrics.json`` and the error plot.
    - ``lost``: what the filter does during an episode (:mod:`twinslam.ekf.lost`: inflate the
      robot's covariance, withhold new landmarks, apply a batch's matches only when jointly
      compatible).
    - ``odometry_calibration``: the odometry's scale error and turn-rate bias ``c = (k, b)``
      carried in the state beside the pose, with its prior (both standard deviations ``0``,
      the default: not carried, the odometry taken as it is;
      :mod:`twinslam.frontend.odometry_calibration` for the model,
      :mod:`twinslam.ekf.robot_block` for the filter).  Use it where the odometry's wheel
      radius or command scale and its turn-rate offset are not known for the robot at hand;
      the estimate and its standard deviations go to ``metrics.json``
      (:meth:`EkfSlam.diagnostics`).
    - ``range_scale_std``: above 0, the filter also carries the range scale ``s`` (every
      range is ``(1 + s)`` times the true one; prior ``N(0, range_scale_std^2)``, constant
      over the run; :mod:`twinslam.ekf.range_scale`), the online form of the graph's
      ``batch_range_scale_std``.  Use it where the landmark sensor's range calibration is not
      known for the robot at hand; the estimate goes to ``metrics.json`` (``range_scale``,
      ``range_scale_std``).  ``0`` (default): the ranges as they are.
    """

    landmark_init: Literal["inverse", "placeholder"] = "inverse"
    placeholder_variance_m2: float = 1e9
    initial_capacity: int = 32
    growth_factor: float = 2.0
    iterations: int = 1
    iteration_tol: float = 1e-6
    jacobians: JacobianChoice = "observability_constrained"
    ambiguous: Literal["reject", "mixture"] = "reject"
    ambiguous_gate_d2: float = 16.0
    ambiguous_radius_m: float = 0.5
    ambiguous_max_extent_m: float = math.inf
    close_iterations: int = 1
    close_ratio: float = 0.05
    merge_gate_d2: float | None = 13.8
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    lost: LostConfig = field(default_factory=LostConfig)
    odometry_calibration: OdometryCalibrationConfig = field(
        default_factory=OdometryCalibrationConfig
    )
    range_scale_std: float = 0.0

    def __post_init__(self) -> None:
        require_choice("ekf", "landmark_init", self.landmark_init, ("inverse", "placeholder"))
        require_positive(
            "ekf",
            placeholder_variance_m2=self.placeholder_variance_m2,
            iteration_tol=self.iteration_tol,
            ambiguous_gate_d2=self.ambiguous_gate_d2,
            close_ratio=self.close_ratio,
        )
        require_positive("ekf", allow_inf=True, ambiguous_max_extent_m=self.ambiguous_max_extent_m)
        require_nonnegative(
            "ekf", ambiguous_radius_m=self.ambiguous_radius_m, range_scale_std=self.range_scale_std
        )
        if self.merge_gate_d2 is not None:
            require_positive("ekf", merge_gate_d2=self.merge_gate_d2)
        for name in ("initial_capacity", "iterations", "close_iterations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ConfigError(f"ekf.{name} must be an integer >= 1, got {value!r}")
        require_positive("ekf", growth_factor=self.growth_factor)
        if self.growth_factor <= 1.0:
            raise ConfigError(f"ekf.growth_factor must be > 1, got {self.growth_factor!r}")
        require_choice("ekf", "jacobians", self.jacobians, _JACOBIANS)
        if self.jacobians != "current" and self.iterations > 1:
            raise ConfigError(
                f"ekf.jacobians = {self.jacobians!r} linearises once per update; it cannot be "
                f"combined with ekf.iterations = {self.iterations} (use 1)"
            )
        require_choice("ekf", "ambiguous", self.ambiguous, ("reject", "mixture"))
        if self.ambiguous == "mixture" and self.iterations > 1:
            raise ConfigError(
                "ekf.ambiguous = 'mixture' updates once per candidate landmark; it cannot be "
                f"combined with ekf.iterations = {self.iterations} (use 1)"
            )

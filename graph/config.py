"""The graph back end's parameters (defaults in code; YAML overrides via ``config.build``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from twinslam.frontend.checks import (
    require_choice,
    require_fraction,
    require_nonnegative,
    require_positive,
)
from twinslam.frontend.consistency import ConsistencyConfig
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.odometry_calibration import OdometryCalibrationConfig

RobustKernel = Literal["none", "huber", "cauchy"]


@dataclass(frozen=True)
class GraphConfig:
    """Parameters of the graph back end.

    - ``keyframe_distance_m`` / ``keyframe_angle_rad``: a pose is added when the robot has
      travelled / turned this much since the last one (besides one at every observation time).
    - ``relinearize_threshold`` / ``relinearize_skip``: iSAM2's relinearisation (a variable whose
      linear delta exceeds the threshold is relinearised, checked every ``skip`` updates: the
      "fluid relinearization" of Kaess et al., "iSAM2", IJRR 2012).
    - ``extra_updates`` / ``extra_updates_confidence``: iSAM2 takes one Gauss-Newton step per
      update.  Where the new factors' error after it is still beyond the
      ``extra_updates_confidence`` quantile of chi-square with their dimension (a loop closure
      after drift, whose linearisation point lies far from the solution), up to
      ``extra_updates`` more iSAM2 updates relinearise every variable
      (``ISAM2UpdateParams.force_relinearize``) while that error keeps falling by more than
      0.1 %: the extra iterations Kaess et al. (IJRR 2012) leave to the caller.  0: off.
    - ``candidate_gate_m`` / ``candidate_sigmas``: Euclidean pre-gate of the association
      belief (:mod:`twinslam.graph.belief`): a landmark is a candidate within
      ``candidate_gate_m`` plus ``candidate_sigmas`` times the pose's position and heading
      uncertainty of an observation's map-frame point; keep it above the reach of the
      association gates (10 sigmas matches a new-landmark gate of ``d2 = 100``).
    - ``robust_kernel`` / ``robust_k``: optional M-estimator on landmark factors, threshold in
      sigmas (1.345 is Huber's 95 %-efficiency value).
    - ``increment_cov_floor``: smallest eigenvalue [m^2 or rad^2] of an odometry factor's and
      of the prior's covariance (:func:`~twinslam.graph.noise.floor_covariance`).
    - ``batch_*``: Levenberg-Marquardt stopping rules of :meth:`GraphSlam.batch`.
    - ``factorization``: how iSAM2 eliminates: ``"qr"`` (Householder on the Jacobian) or
      ``"cholesky"`` (of the Hessian, which squares the condition number).  An odometry
      interval of (nearly) zero length floors a factor's covariance at ``increment_cov_floor``;
      Cholesky may then report an indeterminant system where QR does not, so QR is the
      default.
    - ``batch_range_scale_std``: above 0, the batch smoother also estimates one range scale
      ``s`` of the whole run (every range is ``(1 + s)`` times the true one; zero-mean prior of
      this standard deviation; :mod:`twinslam.graph.calibration`).  iSAM2 is unchanged.
    - ``batch_reassociation_gate_d2`` / ``batch_reassociation_margin_d2``: with the gate above
      0, the observations the association policy rejected are offered again to the batch
      smoother, each placed with the one landmark it fits within the gate by at least the
      margin over every other (:mod:`twinslam.graph.reassociation`), in up to
      ``batch_reassociation_rounds`` rounds of placing and solving again.  Only where the graph
      associates itself with a policy other than ``known`` (an id the sensor reports names its
      landmark; given associations are kept as they are).  The test takes one measurement's
      own spread (``Observations.one_measurement_cov``), the factors the observation's
      covariance.
    - ``batch_recheck_matches``: with the re-association on, the observations the policy
      matched online are judged first by the same test at the first batch solution; one that
      does not fit its own landmark best by the margin (within the gate) is taken out and
      held with the rejected ones, which the placement then offers to every landmark
      (:mod:`twinslam.graph.reassociation`, "Matches judged again").
    - ``merge_gate_d2``: after every update the graph looks for landmarks it mapped twice
      (:mod:`twinslam.graph.merging`): two landmarks of one kind that no frame observed
      together and whose difference passes ``d2 < merge_gate_d2`` against its joint marginal
      covariance (chi-square, 2 dof) are merged by an equality factor, and the later one leaves
      the map.  ``None``: off.  Only where the graph associates itself with a policy other than
      ``known``.  The test and its pre-filter: :mod:`twinslam.frontend.association.duplicates`.
    - ``odometry_calibration``: with both priors above 0, the odometry's scale error and
      turn-rate bias are one variable of the run that every odometry factor depends on
      (:mod:`twinslam.graph.odometry_calibration`; the model and its priors:
      :mod:`twinslam.frontend.odometry_calibration`), estimated and reported in the
      diagnostics.  Default off: the odometry is taken as measured.
    - ``odometry_calibration_online``: with the calibration on, ``true``: iSAM2 and the batch
      smoother estimate it; ``false``: only the batch smoother (iSAM2 takes the odometry as
      measured).  iSAM2 with the shared variable costs more per update, since every change of
      it moves the whole trajectory (:mod:`twinslam.graph.odometry_model`).
    - ``consistency``: the sliding-window chi-square monitor of the normalised residuals of the
      landmark factors at the estimate after each update (:mod:`twinslam.graph.residuals`);
      report only, into ``metrics.json``.
    """

    keyframe_distance_m: float = 0.2
    keyframe_angle_rad: float = 0.2
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 10
    extra_updates: int = 5
    extra_updates_confidence: float = 0.999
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
    merge_gate_d2: float | None = 13.8
    odometry_calibration: OdometryCalibrationConfig = field(
        default_factory=OdometryCalibrationConfig
    )
    odometry_calibration_online: bool = True
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)

    def __post_init__(self) -> None:
        require_positive(
            "GraphConfig",
            keyframe_distance_m=self.keyframe_distance_m,
            keyframe_angle_rad=self.keyframe_angle_rad,
            relinearize_threshold=self.relinearize_threshold,
            candidate_gate_m=self.candidate_gate_m,
            candidate_sigmas=self.candidate_sigmas,
            robust_k=self.robust_k,
            increment_cov_floor=self.increment_cov_floor,
        )
        for name, count in (
            ("relinearize_skip", self.relinearize_skip),
            ("batch_max_iterations", self.batch_max_iterations),
            ("batch_reassociation_rounds", self.batch_reassociation_rounds),
        ):
            if not (isinstance(count, int) and not isinstance(count, bool) and count >= 1):
                raise ConfigError(f"GraphConfig.{name} must be an integer >= 1, got {count!r}")
        if not (
            isinstance(self.extra_updates, int)
            and not isinstance(self.extra_updates, bool)
            and self.extra_updates >= 0
        ):
            raise ConfigError(
                f"GraphConfig.extra_updates must be an integer >= 0, got {self.extra_updates!r}"
            )
        require_fraction("GraphConfig", extra_updates_confidence=self.extra_updates_confidence)
        if self.extra_updates_confidence >= 1.0:
            raise ConfigError(
                "GraphConfig.extra_updates_confidence must be below 1, "
                f"got {self.extra_updates_confidence!r}"
            )
        require_nonnegative(
            "GraphConfig",
            batch_relative_error_tol=self.batch_relative_error_tol,
            batch_absolute_error_tol=self.batch_absolute_error_tol,
            batch_range_scale_std=self.batch_range_scale_std,
            batch_reassociation_gate_d2=self.batch_reassociation_gate_d2,
            batch_reassociation_margin_d2=self.batch_reassociation_margin_d2,
        )
        if not isinstance(self.odometry_calibration_online, bool):
            raise ConfigError(
                "GraphConfig.odometry_calibration_online must be true or false, "
                f"got {self.odometry_calibration_online!r}"
            )
        if not isinstance(self.batch_recheck_matches, bool):
            raise ConfigError(
                "GraphConfig.batch_recheck_matches must be true or false, "
                f"got {self.batch_recheck_matches!r}"
            )
        require_choice(
            "GraphConfig", "robust_kernel", self.robust_kernel, ("none", "huber", "cauchy")
        )
        require_choice("GraphConfig", "factorization", self.factorization, ("qr", "cholesky"))
        if self.merge_gate_d2 is not None:
            require_positive("GraphConfig", merge_gate_d2=self.merge_gate_d2)

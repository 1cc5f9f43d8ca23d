"""Accuracy and consistency of one estimator against ground truth.

Trajectory errors go through evo's metrics API (Grupp, *evo: Python package for the evaluation
of odometry and SLAM*, 2017): every planar pose becomes an SE(3) pose with ``z = 0`` and a yaw
quaternion, estimates are associated to ground-truth stamps with
:func:`evo.core.sync.matching_time_indices`, and

- APE (absolute pose error, translation part) RMSE: ``sqrt(mean ||t_est,i - t_ref,i||^2)``;
- RPE per metre / per second (Sturm et al., *A benchmark for the evaluation of RGB-D SLAM
  systems*, IROS 2012, eq. 2): ``E_i = (Q_i^-1 Q_i+d)^-1 (P_i^-1 P_i+d)`` over pairs one metre of
  ground-truth path (evo ``Unit.meters``) or one second apart; evo has no time unit for the
  pair distance, so "one second" is ``round(1 s / median spacing)`` frames of the associated pair.

No alignment by default: every estimator starts in the ground-truth frame.  On request the
estimate is aligned with Umeyama's least-squares similarity without scale (Umeyama, *Least-squares
estimation of transformation parameters between two point patterns*, PAMI 1991, eqs. 40-42):
SE(2) aligns the ``(x, y)`` points (evo's ``umeyama_alignment`` on 2-D points), SE(3) is evo's
trajectory ``align``.  Every figure and table names the alignment used.

Consistency (Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, 2001, section 5.4): the pose NEES ``e^T P^-1 e`` with ``e = [dx, dy, wrap(dtheta)]``
(3 degrees of freedom) and the NIS ``y^T S^-1 y`` of each matched observation (2 degrees of
freedom), with two-sided 95 % chi-square bands (:func:`scipy.stats.chi2`).  The map error
(estimated landmarks matched to the true map) is in :mod:`twinslam.compare.map_metrics`.
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from evo.core import geometry, metrics, sync
from evo.core.trajectory import PoseTrajectory3D
from scipy.stats import chi2

from twinslam.frontend.errors import InputError
from twinslam.frontend.se2 import Pose2, wrap_angles, yaws_to_quaternions
from twinslam.frontend.types import (
    NS_PER_S,
    FloatArray,
    IntArray,
    TrajectoryPoint,
    TruthSample,
    UpdateReport,
)

#: Confidence level of every chi-square band and ellipse in the reports.
CONFIDENCE = 0.95


class Alignment(enum.Enum):
    """How an estimate is aligned to ground truth before its errors are taken."""

    NONE = "none"
    SE2 = "se2"
    SE3 = "se3"

    @property
    def label(self) -> str:
        """Readable text for plot titles and tables."""
        return {
            Alignment.NONE: "no alignment",
            Alignment.SE2: "SE(2) Umeyama alignment",
            Alignment.SE3: "SE(3) Umeyama alignment",
        }[self]


# --------------------------------------------------------------------------------------------
# evo trajectories
# --------------------------------------------------------------------------------------------


def to_evo(stamps_ns: Sequence[int] | IntArray, poses: Sequence[Pose2]) -> PoseTrajectory3D:
    """An evo trajectory from planar poses: ``z = 0``, quaternion ``(w, 0, 0, sin/cos)``."""
    return xyt_to_evo(stamps_ns, np.array([p.as_array() for p in poses]).reshape(-1, 3))


def xyt_to_evo(stamps_ns: Sequence[int] | IntArray, xyt: FloatArray) -> PoseTrajectory3D:
    """An evo trajectory from ``(n, 3)`` rows ``[x, y, theta]``.

    Positions, quaternions and the SE(3) matrices are all given to evo, built here in one
    vectorised pass: evo would otherwise derive the matrices pose by pose (its
    ``quaternion_matrix``) when a metric asks for them, which cost more than the metric."""
    xyt = np.asarray(xyt, dtype=np.float64).reshape(-1, 3)
    n = len(xyt)
    theta = xyt[:, 2]
    xyz = np.zeros((n, 3))
    xyz[:, :2] = xyt[:, :2]
    quat = yaws_to_quaternions(theta)[:, [3, 0, 1, 2]]  # evo's order is (w, x, y, z)
    c, s = np.cos(theta), np.sin(theta)
    se3 = np.zeros((n, 4, 4))
    se3[:, 0, 0], se3[:, 0, 1], se3[:, 1, 0], se3[:, 1, 1] = c, -s, s, c
    se3[:, 2, 2] = se3[:, 3, 3] = 1.0
    se3[:, :2, 3] = xyt[:, :2]
    stamps_s = np.asarray(stamps_ns, dtype=np.float64) / NS_PER_S
    return PoseTrajectory3D(
        positions_xyz=xyz, orientations_quat_wxyz=quat, timestamps=stamps_s, poses_se3=list(se3)
    )


def truth_to_evo(truth: Sequence[TruthSample]) -> PoseTrajectory3D:
    return to_evo([s.stamp_ns for s in truth], [s.pose for s in truth])


def points_to_evo(points: Sequence[TrajectoryPoint]) -> PoseTrajectory3D:
    return to_evo([p.stamp_ns for p in points], [p.pose for p in points])


def yaw_of(traj: PoseTrajectory3D) -> FloatArray:
    """Heading about +z of every pose of an evo trajectory [rad]."""
    q = traj.orientations_quat_wxyz
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out: FloatArray = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


def alignment_transform(
    ref_xy: FloatArray, est_xy: FloatArray, alignment: Alignment
) -> tuple[FloatArray, FloatArray]:
    """Rotation ``R`` (2x2) and translation ``t`` mapping ``est_xy`` onto ``ref_xy`` ``(n, 2)``
    in the least-squares sense (Umeyama without scale; identity for ``NONE``).

    SE(3) is Umeyama on the 3-D points with ``z = 0`` (evo's trajectory alignment does the
    same); for planar data its rotation is about ``z``, so its upper 2x2 block is used.
    """
    if alignment is Alignment.NONE or len(est_xy) < 2:
        return np.eye(2), np.zeros(2)
    dim = 2 if alignment is Alignment.SE2 else 3
    x = np.zeros((dim, len(est_xy)))
    y = np.zeros((dim, len(ref_xy)))
    x[:2], y[:2] = est_xy.T, ref_xy.T
    try:
        r, t, _ = geometry.umeyama_alignment(x, y, with_scale=False)
    except geometry.GeometryException as exc:
        raise InputError(
            f"{alignment.label} is not possible for this trajectory ({exc}); "
            "use another alignment"
        ) from exc
    return np.asarray(r[:2, :2], dtype=np.float64), np.asarray(t[:2], dtype=np.float64)


# --------------------------------------------------------------------------------------------
# trajectory errors
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrajectoryErrors:
    """Errors of one estimated trajectory at the ground-truth stamps it could be associated to.

    Arrays are per associated pose: ``stamps_s``, signed ``error_xyt`` ``(n, 3)`` (estimate minus
    truth, map frame, heading wrapped), ``sigma_xyt`` ``(n, 3)`` the estimate's own standard
    deviations, ``distance_m`` the ground-truth path length travelled up to that stamp and
    ``nees`` (NaN where the covariance is singular).
    """

    alignment: Alignment
    stamps_s: FloatArray
    error_xyt: FloatArray
    sigma_xyt: FloatArray
    distance_m: FloatArray
    nees: FloatArray
    ate_rmse_m: float | None
    rpe_m_per_m: float | None
    rpe_m_per_s: float | None
    final_position_error_m: float | None
    final_heading_error_rad: float | None
    path_length_m: float

    @property
    def position_error_m(self) -> FloatArray:
        out: FloatArray = np.hypot(self.error_xyt[:, 0], self.error_xyt[:, 1])
        return out

    @property
    def drift_fraction(self) -> float | None:
        """Final position error over the distance travelled (dimensionless)."""
        if self.final_position_error_m is None or self.path_length_m <= 0:
            return None
        return self.final_position_error_m / self.path_length_m


def ape_translation_rmse(ref: PoseTrajectory3D, est: PoseTrajectory3D) -> float:
    """evo APE, translation part, RMSE [m] of two associated trajectories."""
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


def _rpe_mean(ref: PoseTrajectory3D, est: PoseTrajectory3D, delta: float, unit: object) -> float:
    rpe = metrics.RPE(
        metrics.PoseRelation.translation_part,
        delta=delta,
        delta_unit=unit,
        all_pairs=False,
        pairs_from_reference=True,
    )
    rpe.process_data((ref, est))
    return float(rpe.get_statistic(metrics.StatisticsType.mean))


def rpe_per_metre(ref: PoseTrajectory3D, est: PoseTrajectory3D) -> float | None:
    """Mean translation RPE [m] over pose pairs one metre of ground-truth path apart."""
    if ref.num_poses < 2 or ref.path_length < 1.0:
        return None
    try:
        return _rpe_mean(ref, est, 1.0, metrics.Unit.meters)
    except Exception:  # evo raises its own FilterException when no pair is one metre apart
        return None


def rpe_per_second(ref: PoseTrajectory3D, est: PoseTrajectory3D) -> float | None:
    """Mean translation RPE [m] over pose pairs about one second apart (see module doc)."""
    if ref.num_poses < 2:
        return None
    spacing = float(np.median(np.diff(ref.timestamps)))
    if spacing <= 0 or ref.timestamps[-1] - ref.timestamps[0] < 1.0:
        return None
    frames = max(1, round(1.0 / spacing))
    if frames >= ref.num_poses:
        return None
    return _rpe_mean(ref, est, float(frames), metrics.Unit.frames)


def _nees(error: FloatArray, cov: FloatArray) -> float:
    try:
        return float(error @ np.linalg.solve(cov, error))
    except np.linalg.LinAlgError:
        return math.nan


def batch_nees(errors: FloatArray, covs: FloatArray) -> FloatArray:
    """``e_i^T P_i^-1 e_i`` for stacked ``(n, d)`` errors and ``(n, d, d)`` covariances
    (NaN where a covariance is singular)."""
    try:
        sol = np.linalg.solve(covs, errors[..., None])[..., 0]
        out: FloatArray = np.einsum("ij,ij->i", errors, sol)
        return out
    except np.linalg.LinAlgError:
        return np.array([_nees(e, c) for e, c in zip(errors, covs, strict=True)])


def trajectory_errors(
    truth: Sequence[TruthSample],
    points: Sequence[TrajectoryPoint],
    *,
    alignment: Alignment = Alignment.NONE,
    max_time_diff_s: float = 0.01,
) -> TrajectoryErrors | None:
    """Every trajectory metric of ``points`` against ``truth``; ``None`` without ground truth
    or when no estimate stamp is within ``max_time_diff_s`` of a ground-truth stamp."""
    if not truth or not points:
        return None
    t_ref = np.array([s.stamp_ns for s in truth], dtype=np.float64) / NS_PER_S
    t_est = np.array([p.stamp_ns for p in points], dtype=np.float64) / NS_PER_S
    i_ref, i_est = sync.matching_time_indices(t_ref, t_est, max_diff=max_time_diff_s)
    if not i_ref:
        return None
    ref_all = np.array([s.pose.as_array() for s in truth])
    ref = ref_all[np.asarray(i_ref)]
    est = np.array([points[i].pose.as_array() for i in i_est])
    rot, trans = alignment_transform(ref[:, :2], est[:, :2], alignment)
    est[:, :2] = est[:, :2] @ rot.T + trans
    est[:, 2] = wrap_angles(est[:, 2] + math.atan2(rot[1, 0], rot[0, 0]))
    stamps_ns = [truth[i].stamp_ns for i in i_ref]
    ref_evo = xyt_to_evo(stamps_ns, ref)
    est_evo = xyt_to_evo(stamps_ns, est)

    # distance travelled along the full ground truth up to each associated stamp
    steps = np.linalg.norm(np.diff(ref_all[:, :2], axis=0), axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(steps)])
    distance = cumulative[np.asarray(i_ref)]

    err = est - ref
    err[:, 2] = wrap_angles(err[:, 2])
    covs = np.array([points[i].cov for i in i_est])
    sigma = np.sqrt(np.clip(np.diagonal(covs, axis1=1, axis2=2), 0.0, None))
    # under alignment the covariance is not that of the aligned estimate: NEES undefined
    aligned = alignment is not Alignment.NONE
    nees = np.full(len(err), math.nan) if aligned else batch_nees(err, covs)

    final = err[-1]
    return TrajectoryErrors(
        alignment=alignment,
        stamps_s=t_ref[np.asarray(i_ref)],
        error_xyt=err,
        sigma_xyt=sigma,
        distance_m=distance,
        nees=nees,
        ate_rmse_m=ape_translation_rmse(ref_evo, est_evo),
        rpe_m_per_m=rpe_per_metre(ref_evo, est_evo),
        rpe_m_per_s=rpe_per_second(ref_evo, est_evo),
        final_position_error_m=float(math.hypot(final[0], final[1])),
        final_heading_error_rad=float(final[2]),
        path_length_m=float(cumulative[i_ref[-1]]),
    )


# --------------------------------------------------------------------------------------------
# consistency
# --------------------------------------------------------------------------------------------


def chi2_band(dof: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Two-sided chi-square interval holding ``confidence`` of a ``dof``-dimensional NEES/NIS."""
    tail = (1.0 - confidence) / 2.0
    return float(chi2.ppf(tail, dof)), float(chi2.ppf(1.0 - tail, dof))


def mean_chi2_band(dof: int, count: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Band of the *mean* of ``count`` independent chi-square(dof) values: chi2(dof*count)/count."""
    lo, hi = chi2_band(dof * count, confidence)
    return lo / count, hi / count


@dataclass(frozen=True)
class NisSeries:
    """Per matched observation: stamp [s], NIS ``y^T S^-1 y`` (2 degrees of freedom)."""

    stamps_s: FloatArray
    nis: FloatArray


def nis_series(reports: Sequence[UpdateReport]) -> NisSeries:
    """NIS of every matched observation, from the innovation and its covariance kept on each
    outcome (the stored ``mahalanobis_sq`` where the innovation itself is absent)."""
    stamps: list[float] = []
    values: list[float] = []
    for report in reports:
        for o in report.matched():
            if o.innovation is not None and o.innovation_cov is not None:
                y = np.asarray(o.innovation, dtype=np.float64)
                value = _nees(y, np.asarray(o.innovation_cov, dtype=np.float64))
            elif o.mahalanobis_sq is not None:
                value = float(o.mahalanobis_sq)
            else:
                continue
            if math.isfinite(value):
                stamps.append(report.stamp_ns / NS_PER_S)
                values.append(value)
    return NisSeries(np.array(stamps), np.array(values))


@dataclass(frozen=True)
class Consistency:
    """NEES of the pose and NIS of the updates against their 95 % chi-square bands."""

    nees_mean: float | None
    nees_median: float | None
    nees_inside: float | None
    nees_band: tuple[float, float]
    nees_count: int
    nis_mean: float | None
    nis_inside: float | None
    nis_band: tuple[float, float]
    nis_count: int


def _inside(values: FloatArray, band: tuple[float, float]) -> float | None:
    if len(values) == 0:
        return None
    return float(np.mean((values >= band[0]) & (values <= band[1])))


def consistency(nees: FloatArray | None, nis: NisSeries) -> Consistency:
    """Means and the fraction of values inside the two-sided 95 % bands."""
    nees_band, nis_band = chi2_band(3), chi2_band(2)
    finite = np.asarray([] if nees is None else nees[np.isfinite(nees)], dtype=np.float64)
    return Consistency(
        nees_mean=float(np.mean(finite)) if len(finite) else None,
        nees_median=float(np.median(finite)) if len(finite) else None,
        nees_inside=_inside(finite, nees_band),
        nees_band=nees_band,
        nees_count=len(finite),
        nis_mean=float(np.mean(nis.nis)) if len(nis.nis) else None,
        nis_inside=_inside(nis.nis, nis_band),
        nis_band=nis_band,
        nis_count=len(nis.nis),
    )


# --------------------------------------------------------------------------------------------
# data association against the true identities
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AssociationScores:
    """How often an estimator's association chose the right landmark.

    Each estimated landmark is owned by the true landmark most of its observations came from
    (its majority); an assignment is right when the observation's true landmark owns the
    landmark it went to.  So a landmark that collects the observations of two true ones counts
    the minority as wrong, and a true landmark split into two estimated ones is not penalised
    here (the landmark count and map errors show that).  ``owners[l]`` is the owner of
    estimated landmark ``l``; ``split`` the number of true landmarks owning more than one.
    Written by hand: no library of the field scores landmark association this way.
    """

    scored: int
    right: int
    owners: Mapping[int, int]
    split: int

    @property
    def right_fraction(self) -> float | None:
        return self.right / self.scored if self.scored else None


def association_scores(pairs: Sequence[tuple[int, int]]) -> AssociationScores | None:
    """Score ``(true id, landmark id)`` assignments (``None`` when there are none)."""
    if not pairs:
        return None
    votes: dict[int, Counter[int]] = {}
    for true_id, landmark_id in pairs:
        votes.setdefault(landmark_id, Counter())[true_id] += 1
    # the majority owner; ties go to the smaller true id so that the score is reproducible
    owners = {lid: min(v.items(), key=lambda kv: (-kv[1], kv[0]))[0] for lid, v in votes.items()}
    right = sum(1 for true_id, landmark_id in pairs if owners[landmark_id] == true_id)
    owned = Counter(owners.values())
    return AssociationScores(
        scored=len(pairs),
        right=right,
        owners=owners,
        split=sum(1 for n in owned.values() if n > 1),
    )

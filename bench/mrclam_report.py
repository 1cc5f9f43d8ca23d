"""The MR.CLAM Dataset 6 report: what the data looks like, and how the estimators do on it.

Leung, Halpern, Barfoot, Liu: "The UTIAS Multi-Robot Cooperative Localization and Mapping
Dataset", IJRR 30(8), 2011.

Usage::

    python bench/mrclam_report.py [--data DIR [DIR ...]] [--robots 1 2 3 4 5] [--fit-robot 3]
                                  [--params FILE] [--no-fit] [--no-backends]
                                  [--runs ekf:known graph:jcbb ...]

Sections printed, for each dataset folder given (``--data``, default Dataset 6), then a summary
over the folders (``backends`` and the README tables per dataset and over all of them).  The
``fit`` and ``data`` sections need robot ground truth and are left out for a dataset without it
(Datasets 1, 2 and 4); its back-end figures are then the map after the rigid fit, the
association against the barcodes and the runtime over the recording's span, no ATE or NEES.

1. ``fit``: the dataset parameters re-derived from ONE robot (``--fit-robot``, default 3: the
   robot with the most landmark measurements), printed next to the values the MR.CLAM source
   recommends (``frontend/sources/mrclam.yaml``), so the file can be checked against the method
   it documents.
2. ``data``: per robot, sample counts, spans, odometry gaps, dead-reckoning ATE RMSE against
   Vicon (velocity odometry from the first Vicon pose; evaluation below), and
   the residuals of the landmark measurements against ground truth (raw and after the camera
   model's range correction): median, MAD-based standard deviation, outlier fractions.
3. ``backends``: per robot, one pass of the comparison layer per association -- exactly what
   ``twinslam run --mrclam DIR --robot N --association A`` runs (``compare.runner``, with the
   configuration the source recommends: its models, gates and back-end options, the
   observability-constrained EKF and the iSAM2 graph on the same front-end output) -- with
   known association (barcodes, gated against misreads) and unknown association
   (``mahalanobis`` and ``jcbb`` wrapped in the careful rules of ``TentativePolicy``; the
   barcodes only score the assignments).  Figures: ATE
   RMSE (no alignment; the graph after its final batch LM), landmark count, landmark RMSE after
   a rigid 2-D fit (Umeyama, no scale; each true landmark paired with the estimated landmark
   most of its observations went to), EKF median pose NEES, the share of assignments to the
   landmark whose majority owner is the observation's true landmark
   (``compare.metrics.association_scores``), and runtime as a multiple of real time over the
   truth span (the pass's front end -- odometry, observations -- plus that back end's
   predict/associate/update calls; the batch LM and metrics excluded).  Updates a back end
   refuses with a TwinslamError (state unchanged) are skipped and counted ("failed").
   ``--params FILE`` (a run configuration, node ``twinslam``, laid over the recommended one)
   applies to every section.
4. ``README tables``: the per-robot table and the summary in Markdown, ready to paste.

Runtime: 7-10 minutes for all five robots, six passes each (one back end and one association
per pass, each in a fresh process, as one ``twinslam run`` is), on two cores.

Evaluation: the CLI's, from :mod:`twinslam.compare.metrics` with the default ``metrics``
options of the run configuration (:func:`~twinslam.compare.metrics.trajectory_errors`: every
Vicon stamp paired with the nearest estimated pose within ``metrics.max_time_diff_s``, no
interpolation; the median NEES of :func:`~twinslam.compare.metrics.consistency`), so that ATE
and NEES are the figures ``metrics.json`` of the same ``twinslam run`` holds.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import multiprocessing
import sys
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares, minimize

from twinslam.compare.config import MetricsConfig, RunConfig, config_from_mapping
from twinslam.compare.metrics import (
    Alignment,
    TrajectoryErrors,
    alignment_transform,
    association_scores,
    consistency,
    nis_series,
    trajectory_errors,
)
from twinslam.compare.runner import RunResult, load_recording, run_config
from twinslam.frontend.conditioning import ConditioningConfig, correct_ranges, prepare
from twinslam.frontend.config import load_parameters, merge
from twinslam.frontend.noise import RangeBearingNoise, VelocityNoise
from twinslam.frontend.odometry import VelocityOdometry
from twinslam.frontend.se2 import wrap_angles
from twinslam.frontend.sources.mrclam import (
    mrclam_robots,
    read_mrclam,
)
from twinslam.frontend.types import (
    Decision,
    FloatArray,
    IntArray,
    LandmarkSample,
    Recording,
    TrajectoryPoint,
    TruthSample,
    VelocitySample,
)

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mrclam"
DEFAULT_DATA = DEFAULT_DATA / "MRCLAM_Dataset6"
TRUTH_GAP_NS = 500_000_000
#: How the data section measures dead reckoning: the run configuration's default judge.
METRICS = MetricsConfig()

log = logging.getLogger("mrclam_report")


# --------------------------------------------------------------------------------------------
# ground truth
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Truth:
    """Vicon poses as arrays: ``stamps_ns (n,)``, ``xyt (n, 3)`` with the heading unwrapped."""

    stamps_ns: IntArray
    xyt: FloatArray

    @staticmethod
    def of(recording: Recording) -> Truth:
        truth = recording.of_type(TruthSample)
        stamps = np.array([s.stamp_ns for s in truth], dtype=np.int64)
        xyt = np.array([[s.pose.x, s.pose.y, s.pose.theta] for s in truth])
        xyt[:, 2] = np.unwrap(xyt[:, 2])
        return Truth(stamps, xyt)

    def at(self, stamps_ns: IntArray) -> FloatArray:
        return interpolate(self.stamps_ns, self.xyt, stamps_ns)

    def __len__(self) -> int:
        return len(self.stamps_ns)


def interpolate(stamps_ns: IntArray, xyt: FloatArray, at_ns: IntArray) -> FloatArray:
    """Linear interpolation of ``(x, y, unwrapped theta)`` at ``at_ns`` (clamped at the ends)."""
    t = (stamps_ns - stamps_ns[0]).astype(np.float64)
    q = (at_ns - stamps_ns[0]).astype(np.float64)
    theta = np.unwrap(xyt[:, 2])
    return np.column_stack(
        [np.interp(q, t, xyt[:, 0]), np.interp(q, t, xyt[:, 1]), np.interp(q, t, theta)]
    )


# --------------------------------------------------------------------------------------------
# dead reckoning and measurement residuals
# --------------------------------------------------------------------------------------------


def dead_reckoning(recording: Recording, noise: VelocityNoise) -> list[TrajectoryPoint]:
    """Velocity odometry from the first Vicon pose, one point per step (its covariance is not
    accumulated here: NaN, so that no NEES is taken of it)."""
    odom = VelocityOdometry(noise, recording.initial_pose)
    unknown = np.full((3, 3), math.nan)
    points = [TrajectoryPoint(recording.start_ns, recording.initial_pose, unknown)]
    for sample in recording.of_type(VelocitySample):
        step = odom.step(sample)
        if step is not None:
            points.append(TrajectoryPoint(step.stamp_ns, step.odom_pose, unknown))
    return points


def errors_of(
    truth: Sequence[TruthSample], points: Sequence[TrajectoryPoint], metrics: MetricsConfig
) -> TrajectoryErrors | None:
    """The trajectory errors ``twinslam run`` reports for ``points`` under ``metrics``."""
    return trajectory_errors(
        truth,
        points,
        alignment=Alignment(metrics.alignment),
        max_time_diff_s=metrics.max_time_diff_s,
    )


def ate_of(errors: TrajectoryErrors | None) -> float:
    """ATE RMSE [m] (NaN when no pose could be associated with ground truth)."""
    return math.nan if errors is None or errors.ate_rmse_m is None else errors.ate_rmse_m


@dataclass(frozen=True)
class Residuals:
    """Every landmark measurement inside the truth span against the Vicon pose at its stamp."""

    stamps_ns: IntArray
    ids: IntArray
    range_m: FloatArray  # measured
    bearing_rad: FloatArray  # measured
    true_range_m: FloatArray
    true_bearing_rad: FloatArray

    @property
    def range_error_m(self) -> FloatArray:
        out: FloatArray = self.range_m - self.true_range_m
        return out

    @property
    def bearing_error_rad(self) -> FloatArray:
        return wrap_angles(self.bearing_rad - self.true_bearing_rad)


def residuals(recording: Recording, truth: Truth) -> Residuals:
    assert recording.true_landmarks is not None
    lm = recording.true_landmarks
    where = {int(i): k for k, i in enumerate(lm.ids)}
    lo, hi = recording.metadata["truth_span_ns"]
    stamps, ids, rng, brg = [], [], [], []
    for s in recording.of_type(LandmarkSample):
        if not lo <= s.stamp_ns <= hi or s.ids is None:
            continue
        stamps.extend([s.stamp_ns] * len(s.ids))
        ids.extend(s.ids.tolist())
        rng.extend(s.range_m.tolist())
        brg.extend(s.bearing_rad.tolist())
    st = np.array(stamps, dtype=np.int64)
    pose = truth.at(st)
    pts = lm.positions[[where[i] for i in ids]]
    d = pts - pose[:, :2]
    return Residuals(
        st,
        np.array(ids, dtype=np.int64),
        np.array(rng),
        np.array(brg),
        np.hypot(d[:, 0], d[:, 1]),
        wrap_angles(np.arctan2(d[:, 1], d[:, 0]) - pose[:, 2]),
    )


def mad_std(x: FloatArray) -> float:
    """Robust standard deviation: 1.4826 x median absolute deviation from the median."""
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if len(x) else math.nan


# --------------------------------------------------------------------------------------------
# the fit of the dataset parameters (on one robot)
# --------------------------------------------------------------------------------------------

#: Measurements whose bearing is this far off are misread barcodes, not range-model samples.
MISREAD_BEARING_RAD = 0.1


def fit_camera(res: Residuals) -> ConditioningConfig:
    """Range bias ``r_meas - r_true = r_meas (k0 + k2 b^2)``, robust (soft-L1) least squares."""
    ok = np.abs(res.bearing_error_rad) < MISREAD_BEARING_RAD
    r, b, e = res.range_m[ok], res.bearing_rad[ok], res.range_error_m[ok]

    def f(k: FloatArray) -> FloatArray:
        out: FloatArray = r * (k[0] + k[1] * b * b) - e
        return out

    sol = least_squares(f, np.zeros(2), loss="soft_l1", f_scale=0.05)
    return ConditioningConfig(
        range_scale_bias=float(sol.x[0]),
        range_scale_bias_per_rad2=float(sol.x[1]),
        max_abs_bearing_rad=1.0,
    )


def _lag1_correlation(z: FloatArray, ids: IntArray, stamps_ns: IntArray) -> float:
    """Correlation of consecutive normalised residuals of the same landmark (< 1 s apart)."""
    a, b = [], []
    for lid in np.unique(ids):
        k = np.flatnonzero(ids == lid)
        close = np.diff(stamps_ns[k]) < 1_000_000_000
        a.append(z[k[:-1]][close])
        b.append(z[k[1:]][close])
    return float(np.corrcoef(np.concatenate(a), np.concatenate(b))[0, 1])


def fit_measurement_noise(
    res: Residuals, camera: ConditioningConfig
) -> tuple[RangeBearingNoise, tuple[float, float]]:
    """Range-bearing noise from the corrected residuals, inflated for their correlation in time,
    and the (range, bearing) variance fractions ``(1 - rho) / (1 + rho)`` that undo the
    inflation (one measurement's own spread, what the association tests that ask which
    landmark a measurement came from take: ``noise.landmark.single_*_variance_fraction``).

    1. Shape: ``sigma_r = c0 + c1 r`` through the MAD spreads of 1 m range bins (weighted
       least squares); bearing: the MAD spread.
    2. Scale: the RMS of the residuals normalised by that shape (gross errors, |z| > 10, left
       to the gates), so that the Gaussian carries the tails' variance and not only the core's.
    3. Correlation: the camera sees a landmark ~4 times a second from nearly the same place and
       makes nearly the same error each time (lag-1 correlation ``rho`` of consecutive normalised
       residuals of one landmark, < 1 s apart).  A filter that takes them as independent counts
       that information several times; the variance is multiplied by the AR(1) factor
       ``(1 + rho) / (1 - rho)``, the variance of a mean of correlated samples over the mean of
       independent ones (Bar-Shalom, Li & Kirubarajan 2001, section 8.2 on coloured noise).
    """
    ok = np.abs(res.bearing_error_rad) < MISREAD_BEARING_RAD
    r = correct_ranges(res.range_m[ok], res.bearing_rad[ok], camera)
    e = r - res.true_range_m[ok]
    eb = res.bearing_error_rad[ok]
    centres, spreads, weights = [], [], []
    for lo in np.arange(0.0, 9.0, 1.0):
        sel = (r >= lo) & (r < lo + 1.0)
        if sel.sum() >= 30:
            centres.append(float(np.mean(r[sel])))
            spreads.append(mad_std(e[sel]))
            weights.append(math.sqrt(sel.sum()))
    a = np.column_stack([np.ones(len(centres)), centres]) * np.array(weights)[:, None]
    (c0, c1), *_ = np.linalg.lstsq(a, np.array(spreads) * np.array(weights), rcond=None)
    c0, c1 = max(float(c0), 0.0), max(float(c1), 0.0)
    sb = mad_std(eb)
    factors, fractions = [], []
    for z in (e / (c0 + c1 * r), eb / sb):
        core = np.abs(z) <= 10.0
        rms = float(np.sqrt(np.mean(z[core] ** 2)))
        rho = _lag1_correlation(z / rms, res.ids[ok], res.stamps_ns[ok])
        factors.append(rms * math.sqrt((1 + rho) / (1 - rho)))
        fractions.append((1 - rho) / (1 + rho))
        log.info("residual scale %.2f, lag-1 correlation %.2f", rms, rho)
    noise = RangeBearingNoise(
        range_std_m=c0 * factors[0],
        bearing_std_rad=sb * factors[1],
        range_std_per_m=c1 * factors[0],
    )
    return noise, (fractions[0], fractions[1])


def fit_frame_noise(res: Residuals, camera: ConditioningConfig) -> tuple[float, float]:
    """Per-frame noise ``(range_std_per_m, bearing_std_rad)`` for telling two landmarks of one
    camera frame apart (``careful.frame_*``).

    For every pair ``i, k`` of measurements of one frame (misreads left out): the bearing
    residual difference ``e_b,i - e_b,k`` has RMS ``sqrt(2) sigma_b`` and the corrected range
    residual difference has RMS ``sigma_r sqrt(r_i^2 + r_k^2)`` under ``sigma = c r``; what the
    two share (the pose's and the camera timing's error) cancels.  RMS over the pairs whose
    bearing difference is under 0.1 rad.
    """
    ok = np.flatnonzero(np.abs(res.bearing_error_rad) < MISREAD_BEARING_RAD)
    eb = res.bearing_error_rad
    er = correct_ranges(res.range_m, res.bearing_rad, camera) - res.true_range_m
    db, dr = [], []
    for t in np.unique(res.stamps_ns[ok]):
        k = ok[res.stamps_ns[ok] == t]
        for a in range(len(k)):
            for b in range(a + 1, len(k)):
                i, j = int(k[a]), int(k[b])
                db.append(eb[i] - eb[j])
                dr.append((er[i] - er[j]) / math.hypot(res.range_m[i], res.range_m[j]))
    bd, rd = np.array(db), np.array(dr)
    core = np.abs(bd) < MISREAD_BEARING_RAD
    return float(np.sqrt(np.mean(rd[core] ** 2))), float(np.sqrt(np.mean(bd[core] ** 2) / 2))


def fit_latency(recording: Recording, truth: Truth) -> float:
    """The delay [s] between the logged commands and the Vicon motion, on a 10 ms grid.

    For each candidate the commanded rotation over 0.5 s windows (every 20 ms) is compared with
    the Vicon heading change over the same windows shifted by the candidate; the latency is the
    candidate of least RMS difference.
    """
    vel = recording.of_type(VelocitySample)
    t = np.array([s.stamp_ns for s in vel], dtype=np.int64)
    w = np.array([s.w_rad_s for s in vel])
    a_cum = np.concatenate([[0.0], np.cumsum(w[:-1] * np.diff(t) / 1e9)])

    def commanded(at: IntArray) -> FloatArray:
        j = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 1)
        out: FloatArray = a_cum[j] + w[j] * (at - t[j]) / 1e9
        return out

    lo = max(int(t[0]), int(truth.stamps_ns[0])) + 1_000_000_000
    hi = min(int(t[-1]), int(truth.stamps_ns[-1])) - 2_000_000_000
    starts = np.arange(lo, hi, 20_000_000, dtype=np.int64)
    half = 500_000_000
    cmd = commanded(starts + half) - commanded(starts)
    best = (math.inf, 0.0)
    for lag_ms in range(0, 501, 10):
        lag = lag_ms * 1_000_000
        true = truth.at(starts + lag + half)[:, 2] - truth.at(starts + lag)[:, 2]
        rms = float(np.sqrt(np.mean((true - cmd) ** 2)))
        best = min(best, (rms, lag_ms / 1000))
    return best[1]


def fit_velocity_noise(recording: Recording, truth: Truth, window_s: float) -> VelocityNoise:
    """Maximum-likelihood alphas of :class:`VelocityNoise` under the odometry's own model.

    Over windows of ``window_s`` the commanded forward distance and rotation are compared with
    the Vicon body-frame displacement; the model predicts the error variance of each window as
    ``sum_i dt_i^2 sigma_i^2`` over its odometry intervals (what :class:`VelocityOdometry`
    accumulates), and the alphas minimise the Gaussian negative log-likelihood of the errors.
    The lateral skid is the RMS sideways displacement per window, per sqrt of the intervals'
    ``sum dt^2``.
    """
    vel = recording.of_type(VelocitySample)
    t = np.array([s.stamp_ns for s in vel], dtype=np.int64)
    v = np.array([s.v_m_s for s in vel])[:-1]
    w = np.array([s.w_rad_s for s in vel])[:-1]
    dt = np.diff(t).astype(np.float64) / 1e9
    # commanded heading (relative to the first sample) at each interval's midpoint, and the
    # commanded displacement accumulated in that frame
    a_cum = np.concatenate([[0.0], np.cumsum(w * dt)])
    mid = a_cum[:-1] + 0.5 * w * dt
    x_cum = np.concatenate([[0.0], np.cumsum(v * dt * np.cos(mid))])
    y_cum = np.concatenate([[0.0], np.cumsum(v * dt * np.sin(mid))])
    feats = np.column_stack([np.abs(v), np.abs(w), np.ones(len(dt))])
    moments = np.einsum("i,ij,ik->ijk", dt * dt, feats, feats)
    m_cum = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(moments, axis=0)])
    dt2_cum = np.concatenate([[0.0], np.cumsum(dt * dt)])

    lo = max(int(t[0]), int(truth.stamps_ns[0]))
    hi = min(int(t[-1]), int(truth.stamps_ns[-1]))
    edges = np.arange(lo, hi, int(window_s * 1e9), dtype=np.int64)
    idx = np.unique(np.searchsorted(t, edges, side="left"))  # windows on odometry stamps
    stamps = t[idx]
    pose = truth.at(stamps)
    after = np.clip(np.searchsorted(truth.stamps_ns, stamps), 1, len(truth) - 1)
    gap = (truth.stamps_ns[after] - truth.stamps_ns[after - 1]) > TRUTH_GAP_NS
    ok = ~gap[1:] & ~gap[:-1]

    def body(dx: FloatArray, dy: FloatArray, heading: FloatArray) -> FloatArray:
        c, s = np.cos(heading), np.sin(heading)
        return np.column_stack([c * dx + s * dy, -s * dx + c * dy])

    true_b = body(np.diff(pose[:, 0]), np.diff(pose[:, 1]), pose[:-1, 2])
    cmd_b = body(np.diff(x_cum[idx]), np.diff(y_cum[idx]), a_cum[idx][:-1])
    e_s = (true_b[:, 0] - cmd_b[:, 0])[ok]
    e_y = (true_b[:, 1] - cmd_b[:, 1])[ok]
    e_a = wrap_angles(np.diff(pose[:, 2]) - np.diff(a_cum[idx]))[ok]
    q = (m_cum[idx[1:]] - m_cum[idx[:-1]])[ok]
    dt2 = (dt2_cum[idx[1:]] - dt2_cum[idx[:-1]])[ok]

    def nll(log_alpha: FloatArray, e: FloatArray) -> float:
        alpha = np.exp(log_alpha)
        var = np.einsum("j,njk,k->n", alpha, q, alpha) + 1e-15
        return float(np.sum(np.log(var) + e * e / var))

    fitted = []
    for e in (e_s, e_a):
        sol = minimize(
            nll, np.log([0.1, 0.1, 0.01]), args=(e,), method="Nelder-Mead",
            options={"maxiter": 6000, "xatol": 1e-7, "fatol": 1e-7},
        )
        fitted.append(np.exp(sol.x))
    lateral = float(np.sqrt(np.mean(e_y**2 / dt2)))
    return VelocityNoise(
        a1=float(fitted[0][0]),
        a2=float(fitted[0][1]),
        v_floor_m_s=float(fitted[0][2]),
        a3=float(fitted[1][0]),
        a4=float(fitted[1][1]),
        w_floor_rad_s=float(fitted[1][2]),
        lateral_std_m_s=lateral,
    )


# --------------------------------------------------------------------------------------------
# the back ends
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BackendResult:
    """One back end on one robot: the figures of the issue's table."""

    backend: str
    association: str
    ate_m: float
    landmarks: int
    landmark_rmse_m: float
    median_nees: float
    mean_nees: float
    correct_fraction: float
    real_time_factor: float
    rejected: int
    matched: int
    failed_updates: int
    #: the EKF's inconsistency episodes and the landmarks it created inside one (None: no
    #: consistency monitor)
    episodes: int | None = None
    created_in_episode: int | None = None
    #: the calibration the back end estimated (``odometry_scale``, ``turn_rate_bias_rad_s``,
    #: ``range_scale`` of its diagnostics, where it carries them)
    calibration: dict[str, float] = dataclasses.field(default_factory=dict)


def created_during_episodes(run_: Any, end_ns: int) -> tuple[int | None, int | None]:
    """``(episodes, landmarks created inside one)`` of an estimator run with a consistency
    monitor (``(None, None)`` without one); an episode still open runs to ``end_ns``."""
    record = run_.consistency
    if record is None:
        return None, None
    spans = [(e.start_ns, e.end_ns if e.end_ns is not None else end_ns) for e in record.episodes]
    created = sum(
        1
        for r in run_.reports
        for o in r.outcomes
        if o.decision is Decision.NEW and any(a < r.stamp_ns <= b for a, b in spans)
    )
    return len(spans), created


def rigid_fit_rmse(est: FloatArray, ref: FloatArray) -> float:
    """RMSE of ``est`` points after the least-squares rigid 2-D fit onto ``ref`` (Umeyama)."""
    if len(est) < 2:
        return math.nan
    r, t = alignment_transform(ref, est, Alignment.SE2)
    moved = (r @ est.T).T + t
    return float(np.sqrt(np.mean(np.sum((moved - ref) ** 2, axis=1))))


def run_configuration(
    data: Path, robot: int, params: Path | None = None, **options: Any
) -> RunConfig:
    """The configuration ``twinslam run --mrclam DATA --robot N [--config PARAMS]`` builds: the
    source's recommended overlay, then ``params`` (a run-configuration file), then ``options``."""
    values: dict[str, Any] = dict(load_parameters(params, "twinslam")) if params else {}
    values = merge(values, {"source": {"mrclam": str(data), "robot": robot}, **options})
    return config_from_mapping(values, str(params or "recommended"))


def pass_config(
    data: Path, robot: int, association: str, kind: str, params: Path | None = None
) -> RunConfig:
    """The run configuration of ``twinslam run --mrclam DATA --robot N --association A`` with
    the back end ``kind`` alone (the graph with its batch solution), so that its runtime is its
    own."""
    return run_configuration(
        data,
        robot,
        params,
        association={"policy": association},
        backends=[kind],
        batch=kind == "graph",
    )


def backend_result(
    kind: str,
    association: str,
    result: RunResult,
    recording: Recording,
    metrics: MetricsConfig,
) -> BackendResult:
    """The figures of one back end of a pass (the graph's trajectory and map: its batch LM),
    ATE and NEES as ``metrics.json`` of the same run holds them (``metrics``: the pass's
    ``RunConfig.metrics``)."""
    run_ = result.estimators[kind]
    if run_.error is not None:
        raise RuntimeError(f"{kind} failed on {recording.name}: {run_.error}")
    smoothed = result.estimators.get("graph_batch") if kind == "graph" else None
    est = (smoothed or run_).final
    assert est is not None
    lo, hi = recording.metadata["truth_span_ns"] or (recording.start_ns, recording.end_ns)
    errors = errors_of(result.truth, (smoothed or run_).trajectory, metrics)

    nees = mean_nees = math.nan
    if kind == "ekf" and errors is not None:
        c = consistency(errors.nees, nis_series(run_.reports))
        nees = math.nan if c.nees_median is None else c.nees_median
        mean_nees = math.nan if c.nees_mean is None else c.nees_mean
    episodes, created = created_during_episodes(run_, recording.end_ns)

    # the graph's as its batch smoother used them (with the rejected observations it placed)
    pairs_ = (smoothed or run_).associations
    scores = association_scores(pairs_)
    owners = dict(scores.owners) if scores is not None else {}
    votes = Counter(pairs_)  # (true id, landmark id) -> observations
    # one estimated landmark per true subject (the one with most votes) for the map error
    best: dict[int, tuple[int, int]] = {}
    for k, lid in enumerate(est.landmark_ids.tolist()):
        tid = owners.get(int(lid))
        if tid is None:
            continue
        n = votes[(tid, int(lid))]
        if tid not in best or n > best[tid][1]:
            best[tid] = (k, n)
    assert recording.true_landmarks is not None
    lm = recording.true_landmarks
    where = {int(i): k for k, i in enumerate(lm.ids)}
    pairs = sorted(best.items())
    est_pts = np.array([est.landmarks[k] for _, (k, _) in pairs]).reshape(-1, 2)
    ref_pts = np.array([lm.positions[where[tid]] for tid, _ in pairs]).reshape(-1, 2)
    outcomes = [o for r in run_.reports for o in r.outcomes]
    # one robot's run: the shared front end (odometry, observations) plus this back end
    elapsed = result.frontend_s + run_.runtime_s
    duration_s = (hi - lo) / 1e9
    return BackendResult(
        backend=kind,
        association=association,
        ate_m=ate_of(errors),
        landmarks=len(est.landmark_ids),
        landmark_rmse_m=rigid_fit_rmse(est_pts, ref_pts),
        median_nees=nees,
        mean_nees=mean_nees,
        correct_fraction=math.nan if scores is None else float(scores.right_fraction or 0.0),
        real_time_factor=duration_s / elapsed if elapsed > 0 else math.inf,
        rejected=sum(o.decision is Decision.REJECTED for o in outcomes),
        matched=sum(o.decision is Decision.MATCHED for o in outcomes),
        failed_updates=len(run_.rejected_updates),
        episodes=episodes,
        created_in_episode=created,
        calibration={
            k: float(v) for k, v in run_.diagnostics.items()
            if k in ("odometry_scale", "turn_rate_bias_rad_s", "range_scale")
        },
    )


# --------------------------------------------------------------------------------------------
# printing
# --------------------------------------------------------------------------------------------


def _fmt(x: float, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def print_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    print("  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=True)))
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))


def section_fit(data: Path, robot: int, params: RunConfig) -> None:
    print(f"== fit: dataset parameters re-derived from robot {robot} only")
    rec = read_mrclam(data, robot)
    truth = Truth.of(rec)
    latency = fit_latency(rec, truth)
    shipped = params.conditioning.odometry_latency_s
    print(f"odometry latency      fitted {latency:.2f} s, shipped {shipped:.2f} s")
    res = residuals(rec, truth)
    camera = fit_camera(res)
    meas, fractions = fit_measurement_noise(res, camera)
    print(f"camera range bias     fitted {camera}")
    print(f"                      shipped {params.conditioning}")
    print(f"measurement noise     fitted {meas}")
    landmark = params.noise.landmark
    assert landmark is not None
    print(f"                      shipped {landmark}")
    print(
        f"one measurement's variance, fraction of the above: fitted range {fractions[0]:.3f}, "
        f"bearing {fractions[1]:.3f}; shipped {landmark.single_range_variance_fraction:.2f}, "
        f"{landmark.single_bearing_variance_fraction:.2f}"
    )
    fr, fb = fit_frame_noise(res, params.conditioning)
    careful = params.association.careful
    print(f"per-frame noise       fitted range {fr:.4f} per m, bearing {fb:.4f} rad")
    print(
        f"                      shipped range {careful.frame_range_std_per_m:.4f} per m, "
        f"bearing {careful.frame_bearing_std_rad:.4f} rad"
    )
    shifted = prepare(rec, dataclasses.replace(params.conditioning, odometry_latency_s=latency))
    for window in (1.0, 10.0):
        vel = fit_velocity_noise(shifted, truth, window)
        print(f"velocity noise {window:.1f} s  fitted {vel}")
    print(f"                      shipped {params.noise.velocity}")


def section_data(data: Path, robots: Sequence[int], params: RunConfig) -> None:
    print(f"== data: {data.name} per robot (times relative to the first Vicon stamp)")
    rows, rrows = [], []
    for n in robots:
        t0 = time.perf_counter()
        rec = read_mrclam(data, n)
        read_s = time.perf_counter() - t0
        c = rec.metadata["counts"]
        lo, hi = rec.metadata["truth_span_ns"]
        truth = Truth.of(rec)
        assert params.noise.velocity is not None
        dead = dead_reckoning(rec, params.noise.velocity)
        dr = ate_of(errors_of(rec.of_type(TruthSample), dead, METRICS))
        vel = rec.of_type(VelocitySample)
        path_m = float(np.sum(np.hypot(*np.diff(truth.xyt[:, :2], axis=0).T)))
        rows.append(
            [
                str(n),
                str(c["velocity_samples"]),
                str(c["landmark_measurements"]),
                str(c["landmark_samples"]),
                str(c["measurements_of_robots"]),
                str(c["measurements_of_unknown_barcodes"]),
                str(c["truth_samples"]),
                f"{(hi - lo) / 1e9:.1f}",
                f"{(vel[-1].stamp_ns - lo) / 1e9:.1f}",
                f"{rec.metadata['odometry_max_gap_s']:.2f}",
                str(len(rec.metadata["truth_gaps_ns"])),
                f"{path_m:.1f}",
                f"{dr:.2f}",
                f"{read_s:.2f}",
            ]
        )
        res = residuals(rec, truth)
        er, eb = res.range_error_m, res.bearing_error_rad
        ec = correct_ranges(res.range_m, res.bearing_rad, params.conditioning) - res.true_range_m
        rrows.append(
            [
                str(n),
                str(len(er)),
                _fmt(float(np.median(er))),
                _fmt(mad_std(er)),
                _fmt(100 * float(np.mean(np.abs(er) > 0.5)), 2),
                _fmt(float(np.median(ec))),
                _fmt(mad_std(ec)),
                _fmt(100 * float(np.mean(np.abs(ec) > 0.5)), 2),
                _fmt(float(np.median(eb)), 4),
                _fmt(mad_std(eb), 4),
                _fmt(100 * float(np.mean(np.abs(eb) > MISREAD_BEARING_RAD)), 2),
                _fmt(float(np.max(np.abs(eb))), 2),
            ]
        )
    print_table(
        [
            "robot", "odom", "lm meas", "lm stamps", "robots", "unknown", "vicon", "truth s",
            "odom s", "max gap s", "gt gaps", "path m", "DR RMSE m", "read s",
        ],
        rows,
    )
    print()
    print("measurement residuals against Vicon (range: raw, then camera-corrected; bearing)")
    print_table(
        [
            "robot", "n", "r med", "r MADstd", "r>0.5m %", "rc med", "rc MADstd", "rc>0.5m %",
            "b med", "b MADstd", "b>0.1 %", "max |b err|",
        ],
        rrows,
    )


RUNS: tuple[tuple[str, str], ...] = (
    ("ekf", "known"),
    ("graph", "known"),
    ("ekf", "mahalanobis"),
    ("graph", "mahalanobis"),
    ("ekf", "jcbb"),
    ("graph", "jcbb"),
)


def markdown_tables(results: Sequence[tuple[int, BackendResult]]) -> str:
    """The per-robot and summary tables in Markdown, ready for the README."""
    lines = [
        "| robot | back end | association | ATE RMSE m | landmarks | map RMSE m (rigid fit) "
        "| EKF median NEES | right % | x real time |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for n, r in results:
        lines.append(
            f"| {n} | {r.backend} | {r.association} | {_fmt(r.ate_m)} | {r.landmarks} | "
            f"{_fmt(r.landmark_rmse_m)} | {_fmt(r.median_nees, 2)} | "
            f"{_fmt(100 * r.correct_fraction, 1)} | {r.real_time_factor:.0f} |"
        )
    lines += [
        "",
        "| back end | association | ATE median m | ATE worst m | landmarks | map RMSE median m "
        "| EKF NEES median | right % worst | x real time worst |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    seen: list[tuple[str, str]] = []
    for _, r in results:
        if (r.backend, r.association) not in seen:
            seen.append((r.backend, r.association))
    for kind, association in seen:
        sel = [r for _, r in results if r.backend == kind and r.association == association]
        ate = np.array([r.ate_m for r in sel])
        lms = [r.landmarks for r in sel]
        lines.append(
            f"| {kind} | {association} | {_fmt(float(np.median(ate)))} | "
            f"{_fmt(float(ate.max()))} | {min(lms)}-{max(lms)} | "
            f"{_fmt(float(np.median([r.landmark_rmse_m for r in sel])))} | "
            f"{_fmt(float(np.median([r.median_nees for r in sel])), 2)} | "
            f"{_fmt(100 * float(np.min([r.correct_fraction for r in sel])), 1)} | "
            f"{float(np.min([r.real_time_factor for r in sel])):.0f} |"
        )
    return "\n".join(lines)


def one_pass(
    data: Path, robot: int, kind: str, association: str, params: Path | None = None
) -> BackendResult:
    """One pass of the comparison layer and its figures (run in a fresh process)."""
    config = pass_config(data, robot, association, kind, params)
    rec = load_recording(config)
    result = run_config(config, recording=rec, progress=False)
    return backend_result(kind, association, result, rec, config.metrics)


def section_backends(
    data: Path,
    robots: Sequence[int],
    runs: Sequence[tuple[str, str]],
    params: Path | None = None,
    workers: int = 1,
) -> list[tuple[int, BackendResult]]:
    print("== back ends: ATE RMSE at the Vicon stamps, no alignment, and median NEES (as in")
    print("   metrics.json); landmark RMSE after a rigid 2-D fit; 'right' = associations to the")
    print("   true landmark (majority owner)")
    results: list[tuple[int, BackendResult]] = []
    # one fresh process per pass, as a user's `twinslam run` is: in one long process the passes
    # before slowed later ones (robot 5's EKF + jcbb ran at 285x after 29 other passes, 376x
    # after the other robots' EKF + jcbb passes alone)
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=spawn, max_tasks_per_child=1
    ) as pool:
        futures = [
            (n, kind, association, pool.submit(one_pass, data, n, kind, association, params))
            for n in robots
            for kind, association in runs
        ]
        for n, kind, association, future in futures:
            res = future.result()
            results.append((n, res))
            print(
                f"   robot {n} {kind:5s} {association:11s} ATE {res.ate_m:.3f} m  "
                f"landmarks {res.landmarks}  map {res.landmark_rmse_m:.3f} m  "
                f"NEES {_fmt(res.median_nees, 2)}  "
                f"right {_fmt(100 * res.correct_fraction, 1)} %  "
                f"x{res.real_time_factor:.0f} real time  failed updates {res.failed_updates}"
                f"  episodes {_count(res.episodes)} (new landmarks in them "
                f"{_count(res.created_in_episode)})"
                + "".join(f"  {k} {v:+.4f}" for k, v in res.calibration.items()),
                flush=True,
            )
    print()
    print_table(
        [
            "robot", "backend", "association", "ATE m", "landmarks", "map RMSE m", "median NEES",
            "mean NEES", "right %", "matched", "rejected", "failed", "episodes", "new in ep.",
            "x real time",
        ],
        [
            [
                str(n), r.backend, r.association, _fmt(r.ate_m), str(r.landmarks),
                _fmt(r.landmark_rmse_m), _fmt(r.median_nees, 2), _fmt(r.mean_nees, 2),
                _fmt(100 * r.correct_fraction, 1), str(r.matched), str(r.rejected),
                str(r.failed_updates), _count(r.episodes), _count(r.created_in_episode),
                f"{r.real_time_factor:.0f}",
            ]
            for n, r in results
        ],
    )
    print()
    print_summary(results, runs)
    print()
    print("== README tables (Markdown)")
    shipped = run_configuration(data, robots[0])
    print(f"back-end options: ekf {shipped.ekf}, graph {shipped.graph}, {shipped.keyframes}")
    print()
    print(markdown_tables(results))
    return results


def _count(value: int | None) -> str:
    return "-" if value is None else str(value)


def print_summary(
    results: Sequence[tuple[int, BackendResult]], runs: Sequence[tuple[str, str]]
) -> None:
    """The summary over robots (median, worst) per back end and association."""
    print("summary over robots (median, worst)")
    rows = []
    for kind, association in runs:
        sel = [r for _, r in results if r.backend == kind and r.association == association]
        if not sel:
            continue
        ate = np.array([r.ate_m for r in sel])
        lms = np.array([r.landmarks for r in sel])
        maps = np.array([r.landmark_rmse_m for r in sel])
        nees = np.array([r.median_nees for r in sel])
        right = np.array([r.correct_fraction for r in sel])
        rtf = np.array([r.real_time_factor for r in sel])
        rows.append(
            [
                kind, association, _fmt(float(np.median(ate))), _fmt(float(ate.max())),
                f"{int(lms.min())}-{int(lms.max())}", _fmt(float(np.median(maps))),
                _fmt(float(np.median(nees)), 2), _fmt(100 * float(np.min(right)), 1),
                f"{float(np.min(rtf)):.0f}",
            ]
        )
    print_table(
        [
            "backend", "association", "ATE median", "ATE worst", "landmarks", "map RMSE median",
            "NEES median", "right % worst", "x real time worst",
        ],
        rows,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", default=[DEFAULT_DATA])
    parser.add_argument("--robots", type=int, nargs="*", default=None)
    parser.add_argument("--fit-robot", type=int, default=3)
    parser.add_argument("--params", type=Path, default=None)
    parser.add_argument("--no-fit", action="store_true")
    parser.add_argument("--no-backends", action="store_true")
    parser.add_argument(
        "--runs", nargs="*", default=None, help="backend:association pairs (default: all six)"
    )
    parser.add_argument(
        "--workers", type=int, default=1,
        help="passes run at once (1: each alone, for its runtime; more: faster, slower passes)",
    )
    args = parser.parse_args(argv)
    for data in args.data:
        if not data.is_dir():
            print(f"no dataset at {data}", file=sys.stderr)
            return 2
    runs = RUNS if args.runs is None else [tuple(r.split(":")) for r in args.runs]
    everything: list[tuple[int, BackendResult]] = []
    for data in args.data:
        print(f"==== dataset {data.name}")
        robots = args.robots or mrclam_robots(data)
        params = run_configuration(data, robots[0], args.params)
        truth = read_mrclam(data, robots[0]).metadata["truth_span_ns"] is not None
        if not truth:
            print("(no robot ground truth: no fit or data section; no ATE or NEES below)")
        if truth and not args.no_fit and args.fit_robot in robots:
            section_fit(data, args.fit_robot, params)
            print()
        if truth:
            section_data(data, robots, params)
        if not args.no_backends:
            print()
            everything += section_backends(data, robots, runs, args.params, args.workers)
        print()
    if len(args.data) > 1 and everything:
        print(f"==== every dataset ({', '.join(d.name for d in args.data)})")
        print_summary(everything, runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())

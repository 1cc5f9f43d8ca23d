"""EKF SLAM (ekf/): Jacobians, exactness against the dense textbook filter, consistency (NEES/NIS
against chi-square bounds), covariance health over long noisy runs, bad-input rejection, and the
acceptance runs on the simulator (fake sensor with known ids, lidar with unknown association).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from twinslam.compare.study import run_study, study_from_mapping
from twinslam.compare.study.table import read_table
from twinslam.ekf import _blas, models
from twinslam.ekf.covariance import StateGaussian, check_pose_covariance
from twinslam.ekf.dense import dense_add_landmark, dense_predict, dense_update
from twinslam.ekf.errors import EkfError, EkfInputError
from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import (
    Association,
    AssociationConfig,
    KnownPolicy,
    LandmarkBelief,
    make_policy,
)
from twinslam.frontend.checks import SYMMETRY_RTOL, _accepts_psd_3x3
from twinslam.frontend.cylinder_config import DetectorConfig
from twinslam.frontend.cylinders import CylinderDetector
from twinslam.frontend.errors import ConfigError, InputError
from twinslam.frontend.measurements import observations_from_landmarks
from twinslam.frontend.noise import RangeBearingNoise, WheelNoise
from twinslam.frontend.odometry import WheelOdometry
from twinslam.frontend.se2 import Pose2, wrap_angle, wrap_angles
from twinslam.frontend.types import (
    Decision,
    FloatArray,
    LandmarkSample,
    Observations,
    OdometryStep,
    Recording,
    ScanSample,
    TruthSample,
    WheelSample,
)
from twinslam.sim.run import simulate

#: the textbook EKF (Jacobians at the current estimate), the form these tests check against
#: the dense reference; the default configuration is observability constrained
TEXTBOOK = EkfConfig(jacobians="current")


def mixture(**options: Any) -> EkfConfig:
    """The textbook EKF with the mixture update of ambiguous observations."""
    return EkfConfig(jacobians="current", ambiguous="mixture", **options)

# --------------------------------------------------------------------------------------------
# helpers: a known-id policy, a synthetic world
# --------------------------------------------------------------------------------------------


class NoIdPolicy:
    """Everything is a new landmark without an id (the back end assigns them)."""

    name = "all-new"

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        return [Association(k, Decision.NEW, None) for k in range(len(observations))]


class ForbiddenPolicy:
    """A policy that must not be consulted (shared-association mode)."""

    name = "forbidden"

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        raise AssertionError("the policy was asked although associations were given")


def known_policy() -> KnownPolicy:
    return KnownPolicy()


def _nees(err: FloatArray, cov: FloatArray) -> float:
    return float(err @ np.linalg.solve(cov, err))


def _pose_error(truth: Pose2, est: Pose2) -> FloatArray:
    return np.array([truth.x - est.x, truth.y - est.y, wrap_angle(truth.theta - est.theta)])


@dataclass(frozen=True)
class SynthNoise:
    """Odometry noise ``sigma = k |s| + floor`` per component, range-bearing noise."""

    trans_frac: float = 0.03
    lat_frac: float = 0.01
    rot_per_m: float = 0.05
    rot_frac: float = 0.03
    floor: float = 1e-4
    range_std_m: float = 0.02
    bearing_std_rad: float = 0.01


@dataclass(frozen=True)
class SynthEvent:
    step: OdometryStep | None
    observations: Observations | None
    truth: Pose2


def synthetic_run(
    seed: int,
    duration_s: float,
    *,
    noise: SynthNoise = SynthNoise(),
    landmarks: FloatArray | None = None,
    dt_s: float = 0.1,
    obs_every: int = 2,
    max_range_m: float = 3.0,
) -> tuple[FloatArray, Iterator[SynthEvent]]:
    """A robot on a wobbling circle among point landmarks, with exactly the filter's noise
    model: ``delta_true = delta_measured + w``, ``w ~ N(0, Sigma_u)``;
    ``z = h(x, m) + v``, ``v ~ N(0, R)``.
    """
    rng = np.random.default_rng(seed)
    if landmarks is None:
        landmarks = rng.uniform([-3.0, -2.0], [3.0, 4.0], size=(20, 2))
    lm = landmarks
    r_cov = np.diag([noise.range_std_m**2, noise.bearing_std_rad**2])

    def events() -> Iterator[SynthEvent]:
        truth = Pose2(0.0, 0.0, 0.0)
        odom = Pose2(0.0, 0.0, 0.0)
        steps = round(duration_s / dt_s)
        ns = round(dt_s * 1e9)
        for k in range(1, steps + 1):
            t = k * dt_s
            v = 0.25
            w = 0.25 + 0.15 * math.sin(0.07 * t)
            s, a = v * dt_s, w * dt_s
            true_delta = np.array([s * math.cos(a / 2), s * math.sin(a / 2), a])
            sig = np.array(
                [
                    noise.trans_frac * s + noise.floor,
                    noise.lat_frac * s + noise.floor,
                    noise.rot_per_m * s + noise.rot_frac * abs(a) + noise.floor,
                ]
            )
            cov = np.diag(sig**2)
            meas = true_delta - rng.normal(0.0, sig)
            truth = truth @ Pose2.from_array(true_delta)
            delta = Pose2.from_array(meas)
            odom = odom @ delta
            step = OdometryStep(k * ns, (k - 1) * ns, delta, cov, odom)
            obs = None
            if k % obs_every == 0:
                z, _, _ = models.observe_many(truth.as_array(), lm)
                seen = np.flatnonzero(
                    (z[:, 0] < max_range_m) & (z[:, 0] > max(0.3, 6 * noise.range_std_m))
                )
                zr = z[seen, 0] + rng.normal(0.0, noise.range_std_m, len(seen))
                zb = wrap_angles(z[seen, 1] + rng.normal(0.0, noise.bearing_std_rad, len(seen)))
                obs = Observations(
                    k * ns, zr, zb, np.repeat(r_cov[None], len(seen), axis=0), seen.astype(np.int64)
                )
            yield SynthEvent(step, obs, truth)

    return lm, events()


def run_filter(
    ekf: EkfSlam,
    events: Iterator[SynthEvent],
    on_event: Callable[[int, SynthEvent], None] | None = None,
) -> tuple[Pose2, list[float]]:
    """Feed a synthetic run; returns the final true pose and every reported NIS."""
    nis: list[float] = []
    truth = Pose2.identity()
    for k, ev in enumerate(events):
        if ev.step is not None:
            ekf.predict(ev.step)
        if ev.observations is not None:
            report = ekf.update(ev.observations)
            nis += [o.mahalanobis_sq for o in report.matched() if o.mahalanobis_sq is not None]
        truth = ev.truth
        if on_event is not None:
            on_event(k, ev)
    return truth, nis


def make_ekf(
    policy: object | None = None, config: EkfConfig | None = None, cov0: float = 1e-8
) -> EkfSlam:
    return EkfSlam(
        config or TEXTBOOK,
        initial_pose=Pose2(0.0, 0.0, 0.0),
        initial_cov=cov0 * np.eye(3),
        policy=policy or known_policy(),  # type: ignore[arg-type]
    )


def _obs(
    ranges: Sequence[float],
    bearings: Sequence[float],
    ids: Sequence[int] | None = None,
    stamp_ns: int = 0,
    sigma: tuple[float, float] = (0.05, 0.02),
) -> Observations:
    k = len(ranges)
    cov = np.repeat(np.diag([sigma[0] ** 2, sigma[1] ** 2])[None], k, axis=0)
    return Observations(
        stamp_ns,
        np.asarray(ranges, dtype=np.float64),
        np.asarray(bearings, dtype=np.float64),
        cov,
        None if ids is None else np.asarray(ids, dtype=np.int64),
    )


def _step(stamp_ns: int, delta: Pose2, odom: Pose2, cov: FloatArray | None = None) -> OdometryStep:
    c = np.diag([1e-4, 4e-5, 1e-4]) if cov is None else cov
    return OdometryStep(stamp_ns, stamp_ns - 100_000_000, delta, c, odom)


def _populated(config: EkfConfig | None = None) -> EkfSlam:
    """A filter with five landmarks and correlated covariance after a few steps."""
    ekf = make_ekf(config=config, cov0=1e-3)
    ekf.update(_obs([1.0, 2.0, 1.5, 2.5, 3.0], [0.3, -0.4, 1.2, 2.5, -2.0], [4, 7, 1, 2, 9]))
    odom = Pose2.identity()
    for k in range(1, 4):
        d = Pose2(0.1, 0.01, 0.05)
        odom = odom @ d
        ekf.predict(_step(k * 100_000_000, d, odom))
        ekf.update(_obs([1.0, 1.9, 1.6], [0.2, -0.5, 1.1], [4, 7, 1], stamp_ns=k * 100_000_000))
    return ekf


# --------------------------------------------------------------------------------------------
# Jacobians against central finite differences
# --------------------------------------------------------------------------------------------

_EPS = 1e-6
_coord = st.floats(-10.0, 10.0, allow_nan=False)
_angle = st.floats(-math.pi, math.pi, allow_nan=False)


def _numeric_jacobian(
    f: Callable[[FloatArray], FloatArray], x0: FloatArray, angle_rows: Sequence[int]
) -> FloatArray:
    cols = []
    for i in range(len(x0)):
        e = np.zeros(len(x0))
        e[i] = _EPS
        d = f(x0 + e) - f(x0 - e)
        for r in angle_rows:
            d[r] = wrap_angle(float(d[r]))
        cols.append(d / (2 * _EPS))
    return np.column_stack(cols)


@settings(max_examples=60, deadline=None)
@given(_coord, _coord, _angle, st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-1.0, 1.0))
def test_motion_jacobians_match_finite_differences(
    x: float, y: float, th: float, dx: float, dy: float, dth: float
) -> None:
    pose, delta = np.array([x, y, th]), np.array([dx, dy, dth])
    _, f_x, f_u = models.motion(pose, delta)
    num_x = _numeric_jacobian(lambda p: models.motion(p, delta)[0], pose, [2])
    num_u = _numeric_jacobian(lambda u: models.motion(pose, u)[0], delta, [2])
    np.testing.assert_allclose(f_x, num_x, atol=1e-7)
    np.testing.assert_allclose(f_u, num_u, atol=1e-7)
    # the mean is composition on SE(2)
    np.testing.assert_allclose(
        models.motion(pose, delta)[0],
        (Pose2(x, y, th) @ Pose2(dx, dy, dth)).as_array(),
        atol=1e-12,
    )


@settings(max_examples=60, deadline=None)
@given(_coord, _coord, _angle, st.floats(0.2, 8.0), _angle)
def test_measurement_jacobians_match_finite_differences(
    x: float, y: float, th: float, dist: float, direction: float
) -> None:
    pose = np.array([x, y, th])
    lm = np.array([x + dist * math.cos(direction), y + dist * math.sin(direction)])
    z, h_r, h_m = models.observe(pose, lm)
    assert z[0] == pytest.approx(dist)
    assert wrap_angle(float(z[1]) - (direction - th)) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(
        h_r, _numeric_jacobian(lambda p: models.observe(p, lm)[0], pose, [1]), atol=1e-6
    )
    np.testing.assert_allclose(
        h_m, _numeric_jacobian(lambda m: models.observe(pose, m)[0], lm, [1]), atol=1e-6
    )
    # the vectorised form agrees with the scalar one
    zz, hr2, hm2 = models.observe_many(pose, lm[None])
    np.testing.assert_allclose(zz[0], z, atol=1e-12)
    np.testing.assert_allclose(hr2[0], h_r, atol=1e-12)
    np.testing.assert_allclose(hm2[0], h_m, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(_coord, _coord, _angle, st.floats(0.1, 8.0), _angle)
def test_inverse_measurement_jacobians_match_finite_differences(
    x: float, y: float, th: float, r: float, b: float
) -> None:
    pose, z = np.array([x, y, th]), np.array([r, b])
    m, g_r, g_z = models.inverse_observe(pose, r, b)
    np.testing.assert_allclose(
        g_r,
        _numeric_jacobian(lambda p: models.inverse_observe(p, r, b)[0], pose, []),
        atol=1e-6,
    )
    np.testing.assert_allclose(
        g_z,
        _numeric_jacobian(lambda q: models.inverse_observe(pose, q[0], q[1])[0], z, []),
        atol=1e-6,
    )
    # round trip: observing the initialised landmark gives the observation back
    z_back, _, _ = models.observe(pose, m)
    assert z_back[0] == pytest.approx(r, rel=1e-9)
    assert wrap_angle(float(z_back[1] - b)) == pytest.approx(0.0, abs=1e-9)


# --------------------------------------------------------------------------------------------
# the structured filter equals the dense textbook filter
# --------------------------------------------------------------------------------------------


def test_predict_equals_dense_and_touches_only_robot_rows() -> None:
    ekf = _populated()
    x0, p0 = ekf.state, ekf.covariance
    delta, cov_u = (
        Pose2(0.12, -0.02, 0.3),
        np.array([[2e-4, 1e-5, 0], [1e-5, 5e-5, 0], [0, 0, 3e-4]]),
    )
    ekf.predict(OdometryStep(10**9, 10**9 - 10**8, delta, cov_u, Pose2(1.0, 2.0, 0.3)))
    x_ref, p_ref = dense_predict(x0, p0, delta.as_array(), cov_u)
    np.testing.assert_allclose(ekf.state, x_ref, atol=1e-14)
    np.testing.assert_allclose(ekf.covariance, p_ref, atol=1e-14)
    assert np.array_equal(ekf.covariance[3:, 3:], p0[3:, 3:])  # landmark block untouched
    assert np.array_equal(ekf.state[3:], x0[3:])


@pytest.mark.parametrize("landmark_init", ["inverse", "placeholder"])
def test_update_equals_dense_joseph_update(landmark_init: str) -> None:
    ekf = _populated(EkfConfig(jacobians="current", landmark_init=landmark_init))  # type: ignore[arg-type]
    x, p = ekf.state, ekf.covariance
    obs = _obs([0.95, 1.85], [0.25, -0.45], [4, 7], stamp_ns=10**9)
    report = ekf.update(obs)
    for k, lm_id in enumerate([4, 7]):
        j = int(np.flatnonzero(ekf.landmark_ids == lm_id)[0])
        x, p = dense_update(
            x, p, j, np.array([obs.range_m[k], obs.bearing_rad[k]]), obs.cov[k], joseph=True
        )
    np.testing.assert_allclose(ekf.state, x, atol=1e-12)
    np.testing.assert_allclose(ekf.covariance, p, atol=1e-12)
    assert [o.decision for o in report.outcomes] == [Decision.MATCHED, Decision.MATCHED]


def test_large_map_predict_update_and_insert_equal_the_dense_filter() -> None:
    """With 90 landmarks (n = 183) the in-place BLAS path and the lower-triangle storage run."""
    rng = np.random.default_rng(5)
    ekf = make_ekf(cov0=1e-3)
    m = 90
    r0, b0 = rng.uniform(1.0, 4.0, m), rng.uniform(-3.0, 3.0, m)
    x, p = ekf.state, ekf.covariance
    obs = _obs(r0.tolist(), b0.tolist(), list(range(m)))
    ekf.update(obs)
    for k in range(m):
        x, p = dense_add_landmark(x, p, np.array([r0[k], b0[k]]), obs.cov[k])
    odom = Pose2.identity()
    for t in range(1, 6):
        delta, cov_u = Pose2(0.1, 0.02, 0.1), np.diag([1e-4, 2e-5, 3e-4])
        odom = odom @ delta
        ekf.predict(OdometryStep(t * 10**8, (t - 1) * 10**8, delta, cov_u, odom))
        x, p = dense_predict(x, p, delta.as_array(), cov_u)
        ids = rng.choice(m, size=6, replace=False)
        zs = [models.observe(x[:3], x[3 + 2 * j : 5 + 2 * j])[0] for j in ids]
        zr = [float(z[0]) + 0.01 for z in zs]
        zb = [float(z[1]) - 0.01 for z in zs]
        obs = _obs(zr, zb, ids.tolist(), stamp_ns=t * 10**8)
        ekf.update(obs)
        for k, j in enumerate(ids):
            z = np.array([zr[k], zb[k]])
            x, p = dense_update(x, p, int(j), z, obs.cov[k], joseph=True)
    assert ekf.dim == 183 >= _blas.INPLACE_MIN_DIM
    np.testing.assert_allclose(ekf.state, x, atol=1e-10)
    np.testing.assert_allclose(ekf.covariance, p, atol=1e-12)
    est = ekf.estimate()
    np.testing.assert_allclose(est.pose_cov, p[:3, :3], atol=1e-12)
    np.testing.assert_allclose(est.landmark_covs[17], p[37:39, 37:39], atol=1e-12)


def test_update_report_carries_innovation_covariance_and_mahalanobis() -> None:
    ekf = _populated()
    x, p = ekf.state, ekf.covariance
    belief = ekf.belief()
    report = ekf.update(_obs([0.9], [0.3], [4], stamp_ns=10**9))
    (out,) = report.outcomes
    j = int(np.flatnonzero(belief.landmark_ids == 4)[0])
    zhat, h_r, h_m = models.observe(x[:3], x[3 + 2 * j : 5 + 2 * j])
    h = np.zeros((2, len(x)))
    h[:, :3], h[:, 3 + 2 * j : 5 + 2 * j] = h_r, h_m
    s = h @ p @ h.T + np.diag([0.05**2, 0.02**2])
    y = np.array([0.9 - zhat[0], wrap_angle(0.3 - float(zhat[1]))])
    assert out.decision is Decision.MATCHED
    assert out.landmark_id == 4
    assert out.innovation is not None
    assert out.innovation_cov is not None
    np.testing.assert_allclose(out.innovation, y, atol=1e-12)
    np.testing.assert_allclose(out.innovation_cov, s, atol=1e-12)
    assert out.mahalanobis_sq == pytest.approx(float(y @ np.linalg.solve(s, y)), rel=1e-10)
    # the belief's predicted measurement and H P H^T are those of the same linearisation
    np.testing.assert_allclose(belief.predicted[j], zhat, atol=1e-12)
    np.testing.assert_allclose(belief.hph[j], h @ p @ h.T, atol=1e-12)


def test_first_estimates_update_linearises_at_the_first_landmark_estimate() -> None:
    """FEJ-EKF: the innovation is taken at the current estimate, ``H`` at the landmark's first
    estimate and the pre-update robot position; the belief's ``H P H^T`` is that same ``H``."""
    ekf = _populated(EkfConfig(jacobians="first_estimates"))
    d = Pose2(0.1, 0.0, 0.02)
    ekf.predict(_step(4 * 100_000_000, d, Pose2(0.3, 0.03, 0.15) @ d))  # now x = x_{k|k-1}
    x, p = ekf.state, ekf.covariance
    belief = ekf.belief()
    j = int(np.flatnonzero(belief.landmark_ids == 4)[0])
    # the first estimate of landmark 4: observed at (1.0, 0.3) from the start pose
    first = np.array([math.cos(0.3), math.sin(0.3)])
    assert np.hypot(*(x[3 + 2 * j : 5 + 2 * j] - first)) > 1e-4  # it has moved since
    report = ekf.update(_obs([0.9], [0.3], [4], stamp_ns=10**9))
    (out,) = report.outcomes
    zhat, _, _ = models.observe(x[:3], x[3 + 2 * j : 5 + 2 * j])
    _, h_r, h_m = models.observe(x[:3], first)
    h = np.zeros((2, len(x)))
    h[:, :3], h[:, 3 + 2 * j : 5 + 2 * j] = h_r, h_m
    s = h @ p @ h.T + np.diag([0.05**2, 0.02**2])
    y = np.array([0.9 - zhat[0], wrap_angle(0.3 - float(zhat[1]))])
    assert out.innovation is not None
    assert out.innovation_cov is not None
    np.testing.assert_allclose(out.innovation, y, atol=1e-12)
    np.testing.assert_allclose(out.innovation_cov, s, atol=1e-12)
    np.testing.assert_allclose(belief.hph[j], h @ p @ h.T, atol=1e-12)
    np.testing.assert_allclose(belief.predicted[j], zhat, atol=1e-12)
    # and the covariance update is the Kalman update with that H
    k_gain = p @ h.T @ np.linalg.inv(s)
    np.testing.assert_allclose(ekf.covariance, p - k_gain @ s @ k_gain.T, atol=1e-12)


def test_observability_constrained_update_projects_the_current_jacobian() -> None:
    """OC-EKF: ``H`` is the current estimate's Jacobian moved, by the least change, onto those
    blind to a translation of everything and to a rotation about the origin taken at the
    pre-update robot position and the landmark's first estimate; innovation at the current
    estimate, Kalman update with that ``H``."""
    ekf = _populated(EkfConfig(jacobians="observability_constrained"))
    d = Pose2(0.1, 0.0, 0.02)
    ekf.predict(_step(4 * 100_000_000, d, Pose2(0.3, 0.03, 0.15) @ d))
    x, p = ekf.state, ekf.covariance
    belief = ekf.belief()
    j = int(np.flatnonzero(belief.landmark_ids == 4)[0])
    first = np.array([math.cos(0.3), math.sin(0.3)])
    lm = x[3 + 2 * j : 5 + 2 * j]
    zhat, h_r, h_m = models.observe(x[:3], lm)
    h5 = np.hstack([h_r, h_m])
    n5 = np.zeros((5, 3))
    n5[[0, 3], 0] = 1.0
    n5[[1, 4], 1] = 1.0
    n5[:, 2] = [-x[1], x[0], 1.0, -first[1], first[0]]
    projected = h5 - h5 @ n5 @ np.linalg.solve(n5.T @ n5, n5.T)  # least-change projection
    assert np.abs(h5 @ n5[:, 2]).max() > 1e-3  # the current Jacobian is not blind to it
    np.testing.assert_allclose(projected @ n5, 0.0, atol=1e-12)
    report = ekf.update(_obs([0.9], [0.3], [4], stamp_ns=10**9))
    (out,) = report.outcomes
    h = np.zeros((2, len(x)))
    h[:, :3], h[:, 3 + 2 * j : 5 + 2 * j] = projected[:, :3], projected[:, 3:]
    s = h @ p @ h.T + np.diag([0.05**2, 0.02**2])
    assert out.innovation is not None
    assert out.innovation_cov is not None
    y = np.array([0.9 - zhat[0], wrap_angle(0.3 - float(zhat[1]))])
    np.testing.assert_allclose(out.innovation, y, atol=1e-12)
    np.testing.assert_allclose(out.innovation_cov, s, atol=1e-12)
    np.testing.assert_allclose(belief.hph[j], h @ p @ h.T, atol=1e-12)
    k_gain = p @ h.T @ np.linalg.inv(s)
    np.testing.assert_allclose(ekf.covariance, p - k_gain @ s @ k_gain.T, atol=1e-12)
    np.testing.assert_allclose(ekf.state, x + k_gain @ y, atol=1e-12)


def test_joint_hph_has_cross_terms_and_refuses_a_stale_belief() -> None:
    ekf = _populated()
    x, p = ekf.state, ekf.covariance
    belief = ekf.belief()
    assert belief.joint_hph is not None
    idx = [0, 2, 1]
    rows = []
    for j in idx:
        _, h_r, h_m = models.observe(x[:3], x[3 + 2 * j : 5 + 2 * j])
        h = np.zeros((2, len(x)))
        h[:, :3], h[:, 3 + 2 * j : 5 + 2 * j] = h_r, h_m
        rows.append(h)
    h_all = np.vstack(rows)
    np.testing.assert_allclose(belief.joint_hph(idx), h_all @ p @ h_all.T, atol=1e-12)
    for a, j in enumerate(idx):
        np.testing.assert_allclose(
            belief.joint_hph(idx)[2 * a : 2 * a + 2, 2 * a : 2 * a + 2], belief.hph[j], atol=1e-12
        )
    ekf.update(_obs([1.0], [0.2], [4], stamp_ns=10**9))
    with pytest.raises(EkfError, match="moved past"):
        belief.joint_hph(idx)


def test_new_landmark_covariance_is_the_inverse_model_augmentation() -> None:
    ekf = _populated()
    x, p = ekf.state, ekf.covariance
    obs = _obs([1.7], [0.8], [42], stamp_ns=10**9)
    report = ekf.update(obs)
    x_ref, p_ref = dense_add_landmark(x, p, np.array([1.7, 0.8]), obs.cov[0])
    np.testing.assert_allclose(ekf.state, x_ref, atol=1e-14)
    np.testing.assert_allclose(ekf.covariance, p_ref, atol=1e-14)
    assert report.outcomes[0].decision is Decision.NEW
    assert report.outcomes[0].landmark_id == 42
    assert int(ekf.landmark_ids[-1]) == 42


def test_placeholder_initialisation_approaches_the_inverse_model() -> None:
    inverse = _populated()
    placeholder = _populated(EkfConfig(
        jacobians="current", landmark_init="placeholder", placeholder_variance_m2=1e6
    ))
    for ekf in (inverse, placeholder):
        ekf.update(_obs([1.7], [0.8], [42], stamp_ns=10**9))
    # a large finite prior followed by an update tends to the proper initialisation
    np.testing.assert_allclose(placeholder.state, inverse.state, atol=1e-6)
    np.testing.assert_allclose(placeholder.covariance, inverse.covariance, atol=1e-5)
    assert not np.allclose(placeholder.covariance, inverse.covariance, atol=1e-12, rtol=0)


@pytest.mark.parametrize("n", [5, 159, 160, 203, 1100])
def test_in_place_downdate_updates_the_lower_triangle_inside_its_view(n: int) -> None:
    rng = np.random.default_rng(n)
    buf = rng.standard_normal((n + 7, n + 7))
    a = rng.standard_normal((n, n))
    buf[:n, :n] = a @ a.T
    w = rng.standard_normal((n, 2))
    before = buf.copy()
    expected = np.tril(buf[:n, :n] - w @ w.T)
    _blas.downdate_lower(buf[:n, :n], w)
    scale = float(np.abs(expected).max())
    np.testing.assert_allclose(np.tril(buf[:n, :n]), expected, rtol=0, atol=1e-13 * scale)
    # nothing outside the view is touched
    assert np.array_equal(buf[n:, :], before[n:, :])
    assert np.array_equal(buf[:, n:], before[:, n:])
    numpy_path = before.copy()
    _blas.downdate_lower(numpy_path[:n, :n], w, force_numpy=True)
    np.testing.assert_allclose(
        np.tril(numpy_path[:n, :n]), np.tril(buf[:n, :n]), rtol=0, atol=1e-13 * scale
    )
    if n >= _blas.INPLACE_MIN_DIM:
        assert _blas.inplace_available()


def test_state_gaussian_reads_full_rows_and_blocks_from_its_lower_triangle() -> None:
    """Every accessor of the storage equals the same slice of the dense matrix, through a
    reallocation, with garbage in the unmaintained upper triangle."""
    rng = np.random.default_rng(3)
    a = rng.standard_normal((3, 3))
    st = StateGaussian(rng.standard_normal(3), a @ a.T, capacity=1, growth_factor=1.5)
    for _ in range(6):
        n = st.dim
        cross = 0.01 * rng.standard_normal((2, n))
        st.append_landmark(rng.standard_normal(2), cross, np.eye(2) + 0.1)
    assert st.landmarks == 6
    assert st.capacity >= 6
    mean, stored = st.snapshot()
    stored[np.triu_indices(st.dim, 1)] = np.nan  # the upper triangle is never read
    st.restore(mean, stored)
    p = st.dense()
    assert np.array_equal(p, p.T)
    assert not np.isnan(p).any()
    five = [0, 1, 2, 11, 12]  # the columns H of landmark 4 touches
    np.testing.assert_array_equal(st.columns(five), p[:, five])
    np.testing.assert_array_equal(st.landmark_columns(11), p[:, five])
    np.testing.assert_array_equal(st.column(2), p[:, 2])
    np.testing.assert_array_equal(st.block([0, 5, 6, 1]), p[np.ix_([0, 5, 6, 1], [0, 5, 6, 1])])
    np.testing.assert_array_equal(st.robot_block(), p[:3, :3])
    np.testing.assert_array_equal(st.robot_rows(), p[:3, :])
    np.testing.assert_array_equal(st.robot_cross(), p[3:, :3])
    for k, block in enumerate(st.landmark_blocks()):
        np.testing.assert_array_equal(block, p[3 + 2 * k : 5 + 2 * k, 3 + 2 * k : 5 + 2 * k])
    w = 0.01 * rng.standard_normal((st.dim, 2))
    st.downdate(w)
    np.testing.assert_allclose(st.dense(), p - w @ w.T, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    "cov",
    [
        np.diag([1e-4, 4e-5, 1e-4]),
        np.diag([1e-4, 0.0, 1e-4]),  # semi-definite: accepted
        np.zeros((3, 3)),
        np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # singular PSD
        np.diag([1e-4, -1e-3, 1e-4]),
        np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # indefinite
        np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # asymmetric
        np.diag([1.0, np.inf, 1.0]),
        np.eye(2),
    ],
)
def test_fast_pose_covariance_check_decides_as_the_general_rules(cov: FloatArray) -> None:
    """The scalar 3x3 accepting path of ``check_covariance`` accepts exactly what the general
    rules (shape, finite, symmetric, eigenvalues >= -1e-12 of the scale) accept."""
    c = np.asarray(cov, dtype=np.float64)
    general = (
        c.shape == (3, 3)
        and bool(np.all(np.isfinite(c)))
        and float(np.abs(c - c.T).max()) <= SYMMETRY_RTOL * max(float(np.abs(c).max()), 1e-300)
        and float(np.linalg.eigvalsh(c).min()) >= -1e-12 * max(float(np.abs(c).max()), 1e-300)
    )
    fast = c.shape == (3, 3) and _accepts_psd_3x3(c)
    assert not fast or general  # the fast path never accepts what the rules refuse
    if general:
        assert check_pose_covariance(cov, "cov") is not None
    else:
        with pytest.raises(EkfInputError):
            check_pose_covariance(cov, "cov")


def test_capacity_grows_geometrically_and_keeps_the_state() -> None:
    small = make_ekf(
        config=EkfConfig(jacobians="current", initial_capacity=2, growth_factor=2.0), cov0=1e-4
    )
    large = make_ekf(config=EkfConfig(jacobians="current", initial_capacity=64), cov0=1e-4)
    caps = []
    for k in range(20):
        obs = _obs([1.0 + 0.1 * k], [0.3 * k - 3.0], [k], stamp_ns=k)
        small.update(obs)
        large.update(obs)
        caps.append(small.capacity)
    assert sorted(set(caps)) == [2, 4, 8, 16, 32]
    assert np.array_equal(small.state, large.state)
    assert np.array_equal(small.covariance, large.covariance)


def test_unknown_association_numbers_landmarks_from_zero() -> None:
    ekf = make_ekf(policy=NoIdPolicy())
    report = ekf.update(_obs([1.0, 2.0, 3.0], [0.0, 1.0, 2.0]))
    assert [o.landmark_id for o in report.outcomes] == [0, 1, 2]
    assert list(ekf.landmark_ids) == [0, 1, 2]
    report = ekf.update(_obs([1.5], [0.5], stamp_ns=1))
    assert report.outcomes[0].landmark_id == 3


def test_shared_association_uses_the_given_decisions_verbatim() -> None:
    ekf = make_ekf(policy=ForbiddenPolicy())
    given_new = [Association(0, Decision.NEW, 11), Association(1, Decision.NEW, None)]
    report = ekf.update(_obs([1.0, 2.0], [0.1, 1.0]), given_new)
    assert [o.landmark_id for o in report.outcomes] == [11, 12]
    given = [
        Association(0, Decision.MATCHED, 12, 0.3),
        Association(1, Decision.REJECTED, None, 30.0),
        Association(2, Decision.MATCHED, 11, 0.1),
    ]
    report = ekf.update(_obs([2.0, 5.0, 1.0], [1.0, 0.0, 0.1], stamp_ns=5), given)
    assert [(o.decision, o.landmark_id) for o in report.outcomes] == [
        (Decision.MATCHED, 12),
        (Decision.REJECTED, None),
        (Decision.MATCHED, 11),
    ]
    assert report.count(Decision.MATCHED) == 2
    assert ekf.landmark_count == 2


def test_estimate_and_trajectory() -> None:
    ekf = _populated()
    est = ekf.estimate()
    p, x = ekf.covariance, ekf.state
    m = ekf.landmark_count
    assert est.stamp_ns == 300_000_000
    np.testing.assert_array_equal(est.pose_cov, p[:3, :3])
    np.testing.assert_array_equal(est.landmarks, x[3:].reshape(m, 2))
    for k in range(m):
        np.testing.assert_array_equal(
            est.landmark_covs[k], p[3 + 2 * k : 5 + 2 * k, 3 + 2 * k : 5 + 2 * k]
        )
    np.testing.assert_array_equal(est.landmark(7), x[5:7])
    # T_map_odom = T_map_base inverse(T_odom_base), with the odom pose of the last step
    odom = Pose2(0.1, 0.01, 0.05) @ Pose2(0.1, 0.01, 0.05) @ Pose2(0.1, 0.01, 0.05)
    mo = est.map_to_odom
    np.testing.assert_allclose((mo @ odom).as_array(), est.pose.as_array(), atol=1e-12)
    traj = ekf.trajectory()
    # initial pose at stamp 0, then one point per distinct stamp (the corrected one)
    assert [t.stamp_ns for t in traj] == [0, 100_000_000, 200_000_000, 300_000_000]
    assert traj[-1].pose == est.pose
    np.testing.assert_array_equal(traj[-1].cov, est.pose_cov)


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="landmark_init"):
        EkfConfig(jacobians="current", landmark_init="guess")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="growth_factor"):
        EkfConfig(jacobians="current", growth_factor=1.0)
    with pytest.raises(ConfigError, match="placeholder_variance_m2"):
        EkfConfig(jacobians="current", placeholder_variance_m2=-1.0)
    with pytest.raises(ConfigError, match="jacobians"):
        EkfConfig(jacobians="latest")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="iterations"):
        EkfConfig(jacobians="first_estimates", iterations=3)
    with pytest.raises(ConfigError, match="observability_constrained"):
        EkfConfig(jacobians="observability_constrained", iterations=2)


def test_config_rejects_bad_ambiguous_update_values() -> None:
    with pytest.raises(ConfigError, match=r"ekf\.ambiguous must be"):
        EkfConfig(jacobians="current", ambiguous="average")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="iterations"):
        EkfConfig(ambiguous="mixture", iterations=2, jacobians="current")
    with pytest.raises(ConfigError, match="ambiguous_gate_d2"):
        EkfConfig(jacobians="current", ambiguous_gate_d2=0.0)
    with pytest.raises(ConfigError, match="ambiguous_radius_m"):
        EkfConfig(jacobians="current", ambiguous_radius_m=-0.1)
    for extent in (0.0, math.nan):
        with pytest.raises(ConfigError, match="ambiguous_max_extent_m"):
            EkfConfig(jacobians="current", ambiguous_max_extent_m=extent)


# --------------------------------------------------------------------------------------------
# the Gaussian-sum update of ambiguous observations (EkfConfig.ambiguous = "mixture")
# --------------------------------------------------------------------------------------------


class _Scripted:
    """A policy that gives the decisions it is handed, one list per call."""

    def __init__(self, name: str, *calls: list[Association]) -> None:
        self.name = name
        self._calls = list(calls)

    def associate(self, observations: Observations, belief: object) -> list[Association]:
        return self._calls.pop(0)


_PAIR_OBS = _obs([3.0, 3.0], [0.034, -0.034], [1, 2])  # two landmarks 0.2 m apart, 3 m ahead
_PAIR_NEW = [Association(0, Decision.NEW, 1), Association(1, Decision.NEW, 2)]


def _pair_filter(config: EkfConfig, name: str, second: list[Association]) -> EkfSlam:
    """Two landmarks 0.2 m apart mapped from the start, then an uncertain step forward; the
    policy's next decisions are ``second``."""
    ekf = EkfSlam(
        config,
        initial_pose=Pose2(0.0, 0.0, 0.0),
        initial_cov=1e-4 * np.eye(3),
        policy=_Scripted(name, _PAIR_NEW, second),
    )
    ekf.update(_PAIR_OBS)
    step = Pose2(0.5, 0.0, 0.0)
    ekf.predict(_step(100_000_000, step, step, cov=np.diag([4e-3, 4e-3, 4e-4])))
    return ekf


_BETWEEN = _obs([2.52], [0.012], [2], stamp_ns=100_000_000)  # one of the two; which, unclear


@pytest.mark.parametrize("scale", [(1.0, 1.0), (0.2, 0.3)])
def test_mixture_update_is_the_moment_matched_sum_of_the_candidates_updates(
    scale: tuple[float, float],
) -> None:
    """An observation the policy rejected between two landmarks 0.2 m apart: the filter's
    state and covariance are the likelihood-weighted collapse of the two updates it would have
    made with either landmark, computed here from two copies given the match explicitly.  The
    weights' likelihoods take one measurement's spread (``Observations.single_cov``, here the
    variances scaled by ``scale``); the updates keep the observation's covariance."""
    config = mixture()
    r_cov = _BETWEEN.cov[0]
    r_weights = np.sqrt(np.outer(scale, scale)) * r_cov
    between = dataclasses.replace(_BETWEEN, single_cov=r_weights[None])
    ekf = _pair_filter(config, "scripted", [Association(0, Decision.REJECTED, None)])
    means, covs, loglik = [], [], []
    for landmark in (1, 2):
        twin = copy.deepcopy(ekf)
        (out,) = twin.update(between, [Association(0, Decision.MATCHED, landmark)]).outcomes
        assert out.mahalanobis_sq is not None
        assert out.innovation_cov is not None
        assert out.mahalanobis_sq < 16.0
        means.append(twin.state)
        covs.append(twin.covariance)
        assert out.innovation is not None
        s_w = out.innovation_cov - r_cov + r_weights
        d2_w = float(out.innovation @ np.linalg.solve(s_w, out.innovation))
        loglik.append(-0.5 * d2_w - 0.5 * np.log(np.linalg.det(s_w)))
    w = np.exp(np.array(loglik) - max(loglik))
    w /= w.sum()
    assert 0.05 < w[0] < 0.95  # a real mixture, not one candidate
    diff = np.array(means) - means[0]
    diff[:, 2] = wrap_angles(diff[:, 2])
    mean = means[0] + w @ diff
    dev = diff - w @ diff
    cov = sum(wk * (ck + np.outer(dk, dk)) for wk, ck, dk in zip(w, covs, dev, strict=True))

    assert ekf.diagnostics()["mixture_updates"] == 0
    report = ekf.update(between)
    assert [o.decision for o in report.outcomes] == [Decision.REJECTED]
    assert ekf.mixture_updates == 1
    assert ekf.diagnostics()["mixture_updates"] == 1
    np.testing.assert_allclose(ekf.state, mean, atol=1e-12)
    np.testing.assert_allclose(ekf.covariance, cov, atol=1e-14)
    np.linalg.cholesky(ekf.covariance)


@pytest.mark.parametrize(
    ("case", "config", "policy_name"),
    [
        ("off by default", TEXTBOOK, "scripted"),
        ("known association: a rejected id is a misread", mixture(), "known"),
        ("candidates farther apart", mixture(ambiguous_radius_m=0.1), ""),
        ("gate reaches too far", mixture(ambiguous_max_extent_m=0.05), ""),
        ("one candidate", mixture(ambiguous_gate_d2=0.5), ""),
    ],
)
def test_mixture_update_is_not_made_outside_its_conditions(
    case: str, config: EkfConfig, policy_name: str
) -> None:
    ekf = _pair_filter(config, policy_name or "scripted", [Association(0, Decision.REJECTED, None)])
    before = _snapshot(ekf)
    ekf.update(_BETWEEN)
    after = _snapshot(ekf)
    assert ekf.mixture_updates == 0, case
    if config.ambiguous == "reject" or policy_name == "known":  # the mixture update is off
        assert "mixture_updates" not in ekf.diagnostics(), case
    assert np.array_equal(before[0], after[0]), case
    assert np.array_equal(before[1], after[1]), case


def test_mixture_update_leaves_out_a_landmark_another_observation_took() -> None:
    """Landmark 1 matched by one observation of the frame, landmark 2 the only candidate left
    for the rejected one: no mixture; the filter is the one given the same decisions."""
    frame = _obs([2.52, 2.52], [0.045, 0.012], [1, 2], stamp_ns=100_000_000)
    decisions = [Association(0, Decision.MATCHED, 1), Association(1, Decision.REJECTED, None)]
    ekf = _pair_filter(mixture(), "scripted", decisions)
    twin = copy.deepcopy(ekf)
    twin.update(frame, decisions)
    ekf.update(frame)
    assert ekf.mixture_updates == 0
    np.testing.assert_array_equal(ekf.state, twin.state)
    np.testing.assert_array_equal(ekf.covariance, twin.covariance)


# --------------------------------------------------------------------------------------------
# bad input: one clear error, state unchanged
# --------------------------------------------------------------------------------------------


def _snapshot(ekf: EkfSlam) -> tuple[FloatArray, FloatArray, list[int], int, int]:
    return (
        ekf.state,
        ekf.covariance,
        list(ekf.landmark_ids),
        len(ekf.trajectory()),
        ekf.estimate().stamp_ns,
    )


def _same(
    a: tuple[FloatArray, FloatArray, list[int], int, int],
    b: tuple[FloatArray, FloatArray, list[int], int, int],
) -> bool:
    return np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2:] == b[2:]


_R = np.diag([0.05**2, 0.02**2])

_BAD_OBSERVATIONS = {
    "nan range": (
        Observations(
            10**9,
            np.array([1.0, np.nan]),
            np.array([0.1, 0.2]),
            np.stack([_R, _R]),
            np.array([4, 7]),
        ),
        "observation 1 is not finite",
    ),
    "nan bearing": (
        Observations(10**9, np.array([1.0]), np.array([np.nan]), _R[None], np.array([4])),
        "observation 0 is not finite",
    ),
    "negative range": (
        Observations(
            10**9,
            np.array([1.0, -0.5]),
            np.array([0.1, 0.2]),
            np.stack([_R, _R]),
            np.array([4, 77]),
        ),
        "range_m of observation 1 is -0.5",
    ),
    "indefinite covariance": (
        Observations(
            10**9,
            np.array([1.0, 2.0]),
            np.array([0.1, 0.2]),
            np.stack([_R, np.array([[0.01, 0.02], [0.02, 0.01]])]),
            np.array([4, 7]),
        ),
        "observation 1: covariance is not positive definite",
    ),
    "asymmetric covariance": (
        Observations(
            10**9,
            np.array([1.0]),
            np.array([0.1]),
            np.array([[[0.01, 0.001], [0.0, 0.01]]]),
            np.array([4]),
        ),
        "observation 0: covariance is not symmetric",
    ),
    "nan covariance": (
        Observations(
            10**9,
            np.array([1.0]),
            np.array([0.1]),
            np.array([[[0.01, 0.0], [0.0, np.nan]]]),
            np.array([4]),
        ),
        "observation 0: covariance is not finite",
    ),
    "wrong covariance shape": (
        Observations(10**9, np.array([1.0, 2.0]), np.array([0.1, 0.2]), _R[None], np.array([4, 7])),
        r"cov must have shape \(2, 2, 2\)",
    ),
}


@pytest.mark.parametrize("case", sorted(_BAD_OBSERVATIONS))
def test_bad_observations_are_rejected_and_leave_the_state_unchanged(case: str) -> None:
    ekf = _populated()
    before = _snapshot(ekf)
    obs, message = _BAD_OBSERVATIONS[case]
    with pytest.raises(EkfInputError, match=message) as info:
        ekf.update(obs)
    assert isinstance(info.value, InputError)
    assert str(10**9) in str(info.value)  # names the stamp of the offending message
    assert _same(before, _snapshot(ekf))
    ekf.update(_obs([1.0], [0.2], [4], stamp_ns=10**9))  # and it still works afterwards
    assert not _same(before, _snapshot(ekf))


_BAD_ASSOCIATIONS = {
    "unknown landmark": ([Association(0, Decision.MATCHED, 99)], "landmark 99"),
    "duplicate new id": ([Association(0, Decision.NEW, 7)], "landmark 7, which already exists"),
    "missing decision": ([], r"no decision for observations \[0\]"),
    "index out of range": ([Association(3, Decision.NEW, None)], "index 3 outside"),
}


@pytest.mark.parametrize("case", sorted(_BAD_ASSOCIATIONS))
def test_bad_associations_are_rejected_and_leave_the_state_unchanged(case: str) -> None:
    ekf = _populated()
    before = _snapshot(ekf)
    assoc, message = _BAD_ASSOCIATIONS[case]
    with pytest.raises(EkfInputError, match=message):
        ekf.update(_obs([1.0], [0.2], stamp_ns=10**9), assoc)
    assert _same(before, _snapshot(ekf))


_BAD_STEPS = {
    "nan delta": (
        OdometryStep(
            10**9,
            10**9 - 10**8,
            Pose2(0.1, float("nan"), 0.0),
            np.eye(3) * 1e-4,
            Pose2(0.0, 0.0, 0.0),
        ),
        "delta is not finite",
    ),
    "nan covariance": (
        OdometryStep(
            10**9,
            10**9 - 10**8,
            Pose2(0.1, 0.0, 0.0),
            np.diag([1e-4, np.nan, 1e-4]),
            Pose2(0.0, 0.0, 0.0),
        ),
        "non-finite",
    ),
    "indefinite covariance": (
        OdometryStep(
            10**9,
            10**9 - 10**8,
            Pose2(0.1, 0.0, 0.0),
            np.diag([1e-4, -1e-3, 1e-4]),
            Pose2(0.0, 0.0, 0.0),
        ),
        "not positive semi-definite",
    ),
    "nan odom pose": (
        OdometryStep(
            10**9,
            10**9 - 10**8,
            Pose2(0.1, 0.0, 0.0),
            np.eye(3) * 1e-4,
            Pose2(float("nan"), 0.0, 0.0),
        ),
        "odom_pose is not finite",
    ),
    "back in time": (
        OdometryStep(10**8, 0, Pose2(0.1, 0.0, 0.0), np.eye(3) * 1e-4, Pose2(0.0, 0.0, 0.0)),
        "older than the filter",
    ),
}


@pytest.mark.parametrize("case", sorted(_BAD_STEPS))
def test_bad_odometry_is_rejected_and_leaves_the_state_unchanged(case: str) -> None:
    ekf = _populated()
    before = _snapshot(ekf)
    step, message = _BAD_STEPS[case]
    with pytest.raises(EkfInputError, match=message):
        ekf.predict(step)
    assert _same(before, _snapshot(ekf))


def test_initial_covariance_must_be_positive_semidefinite() -> None:
    with pytest.raises(EkfInputError, match="initial_cov"):
        EkfSlam(
            TEXTBOOK,
            initial_pose=Pose2.identity(),
            initial_cov=-np.eye(3),
            policy=known_policy(),
        )


# --------------------------------------------------------------------------------------------
# consistency (seeded chi-square tests) and covariance health
# --------------------------------------------------------------------------------------------

_SEEDS = range(30)


@pytest.mark.slow
def test_pose_nees_over_seeds_is_inside_the_95_percent_chi_square_interval() -> None:
    """Average final-pose NEES of N independent runs: N * mean ~ chi2(3N) for a consistent filter
    (Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and Navigation*,
    section 5.4.2).  Known association, exact noise model, 30 s runs; heading error wrapped."""
    nees = []
    all_nis: list[float] = []
    for seed in _SEEDS:
        _, events = synthetic_run(seed, 30.0)
        ekf = make_ekf()
        truth, nis = run_filter(ekf, events)
        est = ekf.estimate()
        nees.append(_nees(_pose_error(truth, est.pose), est.pose_cov))
        all_nis += nis
    n = len(nees)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * n) / n
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)
    # NIS of every update (sequential innovations are independent chi2(2) draws)
    k = len(all_nis)
    lo, hi = chi2.ppf([0.025, 0.975], 2 * k) / k
    assert lo <= np.mean(all_nis) <= hi, (np.mean(all_nis), lo, hi, k)


@pytest.mark.slow
def test_covariance_stays_symmetric_positive_definite_over_30_minutes_of_aggressive_noise() -> None:
    """30 simulated minutes (18 000 predicts, 4 500 updates) with 5x the odometry noise, 10 cm /
    0.05 rad measurement noise and 40 landmarks, some seen rarely, some never."""
    noise = SynthNoise(
        trans_frac=0.15,
        lat_frac=0.05,
        rot_per_m=0.25,
        rot_frac=0.15,
        floor=1e-3,
        range_std_m=0.1,
        bearing_std_rad=0.05,
    )
    rng = np.random.default_rng(7)
    landmarks = rng.uniform([-5.0, -4.0], [5.0, 6.0], size=(40, 2))
    _, events = synthetic_run(
        3, 1800.0, noise=noise, landmarks=landmarks, max_range_m=2.5, obs_every=4
    )
    ekf = make_ekf()
    worst = [math.inf]
    seen: set[int] = set()

    def check(k: int, ev: SynthEvent) -> None:
        if ev.observations is not None and ev.observations.ids is not None:
            seen.update(int(i) for i in ev.observations.ids)
        if k % 1500 == 0:
            p = ekf.covariance
            assert np.array_equal(p, p.T)
            worst[0] = min(worst[0], float(np.linalg.eigvalsh(p)[0]))
            np.linalg.cholesky(p)

    truth, nis = run_filter(ekf, events, check)
    p = ekf.covariance
    assert np.array_equal(p, p.T)
    assert np.all(np.isfinite(p))
    assert float(np.linalg.eigvalsh(p)[0]) > 0.0
    assert worst[0] > 0.0
    assert ekf.landmark_count == len(seen) > 20
    # and the filter is still locked on: final pose error is within its own 3-sigma ellipsoid
    est = ekf.estimate()
    assert _nees(_pose_error(truth, est.pose), est.pose_cov) < chi2.ppf(0.997, 3)
    assert len(nis) > 10_000


# --------------------------------------------------------------------------------------------
# acceptance on the simulator: the front end's pipeline feeding the filter
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimResult:
    ekf: EkfSlam
    truth: Pose2
    odometry: Pose2
    seen_true_ids: frozenset[int]
    nees: float


def run_recording(
    recording: Recording,
    *,
    sensor: str,
    policy: str,
    initial_cov: FloatArray | None = None,
    config: EkfConfig | None = None,
) -> SimResult:
    """Stream a recording through the front end into the filter, in time order: wheel samples
    -> :class:`WheelOdometry` -> predict; fake-sensor samples (``sensor="fake"``) or lidar scans
    through the cylinder detector (``sensor="lidar"``) -> update.  ``seen_true_ids``: the true
    landmarks some observation landed within 0.15 m of (observation placed with the true pose).
    """
    odometry = WheelOdometry(
        recording.robot, WheelNoise(**recording.metadata["wheel_noise"]), recording.initial_pose
    )
    ekf = EkfSlam(
        config or TEXTBOOK,
        initial_pose=recording.initial_pose,
        initial_cov=np.diag([1e-12, 1e-12, 1e-12]) if initial_cov is None else initial_cov,
        policy=make_policy(AssociationConfig(policy=policy)),  # type: ignore[arg-type]
    )
    landmark_noise = RangeBearingNoise(**recording.metadata["landmark_noise"])
    detector = CylinderDetector(DetectorConfig(), recording.robot)
    assert recording.true_landmarks is not None
    true_ids, true_xy = recording.true_landmarks.ids, recording.true_landmarks.positions
    truth = recording.initial_pose
    seen: set[int] = set()
    for sample in recording.samples:
        obs: Observations | None = None
        if isinstance(sample, WheelSample):
            step = odometry.step(sample)
            if step is not None:
                ekf.predict(step)
        elif isinstance(sample, TruthSample):
            truth = sample.pose
        elif isinstance(sample, LandmarkSample) and sensor == "fake":
            obs = observations_from_landmarks(sample, landmark_noise)
        elif isinstance(sample, ScanSample) and sensor == "lidar":
            obs = detector.detect(sample).observations
        if obs is not None and len(obs):
            ekf.update(obs)
            world = truth.apply(obs.points())
            dist = np.hypot(*(world[:, None, :] - true_xy[None, :, :]).transpose(2, 0, 1))
            seen.update(int(true_ids[j]) for j in np.argmin(dist, axis=1)[dist.min(axis=1) < 0.15])
    est = ekf.estimate()
    return SimResult(
        ekf,
        truth,
        odometry.pose,
        frozenset(seen),
        _nees(_pose_error(truth, est.pose), est.pose_cov),
    )


def test_basic_world_fake_sensor_known_association_beats_odometry_tenfold() -> None:
    recording = simulate("basic", seed=0)
    assert recording.metadata["wheel_noise"]["slip_fraction_std"] > 0  # default noise, with slip
    result = run_recording(recording, sensor="fake", policy="known")
    slam_error = result.ekf.pose().distance_to(result.truth)
    odometry_error = result.odometry.distance_to(result.truth)
    assert slam_error <= 0.01
    assert odometry_error >= 10 * slam_error
    assert result.ekf.landmark_count == len(result.seen_true_ids) == 3
    est = result.ekf.estimate()
    for landmark_id, xy in zip(est.landmark_ids, est.landmarks, strict=True):
        (j,) = np.flatnonzero(recording.true_landmarks.ids == landmark_id)  # type: ignore[union-attr]
        assert np.hypot(*(xy - recording.true_landmarks.positions[j])) < 0.02  # type: ignore[union-attr]
    # the map -> odom correction takes the drifting odometry pose onto the SLAM pose
    np.testing.assert_allclose(
        (est.map_to_odom @ result.odometry).as_array(), est.pose.as_array(), atol=1e-9
    )


def test_landmark_field_lidar_mahalanobis_maps_every_seen_cylinder_once() -> None:
    recording = simulate("landmark_field", seed=0)
    result = run_recording(recording, sensor="lidar", policy="mahalanobis")
    est = result.ekf.estimate()
    true = recording.true_landmarks
    assert true is not None
    # every mapped landmark is one true cylinder, no two the same one, none seen is missing
    dist = np.hypot(*(est.landmarks[:, None, :] - true.positions[None, :, :]).transpose(2, 0, 1))
    nearest = np.argmin(dist, axis=1)
    assert np.all(dist.min(axis=1) < 0.05)
    assert len(set(nearest.tolist())) == len(nearest)
    assert {int(true.ids[j]) for j in nearest} == result.seen_true_ids
    assert result.ekf.landmark_count == len(result.seen_true_ids) >= 10
    assert result.ekf.pose().distance_to(result.truth) <= 0.03
    assert result.odometry.distance_to(result.truth) > 0.1


def _sim_nees_interval(
    world: str, seeds: range, duration_s: float, config: EkfConfig | None = None
) -> tuple[float, float, float]:
    nees = [
        run_recording(
            simulate(world, seed=seed, duration_s=duration_s),
            sensor="fake",
            policy="known",
            config=config,
        ).nees
        for seed in seeds
    ]
    n = len(nees)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * n) / n
    return float(np.mean(nees)), float(lo), float(hi)


@pytest.mark.parametrize(
    "jacobians",
    [
        "current",
        # the other linearisations: the same statistic, kept for make slow
        pytest.param("first_estimates", marks=pytest.mark.slow),
        pytest.param("observability_constrained", marks=pytest.mark.slow),
    ],
)
def test_simulated_pose_nees_over_30_seeds_is_inside_the_chi_square_interval(
    jacobians: str,
) -> None:
    """The simulator's slip and sensor noise against the filter's model (front end's noise
    objects): 30 seeds of 20 s in the basic world, fake sensor, known ids, start known exactly;
    the textbook EKF, the first-estimates Jacobian EKF and the observability-constrained EKF."""
    config = EkfConfig(jacobians=jacobians)  # type: ignore[arg-type]
    mean, lo, hi = _sim_nees_interval("basic", range(30), 20.0, config)
    assert lo <= mean <= hi, (mean, lo, hi)


def test_first_estimates_jacobians_keep_the_unobservable_heading_uncertainty() -> None:
    """Range-bearing landmarks never observe a rotation of the whole map about the start, so
    the robot's heading variance cannot fall below the start's (landmarks unknown at first).
    The textbook EKF, linearising each landmark at a different estimate every time, gains that
    information anyway (seen here: below half of it within two minutes); the FEJ-EKF and the
    OC-EKF keep it (Huang, Mourikis & Roumeliotis, IJRR 2010) and are no less accurate."""
    sigma0 = 0.05
    cov0 = np.diag([1e-4, 1e-4, sigma0**2])
    lowest = {}
    error = {}
    for jacobians in ("current", "first_estimates", "observability_constrained"):
        config = EkfConfig(jacobians=jacobians)
        result = run_recording(
            simulate("landmark_field", seed=0, duration_s=120.0),
            sensor="fake",
            policy="known",
            initial_cov=cov0,
            config=config,
        )
        assert result.ekf.landmark_count >= 10
        lowest[jacobians] = min(p.cov[2, 2] for p in result.ekf.trajectory()) / sigma0**2
        error[jacobians] = result.ekf.pose().distance_to(result.truth)
        np.linalg.cholesky(result.ekf.covariance)
    assert lowest["current"] < 0.5, lowest
    for constrained in ("first_estimates", "observability_constrained"):
        assert lowest[constrained] >= 0.999, lowest
        assert error[constrained] <= max(1.5 * error["current"], 0.02), error


@pytest.mark.parametrize("jacobians", ["first_estimates", "observability_constrained"])
def test_a_landmark_created_after_a_match_says_nothing_about_the_global_heading(
    jacobians: str,
) -> None:
    """A frame whose match moves the robot a long way (here 0.44 m after an uncertain step),
    then creates a landmark from the moved pose: observed again right after, the new landmark
    can tell the filter about the short step between the two frames, not about the map's
    global heading.  The FEJ and OC filters keep the heading variance (it was 3x smaller when
    the initialisation Jacobian was taken at the updated position: a linearisation that no
    longer hides the global rotation, EkfConfig.jacobians)."""
    ekf = make_ekf(config=EkfConfig(jacobians=jacobians), cov0=1e-3)  # type: ignore[arg-type]
    ekf.update(_obs([2.0], [0.5], [1]))
    step = Pose2(1.0, 0.0, 0.0)
    ekf.predict(_step(100_000_000, step, step, cov=np.diag([0.25, 0.25, 0.09])))
    before = ekf.pose()
    ekf.update(_obs([1.6, 2.5], [1.2, -0.6], [1, 2], stamp_ns=100_000_000))  # 1 matched, 2 new
    assert ekf.pose().distance_to(before) > 0.4
    heading_var = ekf.covariance[2, 2]
    short = Pose2(0.1, 0.0, 0.0)
    ekf.predict(_step(200_000_000, short, step @ short))
    ekf.update(_obs([2.45], [-0.62], [2], stamp_ns=200_000_000))
    assert ekf.covariance[2, 2] >= heading_var


@pytest.mark.slow
def test_simulated_pose_nees_over_40_long_landmark_field_runs(tmp_path: Path) -> None:
    """The average final pose NEES of 40 runs of 120 s in the landmark field (fake sensor, known
    ids, start known exactly) inside the 95 % band of chi2(3N)/N: a study on a 2-worker
    LocalCluster."""
    study = study_from_mapping(
        {
            "base": {
                "source": {"world": "landmark_field", "duration_s": 120.0},
                "sensor": "fake",
                "association": {"policy": "known"},
                "backends": ["ekf"],
                "batch": False,
                "initial_std": [1e-6, 1e-6, 1e-6],
            },
            "seeds": 40,
        }
    )
    result = run_study(study, tmp_path / "nees", workers=2, progress=False, report=False)
    assert (result.finished, result.failed) == (40, 0)
    nees = [float(r["final_nees"]) for r in read_table(result.table) if r["estimator"] == "ekf"]
    n = len(nees)
    assert n == 40
    lo, hi = chi2.ppf([0.025, 0.975], 3 * n) / n
    assert lo <= float(np.mean(nees)) <= hi, (float(np.mean(nees)), lo, hi)


@pytest.mark.parametrize("policy", ["nearest", "mahalanobis", "jcbb"])
def test_unknown_association_policies_on_the_filters_belief(policy: str) -> None:
    """The front end's policies decide against this filter's belief (``jcbb`` through
    ``joint_hph``): ids stripped from a synthetic 60 s run on a 1 m grid of landmarks."""
    grid = np.array([[x, y] for x in np.arange(-2.5, 3.0, 1.0) for y in np.arange(-1.5, 4.0, 1.0)])
    _, events = synthetic_run(11, 60.0, landmarks=grid)
    # JCBB bounded by its node count only, so that the result does not depend on machine load
    config = AssociationConfig(policy=policy, jcbb_max_time_s=10.0)  # type: ignore[arg-type]
    ekf = make_ekf(policy=make_policy(config))
    seen: set[int] = set()
    truth = Pose2.identity()
    for ev in events:
        if ev.step is not None:
            ekf.predict(ev.step)
        if ev.observations is not None and len(ev.observations):
            o = ev.observations
            assert o.ids is not None
            seen.update(int(i) for i in o.ids)
            ekf.update(Observations(o.stamp_ns, o.range_m, o.bearing_rad, o.cov))
        truth = ev.truth
    est = ekf.estimate()
    dist = np.hypot(*(est.landmarks[:, None, :] - grid[None, :, :]).transpose(2, 0, 1))
    nearest = np.argmin(dist, axis=1)
    assert np.all(dist.min(axis=1) < 0.1)
    assert sorted(nearest.tolist()) == sorted(seen)  # each seen landmark mapped exactly once
    assert list(est.landmark_ids) == list(range(len(seen)))
    assert est.pose.distance_to(truth) < 0.05

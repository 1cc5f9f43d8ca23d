"""The batch smoother's range-scale self-calibration (graph/calibration.py)."""

from __future__ import annotations

import dataclasses
import math

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from twinslam.compare.runner import run
from twinslam.frontend.association import KnownPolicy
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.pipeline import FrontEnd
from twinslam.frontend.types import LandmarkSample
from twinslam.graph.calibration import SCALE_KEY, scaled_error, scaled_factor
from twinslam.graph.slam import GraphConfig, GraphSlam
from twinslam.sim.run import simulate


def _error(pose: gtsam.Pose2, lm: np.ndarray, s: float) -> np.ndarray:
    return scaled_error(pose, lm, s, 0.3, 2.0)[0]


@pytest.mark.parametrize("scale", [0.0, 0.05, -0.03])
def test_jacobians_match_finite_differences_and_scale_zero_is_the_gtsam_factor(
    scale: float,
) -> None:
    pose, lm = gtsam.Pose2(0.4, -0.2, 0.7), np.array([2.1, 1.3])
    e, h_pose, h_lm, h_scale = scaled_error(pose, lm, scale, 0.3, 2.0)
    eps = 1e-6
    num_pose = np.column_stack(
        [
            (_error(pose.retract(eps * d), lm, scale) - _error(pose.retract(-eps * d), lm, scale))
            / (2 * eps)
            for d in np.eye(3)
        ]
    )
    num_lm = np.column_stack(
        [
            (_error(pose, lm + eps * d, scale) - _error(pose, lm - eps * d, scale)) / (2 * eps)
            for d in np.eye(2)
        ]
    )
    num_s = (_error(pose, lm, scale + eps) - _error(pose, lm, scale - eps)) / (2 * eps)
    np.testing.assert_allclose(h_pose, num_pose, atol=1e-7)
    np.testing.assert_allclose(h_lm, num_lm, atol=1e-7)
    np.testing.assert_allclose(h_scale[:, 0], num_s, atol=1e-7)
    # with s = 0 the factor is GTSAM's own range-bearing factor
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.02, 0.05]))
    plain = gtsam.BearingRangeFactor2D(X(0), L(0), gtsam.Rot2(0.3), 2.0, noise)
    values = gtsam.Values()
    values.insert(X(0), pose)
    values.insert(L(0), lm)
    values.insert(SCALE_KEY, np.array([0.0]))
    np.testing.assert_allclose(
        scaled_factor(plain).unwhitenedError(values), plain.unwhitenedError(values), atol=1e-12
    )
    assert math.isfinite(float(e[0]))


def test_the_smoother_recovers_a_camera_that_reads_four_percent_long() -> None:
    """``landmark_field``, fake sensor, every range 4 % long: the calibrated batch finds
    ``s`` within three of its own standard deviations of 0.04 and its map is closer to the
    truth than the uncalibrated one's; without the option nothing is estimated."""
    rec = simulate("landmark_field", seed=1, duration_s=90.0)
    samples = tuple(
        dataclasses.replace(s, range_m=np.asarray(s.range_m) * 1.04)
        if isinstance(s, LandmarkSample)
        else s
        for s in rec.samples
    )
    rec = dataclasses.replace(rec, samples=samples)
    assert rec.true_landmarks is not None
    where = {int(i): k for k, i in enumerate(rec.true_landmarks.ids)}
    cov0 = np.eye(3) * 1e-8

    def smoothed(std: float) -> tuple[float | None, float | None, float]:
        graph = GraphSlam(
            GraphConfig(batch_range_scale_std=std),
            initial_pose=rec.initial_pose,
            initial_cov=cov0,
            policy=KnownPolicy(),
        )
        run(rec, FrontEnd(rec, sensor="fake"), [graph], progress=False, batch=False)
        out = graph.batch()
        est = out.estimate
        ref = rec.true_landmarks.positions[[where[int(i)] for i in est.landmark_ids]]  # type: ignore[union-attr]
        rms = float(np.sqrt(np.mean(np.sum((est.landmarks - ref) ** 2, axis=1))))
        return out.range_scale, out.range_scale_std, rms

    scale, std, calibrated = smoothed(0.05)
    none, none_std, plain = smoothed(0.0)
    assert none is None
    assert none_std is None
    assert scale is not None
    assert std is not None
    assert abs(scale - 0.04) < 3 * std, (scale, std)
    assert std < 0.01
    assert calibrated < 0.5 * plain, (calibrated, plain)
    with pytest.raises(ConfigError, match="batch_range_scale_std"):
        GraphConfig(batch_range_scale_std=-0.1)

"""Measurement noise from the innovations (compare/innovation_noise.py): covariance matching
recovers the noise the data were drawn with, whatever the configured noise says."""

from __future__ import annotations

import numpy as np
import pytest

from twinslam.compare.innovation_noise import InnovationNoise
from twinslam.frontend.landmarks import LandmarkKind
from twinslam.frontend.types import Decision, ObservationOutcome, Observations, UpdateReport


def _frame(rng: np.random.Generator, stamp: int, r_true: np.ndarray, r_conf: np.ndarray):
    """One observation whose innovation is drawn with the true noise, reported with the
    configured one (the state's share ``hph`` is the same in both)."""
    hph = np.array([[4e-4, 1e-5], [1e-5, 2e-5]])
    y = rng.multivariate_normal(np.zeros(2), hph + r_true)
    obs = Observations(
        stamp_ns=stamp,
        range_m=np.array([2.0]),
        bearing_rad=np.array([0.1]),
        cov=r_conf[None],
        kinds=np.array([int(LandmarkKind.CORNER)]),
    )
    outcome = ObservationOutcome(0, Decision.MATCHED, 7, y, hph + r_conf, 1.0)
    return obs, UpdateReport(stamp, (outcome,))


def test_covariance_matching_finds_a_noise_four_times_smaller_than_configured() -> None:
    rng = np.random.default_rng(3)
    r_true = np.diag([0.01**2, 0.004**2])
    r_conf = 4.0 * r_true  # the configured noise is twice the real standard deviation
    noise = InnovationNoise()
    for k in range(20_000):
        noise.add(*_frame(rng, k, r_true, r_conf))
    rejected = ObservationOutcome(0, Decision.REJECTED, None)
    noise.add(_frame(rng, 0, r_true, r_conf)[0], UpdateReport(0, (rejected,)))  # not counted
    ((kind, row),) = noise.summary().items()
    assert kind == "corner"
    assert row["matches"] == 20_000
    assert row["range_std_m"] == pytest.approx(0.01, rel=0.05)
    assert row["configured_range_std_m"] == pytest.approx(0.02)
    assert row["range_ratio"] == pytest.approx(0.25, rel=0.1)
    assert row["bearing_std_rad"] == pytest.approx(0.004, rel=0.05)


def test_a_run_with_the_simulators_own_noise_fits_the_configured_noise() -> None:
    from twinslam.compare.config import config_from_mapping
    from twinslam.compare.evaluation import evaluate
    from twinslam.compare.runner import run_config

    config = config_from_mapping(
        {"source": {"world": "basic", "duration_s": 120.0}, "sensor": "fake", "batch": False}
    )
    metrics = evaluate(run_config(config, progress=False), config.metrics).metrics()
    for name in ("ekf", "graph"):
        row = metrics["estimators"][name]["innovation_noise"]["cylinder"]
        assert row["matches"] > 800
        # the fake sensor draws with the noise the estimators are given
        assert row["range_ratio"] == pytest.approx(1.0, abs=0.15)
        assert row["bearing_ratio"] == pytest.approx(1.0, abs=0.15)
    assert metrics["estimators"]["odometry"]["innovation_noise"] is None

"""Conditioning of a recording (:mod:`twinslam.frontend.conditioning`): a landmark sensor's range
bias and window, and the odometry latency."""

from __future__ import annotations

import numpy as np
import pytest

from twinslam.frontend.conditioning import ConditioningConfig, condition, correct_ranges, prepare
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import LandmarkSample, Recording, Sample, TruthSample, VelocitySample


def _recording() -> Recording:
    samples: list[Sample] = []
    for k in range(10):
        t = k * 100_000_000
        samples.append(VelocitySample(t, 0.2, 0.1))
        samples.append(TruthSample(t + 1, Pose2(0.02 * k, 0.0, 0.0)))
        samples.append(
            LandmarkSample(t + 2, np.array([6, 7]), np.array([2.0, 4.0]), np.array([0.1, -0.3]))
        )
    return Recording("tiny", RobotDescription(), tuple(samples))


def test_range_correction_inverts_the_bias_model() -> None:
    cfg = ConditioningConfig(
        range_scale_bias=0.02, range_scale_bias_per_rad2=-0.5, max_abs_bearing_rad=0.8
    )
    r_meas = np.array([1.0, 3.0, 6.0])
    b = np.array([0.0, 0.3, -0.5])
    r_true = correct_ranges(r_meas, b, cfg)
    # the model: r_meas - r_true = r_meas (k0 + k2 b^2)
    assert r_meas - r_true == pytest.approx(r_meas * (0.02 - 0.5 * b * b))
    assert r_true[0] == pytest.approx(0.98)
    assert r_true[2] == pytest.approx(6.0 * (1 - 0.02 + 0.5 * 0.25))


def test_condition_drops_outside_the_window() -> None:
    cfg = ConditioningConfig(max_abs_bearing_rad=0.6, min_range_m=0.5, max_range_m=8.0)
    s = LandmarkSample(
        5, np.array([6, 7, 8, 9]), np.array([2.0, 0.2, 9.0, 3.0]), np.array([0.1, 0.0, 0.0, 0.7])
    )
    kept, dropped = condition(s, cfg)
    assert dropped == 3
    assert kept is not None
    assert kept.ids is not None
    assert kept.ids.tolist() == [6]
    none, dropped_all = condition(LandmarkSample(5, None, np.array([0.1]), np.array([0.0])), cfg)
    assert none is None
    assert dropped_all == 1


def test_prepare_applies_the_range_correction_to_every_sample() -> None:
    rec = _recording()
    out = prepare(rec, ConditioningConfig(range_scale_bias=0.1))
    before = [s.range_m.tolist() for s in rec.of_type(LandmarkSample)]
    after = [s.range_m.tolist() for s in out.of_type(LandmarkSample)]
    assert np.array(after) == pytest.approx(0.9 * np.array(before))
    assert out.metadata["counts"]["prefilter_dropped"] == 0
    assert len(out.of_type(VelocitySample)) == len(rec.of_type(VelocitySample))


def test_prepare_restamps_odometry_by_the_latency() -> None:
    rec = _recording()
    out = prepare(rec, ConditioningConfig(odometry_latency_s=0.2))
    before = [s.stamp_ns for s in rec.of_type(VelocitySample)]
    after = [s.stamp_ns for s in out.of_type(VelocitySample)]
    assert after == [t + 200_000_000 for t in before]
    stamps = [s.stamp_ns for s in out.samples]
    assert stamps == sorted(stamps)
    assert [s.stamp_ns for s in out.of_type(TruthSample)] == [
        s.stamp_ns for s in rec.of_type(TruthSample)
    ]


def test_the_defaults_leave_a_recording_untouched() -> None:
    rec = _recording()
    assert ConditioningConfig().identity
    assert prepare(rec, ConditioningConfig()) is rec


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("odometry_latency_s", -0.1, "odometry_latency_s"),
        ("odometry_latency_s", 3.0, "odometry_latency_s"),
        ("range_scale_bias", float("nan"), "range_scale_bias"),
        ("max_abs_bearing_rad", 0.0, "max_abs_bearing_rad"),
        ("min_range_m", 2000.0, "min_range_m < max_range_m"),
    ],
)
def test_bad_options_name_the_field(field: str, value: float, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        ConditioningConfig(**{field: value})
    with pytest.raises(ConfigError, match="correction factor"):
        ConditioningConfig(range_scale_bias_per_rad2=-2.0, max_abs_bearing_rad=1.0)

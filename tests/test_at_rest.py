"""The at-rest rule: a robot that stands still hands on one sighting, not its repeats."""

from __future__ import annotations

import math

import pytest

from twinslam.compare.config import RunConfig, config_from_mapping
from twinslam.frontend.at_rest import AtRestConfig, AtRestGate
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.pipeline import FrontEnd
from twinslam.frontend.se2 import Pose2, wrap_angle
from twinslam.frontend.types import LandmarkSample, TruthSample, WheelSample
from twinslam.sim.run import simulate


def test_gate_uses_the_first_sample_and_then_only_after_motion() -> None:
    gate = AtRestGate(AtRestConfig(skip=True, distance_m=0.01, rotation_rad=0.02))
    assert gate.use()  # no odometry yet: nothing to compare with
    gate.moved(Pose2(0.0, 0.0, 0.0))
    assert gate.use()
    gate.moved(Pose2(0.006, 0.0, 0.01))
    assert not gate.use()  # 6 mm and 10 mrad: below both thresholds
    gate.moved(Pose2(0.011, 0.0, 0.01))
    assert gate.use()  # 11 mm from the last used pose
    gate.moved(Pose2(0.011, 0.0, 0.04))
    assert gate.use()  # turned 30 mrad on the spot
    gate.moved(Pose2(0.011, 0.0, 0.04 + 2 * math.pi - 0.005))
    assert not gate.use()  # the heading difference is wrapped
    assert gate.skipped == 2


def test_gate_off_uses_everything() -> None:
    gate = AtRestGate(AtRestConfig())
    gate.moved(Pose2(0.0, 0.0, 0.0))
    assert gate.use()
    assert gate.use()
    assert gate.skipped == 0


@pytest.mark.parametrize("field", ["distance_m", "rotation_rad"])
def test_thresholds_must_be_positive(field: str) -> None:
    with pytest.raises(ConfigError, match=f"at_rest.*{field}"):
        AtRestConfig(skip=True, **{field: 0.0})


def _sightings_used(skip: bool) -> tuple[list[float], list[float], int]:
    """The truth speed at each fake-sensor sample of landmark_field seed 3 whose observations
    the front end used and at each it left out, and the gate's count; the speed is
    ``|v| [m/s] + |omega| [rad/s]`` (the robot turns on the spot at some waypoints)."""
    rec = simulate("landmark_field", 3)
    fe = FrontEnd(rec, sensor="fake", at_rest=AtRestConfig(skip=skip))
    used: list[float] = []
    left: list[float] = []
    prev: TruthSample | None = None
    speed = 0.0
    for s in rec.samples:
        if isinstance(s, TruthSample):
            if prev is not None and s.stamp_ns > prev.stamp_ns:
                dt = (s.stamp_ns - prev.stamp_ns) * 1e-9
                step = math.hypot(s.pose.x - prev.pose.x, s.pose.y - prev.pose.y)
                speed = (step + abs(wrap_angle(s.pose.theta - prev.pose.theta))) / dt
            prev = s
        elif isinstance(s, WheelSample):
            fe.odometry(s)
        elif isinstance(s, LandmarkSample):
            (used if fe.observations(s) is not None else left).append(speed)
    return used, left, fe.at_rest.skipped


def test_a_robot_at_rest_hands_on_one_sighting() -> None:
    """landmark_field's robot stands still after its last waypoint (about 8 s): with the rule
    its sightings there but the first are left out, and none while it drives."""
    used, left, skipped = _sightings_used(skip=True)
    assert skipped == len(left) >= 30
    assert max(left) < 1e-3  # every sample left out was taken at rest
    assert sum(1 for s in used if s < 1e-3) <= 2  # of those at rest, the first is used
    used_all, left_none, _ = _sightings_used(skip=False)
    assert not left_none
    assert len(used_all) == len(used) + len(left)


def test_the_run_config_carries_it() -> None:
    config = config_from_mapping({"at_rest": {"skip": True, "distance_m": 0.02}}, where="test")
    assert config.at_rest == AtRestConfig(skip=True, distance_m=0.02)
    assert RunConfig().at_rest.skip is False

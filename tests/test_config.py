"""Typed configuration from ROS 2 parameter-style YAML: round trips and field-named errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pytest

from twinslam.frontend.config import build, dump_parameters, load_parameters, to_dict
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.noise import RangeBearingNoise, WheelNoise
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2


@dataclass(frozen=True)
class Inner:
    gate: float = 4.0
    policy: Literal["known", "nearest"] = "known"


@dataclass(frozen=True)
class Outer:
    name: str = "run"
    seed: int = 0
    start: Pose2 = field(default_factory=Pose2.identity)
    radii_m: tuple[float, ...] = (0.038,)
    inner: Inner = field(default_factory=Inner)
    robot: RobotDescription = field(default_factory=RobotDescription)
    wheel: WheelNoise = field(default_factory=WheelNoise)
    out: str | None = None


def test_defaults_and_overrides() -> None:
    cfg = build(Outer, {"seed": 3, "start": [1, 2, 0.5], "inner": {"gate": 9}})
    assert cfg.seed == 3
    assert cfg.start == Pose2(1.0, 2.0, 0.5)
    assert cfg.inner == Inner(gate=9.0)
    assert cfg.robot == RobotDescription()


def test_round_trip_through_yaml(tmp_path: Path) -> None:
    values = {"name": "x", "radii_m": [0.1, 0.2], "out": "dir", "inner": {"policy": "nearest"}}
    cfg = build(Outer, values)
    path = tmp_path / "params.yaml"
    path.write_text(dump_parameters("twinslam", to_dict(cfg)))
    again = build(Outer, load_parameters(path, "twinslam"))
    assert again == cfg


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"seed": "three"}, "seed: expected an integer"),
        ({"inner": {"gate": "wide"}}, "inner.gate: expected a number"),
        ({"inner": {"policy": "jcbb"}}, "inner.policy: 'jcbb' is not one of"),
        ({"inner": {"gates": 1}}, "unknown parameter inner.gates"),
        ({"start": [1, 2]}, "start: expected a pose"),
        ({"robot": {"track_width_m": 0.0}}, "robot: DiffDrive.track_width_m must be a positive"),
        ({"wheel": {"slip_fraction_std": -1}}, "wheel: WheelNoise.slip_fraction_std"),
        ({"radii_m": 0.1}, "radii_m: expected a list"),
    ],
)
def test_errors_name_the_field(values: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(".", r"\.")):
        build(Outer, values)


def test_malformed_yaml_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("twinslam:\n  ros__parameters:\n    seed: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: malformed YAML at line"):
        load_parameters(path)


def test_missing_file_and_wrong_layout(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_parameters(tmp_path / "absent.yaml")
    path = tmp_path / "flat.yaml"
    path.write_text("seed: 1\n")
    with pytest.raises(ConfigError, match="has no 'ros__parameters'"):
        load_parameters(path)


def test_noise_models_validate() -> None:
    with pytest.raises(ConfigError, match="bearing_std_rad"):
        RangeBearingNoise(bearing_std_rad=0.0)
    noise = RangeBearingNoise(range_std_m=0.01, bearing_std_rad=0.02, range_std_per_m=0.01)
    assert noise.sigmas(2.0) == pytest.approx((0.03, 0.02))
    covs = noise.covs(np.array([0.0, 2.0]))
    assert covs[1] == pytest.approx(np.diag([0.03**2, 0.02**2]))

"""Known association for detected landmarks in simulation (compare/truth_labels.py): each
detection gets the id of the true landmark it came from, so that a lidar run can be judged with
known and with unknown association on the same detections."""

from __future__ import annotations

import numpy as np
import pytest

from twinslam.compare.config import RunConfig, SourceConfig, config_from_mapping
from twinslam.compare.evaluation import evaluate
from twinslam.compare.runner import run_config
from twinslam.compare.truth_labels import TruthLabels
from twinslam.frontend.association.config import AssociationConfig
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.landmarks import LandmarkKind, TrueLandmarks
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import Observations, Recording, TruthSample

S = 1_000_000_000


def _recording(with_truth: bool = True, with_map: bool = True) -> Recording:
    truth = tuple(TruthSample(k * S, Pose2(float(k), 0.0, np.pi / 2)) for k in range(3))
    true_map = TrueLandmarks(
        np.array([7, 8, 9]),
        np.array([[1.0, 2.0], [2.0, 2.0], [1.0, 3.0]]),
        np.array([0.05, 0.05, 0.0]),
        np.array([LandmarkKind.CYLINDER.value, LandmarkKind.CYLINDER.value,
                  LandmarkKind.CORNER.value]),
    )
    return Recording(
        "tiny",
        RobotDescription(),
        truth if with_truth else (),
        true_landmarks=true_map if with_map else None,
    )


def _obs(points_base: list[tuple[float, float]], kinds: list[int], stamp_ns: int) -> Observations:
    p = np.array(points_base, dtype=np.float64)
    k = len(p)
    return Observations(
        stamp_ns,
        np.hypot(p[:, 0], p[:, 1]),
        np.arctan2(p[:, 1], p[:, 0]),
        np.tile(np.diag([1e-4, 1e-4]), (k, 1, 1)),
        kinds=np.array(kinds, dtype=np.int64),
    )


def test_each_detection_gets_the_id_of_its_true_landmark_of_the_same_kind() -> None:
    labels = TruthLabels(_recording(), gate_m=0.3)
    cyl, corner = LandmarkKind.CYLINDER.value, LandmarkKind.CORNER.value
    # at t = 1 s the robot is at (1, 0) facing +y: base (x, y) is map (1 - y, x)
    obs = _obs(
        [
            (2.02, 0.0),   # map (1.00, 2.02): cylinder 7
            (2.0, -1.1),   # map (2.10, 2.00): cylinder 8, 0.10 m off
            (2.0, -0.95),  # map (1.95, 2.00): cylinder 8 again, nearer: this one is kept
            (3.0, 0.0),    # map (1.00, 3.00): a cylinder where only a corner stands: dropped
            (3.0, 0.01),   # map (0.99, 3.00): the corner 9
            (0.5, 0.5),    # map (0.50, 0.50): near nothing: dropped
        ],
        [cyl, cyl, cyl, cyl, corner, cyl],
        1 * S,
    )
    out = labels.label(obs)
    assert out.ids is not None
    assert out.ids.tolist() == [7, 8, 9]
    np.testing.assert_allclose(out.range_m, obs.range_m[[0, 2, 4]])
    assert out.kind_array().tolist() == [cyl, cyl, corner]
    assert (labels.labelled, labels.dropped) == (3, 3)


def test_the_pose_between_truth_stamps_is_interpolated() -> None:
    labels = TruthLabels(_recording(), gate_m=0.05)
    # at t = 1.5 s the robot is at (1.5, 0): cylinder 8 at (2, 2) is base (2, -0.5)
    out = labels.label(_obs([(2.0, -0.5)], [LandmarkKind.CYLINDER.value], 3 * S // 2))
    assert out.ids is not None
    assert out.ids.tolist() == [8]


@pytest.mark.parametrize(
    ("truth", "true_map", "missing"),
    [(False, True, "true poses"), (True, False, "true map"), (False, False, "both")],
)
def test_a_source_without_truth_or_map_is_refused(
    truth: bool, true_map: bool, missing: str
) -> None:
    with pytest.raises(ConfigError, match=missing):
        TruthLabels(_recording(truth, true_map), gate_m=0.3)


def test_observations_outside_the_truth_are_refused() -> None:
    labels = TruthLabels(_recording(), gate_m=0.3)
    with pytest.raises(ConfigError, match="outside the ground truth"):
        labels.label(_obs([(1.0, 0.0)], [LandmarkKind.CYLINDER.value], 5 * S))


def test_known_association_with_the_lidar_in_simulation_maps_each_cylinder_once() -> None:
    config = config_from_mapping(
        {
            "source": {"world": "landmark_field", "duration_s": 20.0},
            "sensor": "lidar",
            "association": {"policy": "known"},
            "backends": ["ekf", "graph"],
            "batch": False,
        }
    )
    result = run_config(config, progress=False)
    assert any("labelled from the ground truth" in n for n in result.notes)
    ev = evaluate(result)
    for name in ("ekf", "graph"):
        m = ev.estimators[name].map
        assert m is not None
        assert m.estimated >= 5
        assert (m.duplicates, m.spurious) == (0, 0)
        assert m.matched == m.estimated
        assert m.rmse_m is not None
        assert m.rmse_m < 0.02


def test_known_association_with_the_lidar_needs_a_simulated_world() -> None:
    with pytest.raises(ConfigError, match="only in simulation"):
        RunConfig(
            source=SourceConfig(bag="x.mcap"),
            sensor="lidar",
            association=AssociationConfig(policy="known"),
        )

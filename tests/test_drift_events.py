"""What the report marks and tabulates about drift (compare/drift_events.py,
compare/drift_table.py): re-sightings after a gap, landmark-free stretches and the correction at
each loop closure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from twinslam.compare.drift_table import drift_table, first_sightings, resightings
from twinslam.compare.metrics import Alignment, TrajectoryErrors
from twinslam.frontend.types import Decision, ObservationOutcome, UpdateReport

S = 1_000_000_000


def _report(t_s: float, *ids: int, decision: Decision = Decision.MATCHED) -> UpdateReport:
    return UpdateReport(
        round(t_s * S), tuple(ObservationOutcome(i, decision, lid) for i, lid in enumerate(ids))
    )


def test_a_landmark_matched_after_the_gap_is_a_resighting_and_a_rejection_is_not() -> None:
    reports = [
        _report(0.0, 1, 2),
        _report(5.0, 1),
        _report(14.0, 2),  # 14 s after its last match
        _report(16.0, 1, decision=Decision.REJECTED),  # not a sighting
        _report(17.0, 1),  # 12 s after its last match
        _report(20.0, 1, 2),  # too soon for either
    ]
    assert resightings(reports, start_ns=0, gap_s=10.0) == [(14.0, 2), (17.0, 1)]
    assert resightings(reports, start_ns=2 * S, gap_s=13.0) == [(12.0, 2)]


def test_first_sightings_are_the_creations() -> None:
    reports = [
        _report(1.0, 4, decision=Decision.NEW),
        _report(2.0, 4),
        _report(3.0, 5, 4, decision=Decision.NEW),
        _report(4.0, 6, decision=Decision.REJECTED),
    ]
    assert first_sightings(reports, start_ns=S) == [(0.0, 4), (2.0, 5), (2.0, 4)]


def _online(times: np.ndarray, error: np.ndarray, nees: np.ndarray) -> TrajectoryErrors:
    """Online trajectory errors along x only, the robot driving at 0.2 m/s."""
    xyt = np.zeros((len(times), 3))
    xyt[:, 0] = error
    return TrajectoryErrors(
        alignment=Alignment.NONE,
        stamps_s=times,
        error_xyt=xyt,
        sigma_xyt=np.full((len(times), 3), 0.1),
        distance_m=0.2 * times,
        nees=nees,
        ate_rmse_m=None,
        rpe_m_per_m=None,
        rpe_m_per_s=None,
        final_position_error_m=None,
        final_heading_error_rad=None,
        path_length_m=float(0.2 * times[-1]),
    )


def test_the_drift_table_measures_growth_between_sightings_and_the_loop_closure() -> None:
    # landmark 1 matched every second for 0-10 s, nothing 10-30 s, landmark 1 again at 30 s
    reports = [_report(float(t), 1) for t in range(11)] + [_report(30.0, 1), _report(31.0, 1)]
    times = np.arange(0.0, 32.0, 1.0)
    # the error grows by 1 cm per second (5 cm per metre at 0.2 m/s) while nothing is seen,
    # and the closure at 30 s brings it back to 1 cm
    error = np.where(times <= 10, 0.01, 0.01 + 0.01 * (times - 10))
    error[times >= 30] = 0.01
    nees = np.where((times > 10) & (times < 30), 4.0, 2.0)
    table = drift_table(
        reports, _online(times, error, nees), 0, landmark_free_s=5.0, resighting_gap_s=10.0
    )
    assert table is not None
    (stretch,) = table.stretches
    assert (stretch.start_s, stretch.end_s) == (10.0, 30.0)
    assert stretch.distance_m == pytest.approx(0.2 * 19)  # to the last pose before the match
    assert stretch.growth_per_m == pytest.approx(0.19 / 3.8)
    assert stretch.nees_mean == pytest.approx(4.0)
    (closure,) = table.closures
    assert closure.time_s == 30.0
    assert closure.landmarks == (1,)
    assert closure.correction_m == pytest.approx(0.20 - 0.01)
    summary = table.summary()
    assert summary["loop_closures"] == 1
    assert summary["growth_per_m_median"] == pytest.approx(0.05)
    assert summary["nees_mean_landmark_free"] == pytest.approx(4.0)


def test_short_gaps_are_not_stretches_and_dead_reckoning_has_no_drift_table() -> None:
    reports = [_report(float(t), 1) for t in np.arange(0.0, 20.0, 2.0)]
    times = np.arange(0.0, 20.0, 1.0)
    online = _online(times, np.full(len(times), 0.01), np.full(len(times), 3.0))
    # the last stretch (18 s to the end at 19 s) is shorter than 5 s too
    table = drift_table(reports, online, 0, landmark_free_s=5.0, resighting_gap_s=10.0)
    assert table is not None
    assert table.stretches == ()
    assert table.closures == ()
    assert drift_table([], online, 0, landmark_free_s=5.0, resighting_gap_s=10.0) is None
    assert drift_table(reports, None, 0, landmark_free_s=5.0, resighting_gap_s=10.0) is None


def test_a_drift_world_run_tabulates_its_landmark_free_stretches(tmp_path: Path) -> None:
    from twinslam.compare.config import config_from_mapping
    from twinslam.compare.report_html import write_html
    from twinslam.compare.results import execute

    config = config_from_mapping(
        {
            "source": {"world": "sparse_hall", "duration_s": 100.0},
            "sensor": "fake",
            "association": {"policy": "known"},
            "backends": ["ekf", "graph"],
            "batch": False,
            "seed": 0,
        }
    )
    folder, evaluation = execute(config, tmp_path / "out", figures=False)
    metrics = json.loads((folder.path / "metrics.json").read_text())
    for name in ("ekf", "graph"):
        drift = metrics["estimators"][name]["drift"]
        # the top-left corner of the hall is a landmark-free stretch of the first lap
        assert drift["landmark_free_stretches"] >= 1
        assert drift["landmark_free_m"] > 1.0
        assert all(s["end_s"] - s["start_s"] >= 5.0 for s in drift["stretches"])
        assert drift["nees_mean_landmark_free"] > 0
        # the online estimates cover the stretch: kept from predictions while nothing is seen
        online = evaluation.estimators[name].online
        assert online is not None
        assert np.max(np.diff(online.stamps_s)) < 2.0
    html = write_html(evaluation, tmp_path, []).read_text()
    assert "<h2>Drift: landmark-free stretches" in html

"""The consistency monitor (frontend/consistency.py) and what the EKF does when it is lost
(ekf/lost.py): seeded chi-square streams, an injected inconsistent stretch, the inflation's
algebra, the joint test, and a simulated run whose EKF is shoved."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from twinslam.compare.config import config_from_mapping
from twinslam.compare.results import execute
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.lost import LostConfig, LostFilter
from twinslam.frontend.consistency import ConsistencyConfig, ConsistencyMonitor
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.types import Association, Decision, ObservationOutcome, Observations

PERIOD_NS = 250_000_000  # four batches a second, as a camera seeing landmarks


def _feed(
    monitor: ConsistencyMonitor, rng: np.random.Generator, seconds: float, scale: float = 1.0
) -> None:
    """``seconds`` of batches of 1-3 chi-square(2) NIS values times ``scale``, after the last."""
    t = getattr(monitor, "_test_clock", 0)
    for _ in range(int(seconds * 1e9 / PERIOD_NS)):
        t += PERIOD_NS
        values = scale * rng.chisquare(2, int(rng.integers(1, 4)))
        monitor.add(t, [(float(v), 2) for v in values])
    monitor._test_clock = t  # type: ignore[attr-defined]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_consistent_stream_opens_no_episode(seed: int) -> None:
    config = ConsistencyConfig()
    monitor = ConsistencyMonitor(config)
    _feed(monitor, np.random.default_rng(seed), 1000.0)
    record = monitor.record()
    assert record.tests > 3900
    assert record.episodes == ()
    assert record.above == 0
    # every window holds >= min_updates of 2 dof, and upper(D) / D falls with D
    smallest = 2 * config.min_updates
    bound = chi2.ppf(0.5 * (1 + config.confidence), smallest) / smallest
    assert record.max_ratio is not None
    assert 1.0 < record.max_ratio < bound


def test_an_inconsistent_stretch_opens_one_episode_and_it_closes_after() -> None:
    config = ConsistencyConfig()
    monitor = ConsistencyMonitor(config)
    rng = np.random.default_rng(7)
    _feed(monitor, rng, 100.0)
    _feed(monitor, rng, 30.0, scale=4.0)  # innovations twice as large as S admits
    assert monitor.episode is not None
    _feed(monitor, rng, 100.0)
    (episode,) = monitor.episodes
    start_s, end_s = episode.start_ns / 1e9, episode.as_dict(0)["end_s"]
    assert 100.0 < start_s < 105.0  # within the first seconds of the stretch
    assert isinstance(end_s, float)
    assert 130.0 < end_s < 130.0 + config.window_s + 1.0
    assert episode.trigger.above
    assert episode.peak_ratio > 2.0
    assert monitor.episode is None


def test_the_band_is_the_chi_square_of_the_summed_dof() -> None:
    config = ConsistencyConfig(window_s=5.0, min_updates=3, confidence=0.99)
    monitor = ConsistencyMonitor(config)
    assert monitor.add(1_000_000_000, [(1.0, 2), (2.0, 2)]) is None  # two updates: no test
    test = monitor.add(2_000_000_000, [(3.0, 2), (10.0, 1)])
    assert test is not None
    assert test.total == pytest.approx(16.0)
    assert test.dof == 7
    assert test.count == 4
    assert test.lower == pytest.approx(chi2.ppf(0.005, 7))
    assert test.upper == pytest.approx(chi2.ppf(0.995, 7))
    # 5 s later the first batch has left the window
    test = monitor.add(6_500_000_000, [(0.5, 2)])
    assert test is not None
    assert test.total == pytest.approx(13.5)
    assert test.dof == 5


@pytest.mark.parametrize(
    ("field", "value"),
    [("window_s", 0.0), ("min_updates", 0), ("confidence", 1.0), ("confidence", 0.0)],
)
def test_bad_monitor_settings_are_refused(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        ConsistencyConfig(**{field: value})  # type: ignore[arg-type]


def test_bad_action_settings_are_refused() -> None:
    with pytest.raises(ConfigError, match="max_inflation"):
        LostConfig(max_inflation=0.5)
    with pytest.raises(ConfigError, match="joint_confidence"):
        LostConfig(joint_confidence=1.0)


def _state() -> StateGaussian:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(7, 7))
    p = a @ a.T + 0.1 * np.eye(7)
    st = StateGaussian(np.zeros(3), p[:3, :3], capacity=4, growth_factor=2.0)
    st.append_landmark(np.array([2.0, 0.0]), p[3:5, :3], p[3:5, 3:5])
    cross = np.hstack([p[5:7, :5]])
    st.append_landmark(np.array([0.0, 3.0]), cross, p[5:7, 5:7])
    return st


def test_inflation_adds_process_noise_to_the_robot_alone() -> None:
    st = _state()
    before = st.dense()
    st.inflate_robot(3.0)
    after = st.dense()
    expected = before.copy()
    expected[:3, :3] *= 3.0
    np.testing.assert_allclose(after, expected, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(after).min() > 0.0  # P + diag(2 P_rr, 0) stays definite


def _observations(true_pose: np.ndarray, landmarks: np.ndarray, stamp_ns: int) -> Observations:
    d = landmarks - true_pose[:2]
    r = np.hypot(d[:, 0], d[:, 1])
    b = np.arctan2(d[:, 1], d[:, 0]) - true_pose[2]
    cov = np.tile(np.diag([0.01**2, 0.01**2]), (len(r), 1, 1))
    return Observations(stamp_ns, r, b, cov)


def _lost_filter(actions: bool = True) -> tuple[LostFilter, StateGaussian]:
    st = StateGaussian(np.zeros(3), np.diag([1e-4, 1e-4, 1e-5]), capacity=4, growth_factor=2.0)
    for x, y in ((2.0, 0.0), (0.0, 3.0), (-2.0, 1.0)):
        st.append_landmark(np.array([x, y]), np.zeros((2, st.dim)), np.diag([1e-4, 1e-4]))
    config = ConsistencyConfig(window_s=10.0, min_updates=5)
    lost = LostFilter(config, LostConfig(actions=actions), st)
    # a window of innovations ten times too large opens an episode and inflates
    outcomes = [ObservationOutcome(i, Decision.MATCHED, i, None, None, 20.0) for i in range(6)]
    lost.observe(1_000_000_000, outcomes)
    return lost, st


def test_an_episode_inflates_withholds_new_landmarks_and_tests_matches_jointly() -> None:
    lost, st = _lost_filter()
    assert lost.lost
    assert st.robot_block()[0, 0] == pytest.approx(1e-3)  # k = mean NIS / dof = 10
    landmarks = st.mean[3:].reshape(-1, 2)
    index_of = {0: 0, 1: 1, 2: 2}
    plan = [
        Association(0, Decision.MATCHED, 0, 1.0),
        Association(1, Decision.MATCHED, 1, 1.0),
        Association(2, Decision.NEW, None, 200.0),
    ]
    # seen from where the filter believes it is: jointly compatible, applied as it is
    obs = _observations(np.zeros(3), np.vstack([landmarks[:2], [[5.0, 5.0]]]), 2_000_000_000)
    out = lost.screen(obs, plan, index_of)
    assert [a.decision for a in out] == [Decision.MATCHED, Decision.MATCHED, Decision.REJECTED]
    # seen from 0.3 m away: not compatible as it is; re-localised by an inflation
    off = np.array([0.3, 0.0, 0.0])
    obs = _observations(off, np.vstack([landmarks[:2], [[5.0, 5.0]]]), 2_250_000_000)
    before = st.robot_block()[0, 0]
    out = lost.screen(obs, plan, index_of)
    assert [a.decision for a in out][:2] == [Decision.MATCHED, Decision.MATCHED]
    assert st.robot_block()[0, 0] > before
    # matched to the wrong landmarks (swapped): no inflation makes them jointly compatible
    swapped = [
        Association(0, Decision.MATCHED, 1, 1.0),
        Association(1, Decision.MATCHED, 0, 1.0),
    ]
    obs = _observations(np.zeros(3), landmarks[:2], 2_500_000_000)
    out = lost.screen(obs, swapped, index_of)
    assert [a.decision for a in out] == [Decision.REJECTED, Decision.REJECTED]
    episode = lost.record().episodes[0]
    assert episode.actions == {
        "inflations": 1,
        "landmarks_withheld": 2,
        "joint_passed": 1,
        "relocalisations": 1,
        "batches_refused": 1,
    }


def test_without_actions_the_monitor_only_reports() -> None:
    lost, st = _lost_filter(actions=False)
    assert not lost.lost
    assert st.robot_block()[0, 0] == pytest.approx(1e-4)
    plan = [Association(0, Decision.NEW, None, 200.0)]
    obs = _observations(np.zeros(3), np.array([[5.0, 5.0]]), 2_000_000_000)
    assert lost.screen(obs, plan, {}) == plan
    assert len(lost.record().episodes) == 1


def test_a_shoved_robot_reports_episodes_and_maps_nothing_during_them(tmp_path: Path) -> None:
    """The hall with unmodelled events: the EKF is shoved at 30 s; its monitor opens an episode,
    which metrics.json holds with its actions, and no landmark is created inside one."""
    config = config_from_mapping(
        {
            "source": {"world": "hall_events", "duration_s": 60.0},
            "association": {"policy": "known"},
            "backends": ["ekf"],
            "batch": False,
        }
    )
    out = tmp_path / "out"
    _, evaluation = execute(config, out, progress=False)
    ekf = json.loads((out / "metrics.json").read_text())["estimators"]["ekf"]
    assert ekf["consistency"]["statistic"] == "nis"
    assert ekf["consistency"]["episodes"] == len(ekf["episodes"]) >= 1
    first = ekf["episodes"][0]
    assert 30.0 <= first["start_s"] <= 40.0
    assert first["trigger_sum"] > first["trigger_upper"]
    assert first["actions"]["inflations"] >= 1
    saved = (out / "config.yaml").read_text()
    assert "consistency:" in saved
    assert "lost:" in saved
    run = evaluation.run
    record = run.estimators["ekf"].consistency
    assert record is not None
    created = [
        r.stamp_ns
        for r in run.estimators["ekf"].reports
        for o in r.outcomes
        if o.decision is Decision.NEW
    ]
    assert created  # the map is built outside the episodes
    end_ns = run.truth[-1].stamp_ns
    for episode in record.episodes:
        stop = episode.end_ns if episode.end_ns is not None else end_ns
        assert not [t for t in created if episode.start_ns < t <= stop]

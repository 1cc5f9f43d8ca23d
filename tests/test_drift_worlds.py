"""The drift worlds (landmark-free stretches, close passes, revisits, driven without collision)
and the simulator's unmodelled events (slip patches, displacements, collisions)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twinslam.frontend.errors import ConfigError
from twinslam.frontend.se2 import Pose2
from twinslam.sim.command_config import CommandConfig, ConstantTwist
from twinslam.sim.events import Displacements, EventsConfig, SlipPatches
from twinslam.sim.robot import simulate_motion
from twinslam.sim.run import simulate
from twinslam.sim.scenario import Scenario, SimNoise, load_scenario, scenario_to_yaml

DRIFT_WORLDS = ("sparse_hall", "figure_eight", "hall_events")


@pytest.mark.parametrize("name", DRIFT_WORLDS)
def test_drift_world_is_driven_without_collision_with_gaps_close_passes_and_revisits(
    name: str,
) -> None:
    sc = load_scenario(name)
    motion = simulate_motion(sc, np.random.default_rng(0))
    assert motion.collisions == 0
    xy = np.column_stack([motion.x, motion.y])[::20]  # 10 Hz
    step = np.r_[0.0, np.hypot(*np.diff(xy, axis=0).T)]
    travelled = np.cumsum(step)
    # every waypoint lap is driven before the run ends
    assert float(np.hypot(motion.x[-1] - sc.start.x, motion.y[-1] - sc.start.y)) < 0.15
    centres = sc.world.cylinders.centers()
    dist = np.hypot(*(xy[:, None, :] - centres[None]).transpose(2, 0, 1))
    seen = dist <= sc.landmark_sensor.max_range_m
    # stretches without any landmark in range, of at least 2 m
    blind = ~seen.any(axis=1)
    edges = np.flatnonzero(np.diff(np.r_[0, blind.astype(int), 0]))
    lengths = [travelled[min(b, len(xy) - 1)] - travelled[a] for a, b in edges.reshape(-1, 2)]
    assert max(lengths) >= 2.0
    assert sum(length >= 2.0 for length in lengths) >= 2
    # close passes: at least two cylinders whose centre passes 0.3-0.6 m from the path
    closest = dist.min(axis=0)
    assert int(np.sum((closest >= 0.3) & (closest <= 0.6))) >= 2
    # revisits: some landmark goes out of range and comes back after 10 m or more
    back = 0
    for j in range(len(centres)):
        t = travelled[seen[:, j]]
        back += int(np.any(np.diff(t) >= 10.0))
    assert back >= 3


def _straight(events: EventsConfig, duration_s: float = 10.0) -> Scenario:
    return Scenario(
        start=Pose2(-2.0, 0.0, 0.0),
        duration_s=duration_s,
        command=CommandConfig(source="constant", constant=ConstantTwist(vx_m_s=0.2)),
        noise=SimNoise.zero(),
        events=events,
    )


def test_slip_patch_loses_the_stated_fraction_of_the_floor_motion_while_encoders_count_all(
) -> None:
    patch = SlipPatches((-1.0,), (0.0,), (-0.5,), (0.5,), (0.25,), (0.25,))
    sc = _straight(EventsConfig(slip_patches=patch), duration_s=15.0)
    plain = simulate_motion(_straight(EventsConfig(), 15.0), np.random.default_rng(0))
    motion = simulate_motion(sc, np.random.default_rng(0))
    np.testing.assert_allclose(motion.left_rad, plain.left_rad)  # the encoders do not know
    # 3 m driven by the wheels; crossing the 1 m patch takes 4/3 m of wheel turning, 1/3 m lost
    assert plain.x[-1] == pytest.approx(1.0, abs=1e-9)
    assert motion.x[-1] == pytest.approx(1.0 - 1.0 / 3.0, abs=0.01)
    assert motion.y[-1] == pytest.approx(0.0, abs=1e-12)
    (event,) = motion.events
    assert event.kind == "slip"
    # the centre enters at x = -1 (after 5 s) and leaves at x = 0 (after 5 + 1 / 0.15 s)
    assert event.start_ns * 1e-9 == pytest.approx(5.0, abs=0.03)
    assert event.end_ns * 1e-9 == pytest.approx(5.0 + 1.0 / 0.15, abs=0.03)


def test_unequal_losses_turn_the_robot() -> None:
    patch = SlipPatches((-1.0,), (0.0,), (-0.5,), (0.5,), (0.2,), (0.0,))
    motion = simulate_motion(_straight(EventsConfig(slip_patches=patch)), np.random.default_rng(0))
    assert motion.theta[-1] > 0.05  # the left wheel slips, the robot turns left


def test_displacement_moves_the_truth_at_its_time_and_is_recorded() -> None:
    shove = Displacements((4.0,), (0.1,), (-0.2,), (0.3,), ("kidnap",))
    sc = _straight(EventsConfig(displacements=shove))
    motion = simulate_motion(sc, np.random.default_rng(0))
    i = round(4.0 * 200)
    assert motion.x[i + 1] - motion.x[i - 1] == pytest.approx(0.1 + 2 * 0.2 / 200, abs=1e-3)
    assert motion.y[i + 1] - motion.y[i - 1] == pytest.approx(-0.2, abs=1e-3)
    assert motion.theta[-1] == pytest.approx(0.3)
    rec = simulate(sc, seed=0)
    (event,) = rec.metadata["events"]
    assert event == {"kind": "kidnap", "start_ns": 4_000_000_000, "end_ns": 4_000_000_000,
                     "dx_m": 0.1, "dy_m": -0.2, "dtheta_rad": 0.3}


def test_a_collision_is_an_event() -> None:
    sc = _straight(EventsConfig(), duration_s=25.0)  # drives into the east wall at 2.5 m
    rec = simulate(sc, seed=0)
    kinds = [e["kind"] for e in rec.metadata["events"]]
    assert kinds == ["collision"]
    assert rec.metadata["events"][0]["end_ns"] == round(25e9)


def test_shipped_event_world_records_its_events_and_round_trips(tmp_path: Path) -> None:
    sc = load_scenario("hall_events")
    path = tmp_path / "again.yaml"
    path.write_text(scenario_to_yaml(sc))
    assert load_scenario(path).events == sc.events
    rec = simulate(sc, seed=0, duration_s=80.0)
    kinds = [e["kind"] for e in rec.metadata["events"]]
    assert kinds == ["bump", "slip"]
    assert simulate("sparse_hall", seed=0, duration_s=5.0).metadata["events"] == []


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Displacements((1.0,), (0.0,), (0.0,), (0.0,), ("teleport",)), "kind"),
        (lambda: Displacements((1.0,), (0.0,), (), (0.0,), ("bump",)), "dy_m"),
        (lambda: Displacements((-1.0,), (0.0,), (0.0,), (0.0,), ("bump",)), "time_s"),
        (lambda: SlipPatches((0.0,), (1.0,), (0.0,), (1.0,), (1.5,), (0.0,)), "left_loss"),
        (lambda: SlipPatches((1.0,), (0.0,), (0.0,), (1.0,), (0.1,), (0.0,)), "empty"),
        (lambda: SlipPatches((0.0,), (1.0,), (0.0,), (math.nan,), (0.1,), (0.0,)), "y_max_m"),
    ],
)
def test_bad_events_are_refused_naming_the_field(make: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        make()  # type: ignore[operator]

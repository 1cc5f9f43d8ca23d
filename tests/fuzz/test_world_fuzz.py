"""Damaged scenario files: any field of the ``basic`` world given a hostile value, cylinders
that overlap or leave the arena, a start inside a cylinder, waypoints outside the walls.  Each is
refused with one line naming the file, or simulated (a second of it) without a traceback."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.cli import judge, run_cli
from tests.fuzz.values import HOSTILE, cases, leaves
from twinslam.frontend.config import to_dict
from twinslam.sim.scenario import load_scenario

BASE: dict[str, Any] = to_dict(load_scenario("basic"))
PATHS = [p for p in leaves(BASE) if p != ("name",)]
GEOMETRY = ("overlap", "coincide", "outside arena", "start in cylinder", "waypoint outside")


def _write(folder: Path, params: dict[str, Any]) -> Path:
    path = folder / "world.yaml"
    text = yaml.safe_dump({"twinslam_sim": {"ros__parameters": params}}, sort_keys=False)
    path.write_text(text, encoding="utf-8")
    return path


def _set(params: dict[str, Any], path: tuple[str, ...], value: Any) -> None:
    node = params
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value


def _geometry(params: dict[str, Any], how: str, which: int) -> None:
    cyl = params["world"]["cylinders"]
    n = len(cyl["x_m"])
    i, j = which % n, (which + 1) % n
    cyl["radius_m"] = [0.038] * n
    if how in ("overlap", "coincide"):
        cyl["x_m"][j] = cyl["x_m"][i] + (0.0 if how == "coincide" else 0.05)
        cyl["y_m"][j] = cyl["y_m"][i]
    elif how == "outside arena":
        cyl["x_m"][i] = 2.49
    elif how == "start in cylinder":
        params["start"] = [cyl["x_m"][i] + 0.1, cyl["y_m"][i], 0.0]
    elif how == "waypoint outside":
        ys = params["command"]["waypoints"]["y_m"]
        ys[which % len(ys)] = 9.0


def _judge(folder: Path, params: dict[str, Any], *, must_refuse: bool) -> None:
    world = _write(folder, params)
    outcome = run_cli(["simulate", "--world", str(world), "--duration", "1"])
    judge("world", outcome, must_refuse=must_refuse, names=(str(world),))


@cases(20)
@given(path=st.sampled_from(PATHS), value=HOSTILE)
def test_a_field_with_a_hostile_value(path: tuple[str, ...], value: Any, tmp_path: Path) -> None:
    params = copy.deepcopy(BASE)
    _set(params, path, value)
    _judge(tmp_path, params, must_refuse=False)


@cases(10)
@given(how=st.sampled_from(GEOMETRY), which=st.integers(min_value=0, max_value=20))
def test_impossible_geometry_is_refused(how: str, which: int, tmp_path: Path) -> None:
    params = copy.deepcopy(BASE)
    _geometry(params, how, which)
    _judge(tmp_path, params, must_refuse=True)


@pytest.mark.slow
@cases(60)
@given(
    path=st.sampled_from(PATHS),
    value=HOSTILE,
    how=st.sampled_from(GEOMETRY),
    which=st.integers(min_value=0, max_value=20),
)
def test_hostile_values_and_impossible_geometry_together(
    path: tuple[str, ...], value: Any, how: str, which: int, tmp_path: Path
) -> None:
    params = copy.deepcopy(BASE)
    _geometry(params, how, which)
    _set(params, path, value)
    _judge(tmp_path, params, must_refuse=False)

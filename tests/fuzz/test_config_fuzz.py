"""Damaged run configurations: every field of the tree given a hostile value, unknown keys,
sections that are not mappings, files that are not YAML.  Each is one ConfigError naming the
file, or a configuration that reproduces itself through ``config.yaml``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz import tally
from tests.fuzz.cli import judge, run_cli
from tests.fuzz.values import HOSTILE, cases, leaves
from twinslam.compare.config import RunConfig, config_to_yaml, load_config
from twinslam.frontend.config import to_dict
from twinslam.frontend.errors import ConfigError

DEFAULTS: dict[str, Any] = to_dict(RunConfig())
PATHS = leaves(DEFAULTS)


def _damaged(path: tuple[str, ...], value: Any) -> dict[str, Any]:
    params = {"source": {"world": "basic", "duration_s": 2.0}}
    node: dict[str, Any] = params
    for key in path[:-1]:
        child = node.get(key)
        if not isinstance(child, dict):
            child = {}
            node[key] = child
        node = child
    node[path[-1]] = value
    return params


def _write(folder: Path, params: Any) -> Path:
    path = folder / "config.yaml"
    text = yaml.safe_dump({"twinslam": {"ros__parameters": params}}, sort_keys=False)
    path.write_text(text, encoding="utf-8")
    return path


def _load_judged(path: Path) -> RunConfig | None:
    """load_config of a damaged file: one ConfigError line naming it, or a config that is the
    whole truth of a run (its saved YAML reads back to the same object)."""
    try:
        config = load_config(path)
    except ConfigError as exc:
        text = str(exc)
        if "\n" in text or not text.startswith(str(path)):
            tally.record("config", "unclear error")
            raise AssertionError(f"not one line naming {path}: {text!r}") from exc
        tally.record("config", "clear error")
        return None
    except Exception:
        tally.record("config", "traceback")
        raise
    saved = path.with_name("saved.yaml")
    saved.write_text(config_to_yaml(config), encoding="utf-8")
    if load_config(saved) != config:
        tally.record("config", "silent wrong result")
        raise AssertionError("an accepted config does not reproduce itself")
    tally.record("config", "accepted")
    return config


FIELD = st.tuples(st.sampled_from(PATHS), HOSTILE)
UNKNOWN = st.tuples(
    st.sampled_from([(), *[p[:-1] for p in PATHS if len(p) > 1]]),
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=3, max_size=12),
)


@cases(30)
@given(case=FIELD)
def test_a_field_with_a_hostile_value(case: tuple[tuple[str, ...], Any], tmp_path: Path) -> None:
    path, value = case
    _load_judged(_write(tmp_path, _damaged(path, value)))


@cases(10)
@given(case=UNKNOWN)
def test_an_unknown_key_is_refused(case: tuple[tuple[str, ...], str], tmp_path: Path) -> None:
    section, name = case
    key = (*section, f"zz_{name}")
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, _damaged(key, 1)))
    assert "zz_" in str(info.value)
    assert "\n" not in str(info.value)
    tally.record("config", "clear error")


@cases(10)
@given(data=st.binary(max_size=200))
def test_bytes_that_are_no_config(data: bytes, tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    path.write_bytes(data)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(str(path))
    assert "\n" not in str(info.value)
    tally.record("config", "clear error")


@pytest.mark.slow
@cases(60)
@given(case=FIELD)
def test_a_hostile_config_through_the_whole_run(
    case: tuple[tuple[str, ...], Any], tmp_path: Path
) -> None:
    """The CLI on the damaged file: exit 2 with one line naming it, or a run (2 s of ``basic``)
    that exits 0, or 2 because the configuration made every back end fail (named as such)."""
    path, value = case
    config = _write(tmp_path, _damaged(path, value))
    out = tmp_path / "out"
    outcome = run_cli(["run", "--config", str(config), "--out", str(out), "--no-progress"])
    judge(
        "config run",
        outcome,
        must_refuse=False,
        names=(str(config), "every SLAM back end failed", "basic"),
    )

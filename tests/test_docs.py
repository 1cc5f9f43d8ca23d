"""The documentation stays true: the generated configuration reference is current, the README's
Python example runs, and every command line of its quick start is one the CLI accepts."""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io
import re
import shlex
import sys
import typing
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


@functools.cache
def _config_doc() -> ModuleType:
    """``tools/config_doc.py`` (not a package: loaded from its file)."""
    spec = importlib.util.spec_from_file_location("config_doc", ROOT / "tools" / "config_doc.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["config_doc"] = module
    spec.loader.exec_module(module)
    return module


def _fenced(text: str, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", text, flags=re.M | re.S)


def _section(text: str, title: str) -> str:
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, flags=re.M | re.S)
    assert match is not None, f"README has no section '## {title}'"
    return match.group(1)


def test_configuration_reference_is_current() -> None:
    doc = _config_doc()
    expected = doc.render()
    current = (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")
    assert current == expected, "docs/configuration.md is stale: run python tools/config_doc.py"


def _plain(text: str) -> str:
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text).replace("\\|", "|")
    return " ".join(text.replace("`", "").split())


def test_configuration_reference_lists_every_option_with_its_docstring() -> None:
    import dataclasses
    import inspect

    doc = _config_doc()
    from twinslam.compare.config import RunConfig

    sections = list(doc.sections(RunConfig, RunConfig()))
    paths = [r.path for s in sections for r in s.rows]
    assert len(paths) == len(set(paths))
    # every leaf field of the tree has its row: count them independently of the generator
    leaves = [
        f"{s.path}.{f.name}" if s.path else f.name
        for s in sections
        for f in dataclasses.fields(s.cls)
        if f.init and doc._dataclass_of(typing.get_type_hints(s.cls)[f.name]) is None
    ]
    assert set(leaves) <= set(paths)
    assert {"seed", "association.policy", "ekf.jacobians", "source.world"} <= set(paths)
    described = 0
    for section in sections:
        owner = _plain(inspect.cleandoc(section.cls.__doc__ or ""))
        for row in section.rows:
            if row.description:  # quoted from the owner's docstring, never invented
                described += 1
                assert _plain(row.description).rstrip(".;")[:60] in owner, row.path
    assert described > len(paths) // 2


def test_check_mode_fails_on_a_stale_file(tmp_path: Path) -> None:
    doc = _config_doc()
    out = tmp_path / "configuration.md"
    out.write_text("stale\n", encoding="utf-8")
    assert doc.main(["--check", "--out", str(out)]) == 1
    assert doc.main(["--out", str(out)]) == 0
    assert doc.main(["--check", "--out", str(out)]) == 0


def test_readme_python_example_runs_and_prints_errors(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocks = _fenced(README.read_text(encoding="utf-8"), "python")
    assert blocks, "README has no ```python block"
    code = blocks[0]
    assert len(code.strip().splitlines()) <= 12
    monkeypatch.chdir(tmp_path)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, "README.md", "exec"), {"__name__": "readme_example"})
    lines = printed.getvalue().splitlines()
    assert [line.split()[0] for line in lines] == ["odometry", "ekf", "graph", "graph_batch"]
    errors = [float(re.findall(r"(\d+\.\d+) m$", line)[0]) for line in lines]
    assert all(0.0 <= e < 1.0 for e in errors)
    assert errors[1] < errors[0]  # the EKF beats dead reckoning on a short simulated run


def _quick_start_commands() -> list[list[str]]:
    section = _section(README.read_text(encoding="utf-8"), "Quick start")
    commands = []
    for block in _fenced(section, "sh"):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] == "twinslam":
                commands.append(words[1:])
    return commands


def test_readme_quick_start_has_commands() -> None:
    commands = _quick_start_commands()
    assert len(commands) >= 5
    assert {c[0] for c in commands} >= {"demo", "run", "simulate", "bag-info"}


@pytest.mark.parametrize("argv", _quick_start_commands(), ids=" ".join)
def test_readme_quick_start_command_parses(argv: list[str]) -> None:
    from twinslam.compare.cli import COMMANDS, _parser

    a = _parser().parse_args(argv)  # argparse exits (SystemExit) on anything it refuses
    assert a.command in COMMANDS

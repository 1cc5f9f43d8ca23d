"""``twinslam run --mrclam DIR [DIR ...]``: every robot of every dataset folder given, a summary
per dataset and one over them all (synthetic MR.CLAM folders, tests/fuzz/mrclam_files.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.fuzz.mrclam_files import write_dataset
from twinslam.compare.cli import main


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _datasets(tmp_path: Path) -> tuple[Path, Path]:
    one = write_dataset(tmp_path / "MRCLAM_DatasetA", robots=2, duration_s=15.0).folder
    two = write_dataset(tmp_path / "MRCLAM_DatasetB", robots=1, duration_s=15.0).folder
    return one, two


FAST = ["--association", "known", "--no-batch"]


def test_every_robot_of_several_folders_and_a_summary_per_dataset_and_overall(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    one, two = _datasets(tmp_path)
    out = tmp_path / "all"
    code, stdout, err = _run(
        ["run", "--mrclam", str(one), str(two), "--robot", "all", *FAST, "--out", str(out)],
        capsys,
    )
    assert code == 0, err
    for folder, robots in ((one, 2), (two, 1)):
        mine = out / folder.name
        assert sorted(p.name for p in mine.iterdir() if p.is_dir()) == [
            f"robot{n}" for n in range(1, robots + 1)
        ]
        for n in range(1, robots + 1):
            m = json.loads((mine / f"robot{n}" / "metrics.json").read_text())
            assert m["estimators"]["ekf"]["error"] is None
        rows = json.loads((mine / "summary.json").read_text())
        assert {r["robot"] for r in rows} == set(range(1, robots + 1))
        assert "dataset" not in rows[0]
    overall = json.loads((out / "summary.json").read_text())
    assert {(r["dataset"], r["robot"]) for r in overall if r["estimator"] == "ekf"} == {
        (one.name, 1), (one.name, 2), (two.name, 1)
    }
    assert all(r["episodes"] is not None for r in overall if r["estimator"] == "ekf")
    table = (out / "summary.md").read_text()
    assert table.startswith("| dataset | robot | estimator |")
    assert f"{one.name}:" in table
    assert f"{two.name}:" in table
    assert "every dataset:" in table
    assert "== every dataset" in stdout


def test_one_robot_number_runs_that_robot_of_each_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    one, two = _datasets(tmp_path)
    out = tmp_path / "r1"
    code, _, err = _run(
        ["run", "--mrclam", str(one), str(two), "--robot", "1", *FAST, "--out", str(out)],
        capsys,
    )
    assert code == 0, err
    for folder in (one, two):
        assert (out / folder.name / "robot1" / "metrics.json").is_file()
    assert len(json.loads((out / "summary.json").read_text())) >= 2


def test_a_folder_without_that_robot_or_given_twice_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    one, two = _datasets(tmp_path)
    code, _, err = _run(["run", "--mrclam", str(one), str(one), "--robot", "all"], capsys)
    assert code == 2
    assert "given twice" in err
    code, _, err = _run(
        ["run", "--mrclam", str(one), str(two), "--robot", "2", *FAST,
         "--out", str(tmp_path / "r2")],
        capsys,
    )
    assert code == 2
    assert "Robot2" in err
    assert two.name in err
    code, _, err = _run(
        ["run", "--mrclam", str(one), str(two), "--robot", "1",
         "--export-bag", str(tmp_path / "x.mcap")],
        capsys,
    )
    assert code == 2
    assert "--export-bag writes one run" in err

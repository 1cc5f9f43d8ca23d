"""Damaged MR.CLAM folders: each file missing, a number made NaN, infinite or text, a column
dropped or added, a time going backwards, an impossible speed, a stream moved away in time.
Each must be refused with one line naming the folder's file (or the recording)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.cli import judge, run_cli
from tests.fuzz.mrclam_files import write_dataset
from tests.fuzz.values import cases

FILES = (
    "Barcodes.dat",
    "Landmark_Groundtruth.dat",
    "Robot1_Odometry.dat",
    "Robot1_Measurement.dat",
    "Robot1_Groundtruth.dat",
)
ROW_DAMAGE = ("nan", "inf", "text", "drop column", "extra column", "backwards")
STREAM_DAMAGE = ("missing", "empty", "moved", "speed")


def _damage_row(row: str, how: str, previous: str | None, column: int) -> str:
    cells = row.split()
    column %= len(cells)
    if how == "nan":
        cells[column] = "nan"
    elif how == "inf":
        cells[column] = "-inf" if column % 2 else "inf"
    elif how == "text":
        cells[column] = "x1.0"
    elif how == "drop column":
        del cells[column]
    elif how == "extra column":
        cells.insert(column, "0.5")
    elif how == "backwards":
        assert previous is not None
        cells[0] = f"{float(previous.split()[0]) - 1.0:.3f}"
    return " ".join(cells)


CASES = st.one_of(
    st.tuples(
        st.sampled_from(FILES),
        st.sampled_from(ROW_DAMAGE),
        st.floats(min_value=0.0, max_value=1.0),
        st.integers(min_value=0, max_value=4),
    ),
    st.tuples(
        st.sampled_from(FILES),
        st.sampled_from(STREAM_DAMAGE),
        st.floats(min_value=0.0, max_value=1.0),
        st.integers(min_value=0, max_value=4),
    ),
)


def _apply(folder: Path, case: tuple[str, str, float, int]) -> tuple[str, bool]:
    """Damage the dataset in ``folder``; returns the file named and whether it must be refused."""
    name, how, where, column = case
    files = write_dataset(folder, duration_s=12.0)
    path = folder / name
    rows = list(files.rows[name])
    robot_file = name.startswith("Robot1_")
    if how == "missing":
        path.unlink()
        return name, name != "Robot1_Groundtruth.dat"  # ground truth is optional
    if how == "empty":
        files.write(name, [])
        return name, True
    if how == "moved":
        if not robot_file:
            return _apply(folder, (name, "backwards", where, column))
        moved = []
        for row in rows:
            t, rest = row.split(maxsplit=1)
            moved.append(f"{float(t) + 5000.0:.3f} {rest}")
        files.write(name, moved)
        # moving the ground truth moves the recording's start past every command and reading
        return name, True
    if how == "speed":
        if name != "Robot1_Odometry.dat":
            return _apply(folder, (name, "nan", where, column))
        i = int(where * (len(rows) - 1))
        t = rows[i].split()[0]
        rows[i] = f"{t} {'50.0 0.1' if column % 2 else '0.1 -40.0'}"
        files.write(name, rows)
        return name, True
    i = int(where * (len(rows) - 1))
    if how == "backwards":
        i = max(i, 1)
        if not robot_file:  # tables without time: a repeated subject or barcode instead
            rows[i] = rows[i - 1]
            files.write(name, rows)
            return name, True
    rows[i] = _damage_row(rows[i], how, rows[i - 1] if i else None, column)
    files.write(name, rows)
    return name, True


def _check(case: tuple[str, str, float, int], folder: Path, robot: str) -> None:
    name, must_refuse = _apply(folder, case)
    out = folder.parent / "out"
    outcome = run_cli(
        ["run", "--mrclam", str(folder), "--robot", robot, "--out", str(out), "--no-progress"]
    )
    judge("mrclam", outcome, must_refuse=must_refuse, names=(name, folder.name))
    if must_refuse:
        assert not out.exists()
    elif out.exists():
        shutil.rmtree(out)


@cases(25)
@given(case=CASES)
def test_a_damaged_dataset_folder(case: tuple[str, str, float, int], tmp_path: Path) -> None:
    _check(case, tmp_path / "MRCLAM_Fuzz", "1")


@pytest.mark.slow
@cases(60)
@given(case=CASES)
def test_a_damaged_dataset_folder_with_every_robot(
    case: tuple[str, str, float, int], tmp_path: Path
) -> None:
    _check(case, tmp_path / "MRCLAM_Fuzz", "all")

"""Inputs no robot could have recorded, MR.CLAM folders with a robot's file missing, output
locations that cannot be written, and the options that replace a file: each is refused before
any work with one line naming the file, line or flag (issue classes of a hostile user's pass)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.fuzz.mrclam_files import HEADER, T0, write_dataset
from twinslam.compare.cli import main
from twinslam.compare.config import SourceConfig, config_for, load_config
from twinslam.compare.runner import run_config
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.plausibility import ImplausibleInput, PlausibilityLimits, check_recording
from twinslam.frontend.types import WheelSample
from twinslam.sim.run import simulate

HEADER_LINES = HEADER.count("\n")


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.startswith("twinslam: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_an_impossible_odometry_row_is_refused_naming_its_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = write_dataset(tmp_path / "d")
    rows = list(files.rows["Robot1_Odometry.dat"])
    t = rows[100].split()[0]
    rows[100] = f"{t} 1000000.0 0.1"
    path = files.write("Robot1_Odometry.dat", rows)
    argv = ["run", "--mrclam", str(files.folder), "--robot", "1", "--out", str(tmp_path / "o")]
    code, _, err = _run(argv, capsys)
    assert code == 2
    line = _error_line(err)
    assert f"{path}: line {101 + HEADER_LINES}" in line
    assert "limits.max_speed_m_s" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("shift_s", [100_000.0, -100_000.0])
def test_a_measurement_far_outside_the_odometry_is_refused(
    shift_s: float, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = write_dataset(tmp_path / "d")
    rows = list(files.rows["Robot1_Measurement.dat"])
    _, code_, r, b = rows[-1].split() if shift_s > 0 else rows[0].split()
    stray = f"{T0 + shift_s:.3f} {code_} {r} {b}" if shift_s < 0 else None
    if shift_s > 0:
        rows.append(f"{T0 + shift_s:.3f} {code_} {r} {b}")
    else:  # before the ground truth starts: the reader drops it; make the truth start there too
        assert stray is not None
        rows.insert(0, stray)
        truth = list(files.rows["Robot1_Groundtruth.dat"])
        truth.insert(0, f"{T0 + shift_s:.3f} 1.0 0.0 1.5708")
        files.write("Robot1_Groundtruth.dat", truth)
    path = files.write("Robot1_Measurement.dat", rows)
    argv = ["run", "--mrclam", str(files.folder), "--robot", "1", "--out", str(tmp_path / "o")]
    code, _, err = _run(argv, capsys)
    assert code == 2
    line = _error_line(err)
    if shift_s > 0:
        assert f"{path}: line {len(rows) + HEADER_LINES}" in line
    assert "limits.max_outside_motion_s" in line


def test_streams_that_do_not_overlap_in_time_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = write_dataset(tmp_path / "d")
    shifted = []
    for row in files.rows["Robot1_Measurement.dat"]:
        t, rest = row.split(maxsplit=1)
        shifted.append(f"{float(t) + 1000.0:.3f} {rest}")
    files.write("Robot1_Measurement.dat", shifted)
    argv = ["run", "--mrclam", str(files.folder), "--robot", "1", "--out", str(tmp_path / "o")]
    code, _, err = _run(argv, capsys)
    assert code == 2
    assert "do not overlap in time" in _error_line(err)


def test_a_recording_without_motion_is_refused() -> None:
    rec = simulate("basic", 0, duration_s=3.0)
    still = type(rec)(
        rec.name, rec.robot, tuple(s for s in rec.samples if not isinstance(s, WheelSample))
    )
    with pytest.raises(ImplausibleInput, match="0 motion sample"):
        check_recording(still, PlausibilityLimits())
    with pytest.raises(ImplausibleInput, match="0 motion sample"):
        run_config(config_for(SourceConfig(world="basic")), recording=still)


def test_encoder_jumps_are_measured_as_speeds() -> None:
    rec = simulate("basic", 0, duration_s=3.0)
    wheels = rec.of_type(WheelSample)
    jump = wheels[20]
    samples = tuple(
        WheelSample(s.stamp_ns, s.left_rad + 500.0, s.right_rad + 500.0)
        if isinstance(s, WheelSample) and s.stamp_ns >= jump.stamp_ns
        else s
        for s in rec.samples
    )
    with pytest.raises(ImplausibleInput, match=r"WheelSample 20 .*limits.max_speed_m_s"):
        check_recording(type(rec)(rec.name, rec.robot, samples), PlausibilityLimits())
    check_recording(rec, PlausibilityLimits())  # the undamaged recording passes


@pytest.mark.parametrize("missing", ["Measurement", "Odometry"])
def test_robot_all_refuses_a_robot_with_a_missing_file(
    missing: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = write_dataset(tmp_path / "d", robots=2)
    (files.folder / f"Robot2_{missing}.dat").unlink()
    argv = ["run", "--mrclam", str(files.folder), "--robot", "all", "--out", str(tmp_path / "o")]
    code, _, err = _run(argv, capsys)
    assert code == 2
    assert f"Robot2_{missing}.dat: no such file" in _error_line(err)
    assert not (tmp_path / "o").exists()


def test_robot_all_keeps_its_layout_with_one_robot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = write_dataset(tmp_path / "d", robots=1, duration_s=10.0)
    out = tmp_path / "o"
    argv = ["run", "--mrclam", str(files.folder), "--robot", "all", "--out", str(out)]
    code, _, err = _run([*argv, "--no-progress"], capsys)
    assert code == 0, err
    assert (out / "robot1" / "metrics.json").is_file()
    assert (out / "summary.md").is_file()


def test_a_non_finite_number_is_named_as_a_user_reads_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files = write_dataset(tmp_path / "d")
    rows = list(files.rows["Robot1_Groundtruth.dat"])
    t = rows[7].split()[0]
    rows[7] = f"{t} nan 0.0 0.0"
    path = files.write("Robot1_Groundtruth.dat", rows)
    argv = ["run", "--mrclam", str(files.folder), "--robot", "1", "--out", str(tmp_path / "o")]
    code, _, err = _run(argv, capsys)
    assert code == 2
    line = _error_line(err)
    assert f"{path}: line {8 + HEADER_LINES}: 'x [m]' is nan, expected a finite number" in line
    assert "np.float64" not in line


def test_bags_are_replaced_only_with_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "run.mcap"
    bag.write_bytes(b"keep me")
    sim = ["simulate", "--world", "basic", "--duration", "2", "--out", str(bag)]
    code, _, err = _run(sim, capsys)
    assert code == 2
    assert "pass --overwrite to replace it" in _error_line(err)
    assert bag.read_bytes() == b"keep me"
    code, _, err = _run([*sim, "--overwrite"], capsys)
    assert code == 0, err
    assert bag.read_bytes() != b"keep me"
    result = tmp_path / "result.mcap"
    result.write_bytes(b"keep me too")
    run = ["run", "--world", "basic", "--duration", "2", "--out", str(tmp_path / "o"),
           "--export-bag", str(result), "--no-progress"]
    code, _, err = _run(run, capsys)
    assert code == 2
    assert "--export-bag" in _error_line(err)
    assert "--overwrite" in err
    assert not (tmp_path / "o").exists()
    code, _, err = _run([*run, "--overwrite"], capsys)
    assert code == 0, err
    assert result.read_bytes() != b"keep me too"


def _without_write_permission() -> list[str]:
    """A command prefix under which a read-only folder is read-only (root bypasses the mode
    bits unless CAP_DAC_OVERRIDE is dropped)."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: a read-only folder cannot be made")
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner", "--"]


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--world", "basic", "--duration", "2", "--out", "{ro}/sub/out"],
        ["run", "--world", "basic", "--duration", "2", "--out", "{ro}/out"],
        ["run", "--world", "basic", "--duration", "2", "--out", "{ok}/out",
         "--export-bag", "{ro}/r.mcap"],
        ["simulate", "--world", "basic", "--duration", "2", "--out", "{ro}/s.mcap"],
        ["demo", "--out", "{ro}/demo"],
    ],
)
def test_a_read_only_output_is_refused_before_any_work(argv: list[str], tmp_path: Path) -> None:
    ro, ok = tmp_path / "ro", tmp_path / "ok"
    ro.mkdir()
    ok.mkdir()
    ro.chmod(0o555)
    try:
        args = [a.format(ro=ro, ok=ok) for a in argv]
        cmd = [*_without_write_permission(), sys.executable, "-m", "twinslam.compare.cli", *args]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    finally:
        ro.chmod(0o755)
    assert done.returncode == 2, done.stderr
    assert "not writable" in _error_line(done.stderr)
    assert list(ro.iterdir()) == []
    assert list(ok.iterdir()) == []
    assert "simulated" not in done.stdout
    assert "report:" not in done.stdout


def test_overlapping_cylinders_are_refused_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world = tmp_path / "w.yaml"
    world.write_text(
        "twinslam_sim:\n  ros__parameters:\n    world:\n      cylinders:\n"
        "        x_m: [1.0, 1.05]\n        y_m: [1.0, 1.0]\n        radius_m: [0.05]\n",
        encoding="utf-8",
    )
    code, _, err = _run(["simulate", "--world", str(world)], capsys)
    assert code == 2
    line = _error_line(err)
    assert str(world) in line
    assert "overlaps cylinder 0" in line


def _config(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text("twinslam:\n  ros__parameters:\n" + body, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("    source: {world: no_such_world}\n", "unknown world 'no_such_world'"),
        ("    sensor: lidar\n    association: {policy: jcbb}\n"
         "    noise: {landmark: {range_std_m: 0.1}}\n", "noise.landmark applies to"),
        ("    initial_std: [0.1, 0.1, 4.0]\n", "more than pi"),
        ("    limits: {max_speed_m_s: -1.0}\n", "max_speed_m_s"),
    ],
)
def test_config_values_that_cannot_hold_name_the_file(
    body: str, message: str, tmp_path: Path
) -> None:
    path = _config(tmp_path, body)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ")
    assert message in text
    assert "\n" not in text


def test_a_lidar_run_saves_no_landmark_noise_and_reloads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    argv = ["run", "--world", "basic", "--duration", "3", "--sensor", "lidar",
            "--association", "mahalanobis", "--out", str(out), "--no-progress"]
    code, _, err = _run(argv, capsys)
    assert code == 0, err
    config = load_config(out / "config.yaml")
    assert config.noise.landmark is None
    assert config.sensor == "lidar"


def test_a_wall_clock_stop_of_the_joint_search_is_counted_and_reported(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _config(
        tmp_path,
        "    source: {world: landmark_field, duration_s: 6}\n    sensor: lidar\n"
        "    association: {policy: jcbb, jcbb_max_time_s: 1.0e-9}\n",
    )
    out = tmp_path / "o"
    code, _, err = _run(["run", "--config", str(path), "--out", str(out), "--no-progress"], capsys)
    assert code == 0, err
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    ekf = metrics["estimators"]["ekf"]["diagnostics"]
    assert ekf["jcbb_time_stops"] > 0
    assert ekf["jcbb_searches"] >= ekf["jcbb_time_stops"]
    assert "safety stop association.jcbb_max_time_s" in err


def _without_runtimes(value: object) -> object:
    if isinstance(value, dict):
        return {
            k: _without_runtimes(v)
            for k, v in value.items()
            if k in ("failed_at_s", "duration_s") or not k.endswith("_s")
        }
    if isinstance(value, list):
        return [_without_runtimes(v) for v in value]
    return value


def test_the_same_config_and_seed_give_the_same_metrics_on_a_loaded_machine(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Determinism: JCBB's budget counts nodes, so a second process burning the CPU changes
    no decision; metrics.json is identical apart from the runtimes."""
    path = _config(
        tmp_path,
        "    source: {world: landmark_field, duration_s: 12}\n    sensor: lidar\n"
        "    association: {policy: jcbb}\n    seed: 4\n",
    )
    first, second = tmp_path / "a", tmp_path / "b"
    argv = ["run", "--config", str(path), "--out", str(first), "--no-progress"]
    code, _, err = _run(argv, capsys)
    assert code == 0, err
    burn = "import time\nt = time.time() + 120\nwhile time.time() < t: sum(range(10000))\n"
    burners = [subprocess.Popen([sys.executable, "-c", burn]) for _ in range(2)]
    try:
        reload = ["run", "--config", str(first / "config.yaml"), "--out", str(second),
                  "--no-progress"]
        code, _, err = _run(reload, capsys)
    finally:
        for b in burners:
            b.kill()
            b.wait()
    assert code == 0, err
    a, b = (json.loads((d / "metrics.json").read_text(encoding="utf-8")) for d in (first, second))
    assert _without_runtimes(a) == _without_runtimes(b)
    assert a["estimators"]["ekf"]["diagnostics"]["jcbb_time_stops"] == 0
    assert np.isfinite(a["estimators"]["ekf"]["ate_rmse_m"])


def test_a_robot_without_ground_truth_is_run_and_its_map_scored_after_a_rigid_fit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The dataset's robot 1 starts at (1, 0) heading +y in the landmarks' frame; without its
    ground-truth file the run starts at the origin, so the map's rigid fit is that start pose."""
    files = write_dataset(tmp_path / "d", duration_s=20.0)
    (files.folder / "Robot1_Groundtruth.dat").unlink()
    out = tmp_path / "o"
    config = _config(  # the data are exact: none of the camera corrections of the overlay
        tmp_path,
        f"    source: {{mrclam: {files.folder}, robot: 1}}\n    association: {{policy: known}}\n"
        "    conditioning: {range_scale_bias: 0.0, range_scale_bias_per_rad2: 0.0, "
        "odometry_latency_s: 0.0}\n",
    )
    code, _, err = _run(["run", "--config", str(config), "--out", str(out), "--no-progress"],
                        capsys)
    assert code == 0, err
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["has_ground_truth"] is False
    assert any("no Robot1_Groundtruth.dat" in w for w in metrics["warnings"])
    for name in ("ekf", "graph"):
        e = metrics["estimators"][name]
        assert e["ate_rmse_m"] is None
        x, y, theta = e["landmarks"]["rigid_fit"]
        assert abs(x - 1.0) < 0.1
        assert abs(y) < 0.1
        assert abs(theta - np.pi / 2) < 0.05
        assert e["landmarks"]["rmse_m"] < 0.1
        assert e["landmarks"]["matched"] == e["landmarks"]["estimated"]

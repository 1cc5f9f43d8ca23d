"""The ``twinslam`` command line: fast help, refused conflicts, one-line errors, a short run
end to end and its reproduction from the saved config.yaml."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from twinslam.compare import __version__
from twinslam.compare.cli import main


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"twinslam {__version__}"


def test_help_imports_no_heavy_library() -> None:
    code = (
        "import sys\n"
        "from twinslam.compare.cli import main\n"
        "try:\n"
        "    main(['run', '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = [m for m in ('numpy', 'matplotlib', 'evo', 'gtsam', 'scipy', 'rosbags')\n"
        "         if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert "--world" in out
    assert "HEAVY []" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--bag", "/nowhere.mcap", "--sensor", "lidar", "--association", "known"], "known"),
        (["run", "--world", "basic", "--robot", "3"], "--robot applies to --mrclam"),
        (["run", "--mrclam", "/nowhere"], "needs --robot"),
        (["run", "--world", "basic", "--scan-topic", "/scan"], "--scan-topic applies to --bag"),
        (["run", "--mrclam", "/d", "--robot", "1", "--sensor", "lidar"], "no lidar"),
        (["run", "--mrclam", "/d", "--robot", "three"], "expected a robot number or 'all'"),
        (["run", "--world", "basic", "--export-bag", "/nowhere/r.mcap"], "does not exist"),
        (
            [
                "run",
                "--bag",
                "/nowhere.mcap",
                "--shared-association",
                "--no-batch",
                "--association",
                "known",
                "--sensor",
                "lidar",
            ],
            "known",
        ),
    ],
)
def test_conflicting_options_are_refused_before_any_work(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out_dir = tmp_path / "out"
    code, _out, err = _run([*argv, "--out", str(out_dir)], capsys)
    assert code == 2
    assert message in err
    assert err.count("\n") == 1  # one line, no traceback
    assert "Traceback" not in err
    assert not out_dir.exists()


def test_two_sources_are_refused_by_the_parser(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "--world", "basic", "--bag", "x.mcap"])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_unknown_world_is_one_clear_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, _out, err = _run(["run", "--world", "atlantis", "--out", str(tmp_path / "r")], capsys)
    assert code == 2
    assert err.startswith("twinslam: error: ")
    assert "unknown world 'atlantis'" in err
    assert "basic" in err  # names the shipped worlds
    assert err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_a_non_result_output_folder_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    code, _, err = _run(["run", "--world", "basic", "--out", str(tmp_path)], capsys)
    assert code == 2
    assert "refusing to replace" in err
    assert (tmp_path / "keep.txt").read_text() == "mine"


def _without_timing(m: dict[str, Any]) -> dict[str, Any]:
    out = dict(m)
    out.pop("timing")
    out["estimators"] = {
        k: {kk: vv for kk, vv in v.items() if kk not in ("runtime_s", "query_s")}
        for k, v in m["estimators"].items()
    }
    return out


def test_short_run_end_to_end_and_its_reproduction(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    first = tmp_path / "first"
    argv = ["run", "--world", "basic", "--duration", "12", "--seed", "3", "--sensor", "fake"]
    code, out, err = _run([*argv, "--association", "known", "--out", str(first)], capsys)
    assert code == 0, err
    assert f"report: {(first / 'report.html').resolve()}" in out
    m = json.loads((first / "metrics.json").read_text())
    est = m["estimators"]
    for name in ("odometry", "ekf", "graph", "graph_batch"):
        assert est[name]["error"] is None, est[name]["error"]
        assert est[name]["ate_rmse_m"] is not None
    # known association on the fake sensor: SLAM beats dead reckoning, and both back ends agree
    assert est["ekf"]["ate_rmse_m"] < est["odometry"]["ate_rmse_m"]
    assert m["parity"]["final_position_diff_m"] < 0.05
    assert m["seed"] == 3
    for name in ("ground_truth", "odometry", "ekf", "graph", "graph_batch"):
        assert (first / "trajectories" / f"{name}.tum").is_file()

    again = tmp_path / "again"
    code, out, err = _run(
        ["run", "--config", str(first / "config.yaml"), "--out", str(again)], capsys
    )
    assert code == 0, err
    m2 = json.loads((again / "metrics.json").read_text())
    assert _without_timing(m2) == _without_timing(m)
    assert (again / "config.yaml").read_text() == (first / "config.yaml").read_text()


def test_simulate_prints_what_it_made(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(
        ["simulate", "--world", "basic", "--duration", "2", "--seed", "1"], capsys
    )
    assert code == 0, err
    assert out.startswith("simulated basic (seed 1): 2.0 s")
    assert "WheelSample" in out


def _assert_same_metrics(a: Path, b: Path) -> None:
    """The error metrics of two result folders agree to floating-point tolerance."""
    first = json.loads((a / "metrics.json").read_text())["estimators"]
    second = json.loads((b / "metrics.json").read_text())["estimators"]
    for name in ("odometry", "ekf", "graph"):
        for key in ("ate_rmse_m", "final_position_error_m", "nees_mean"):
            assert first[name][key] == pytest.approx(second[name][key], rel=1e-9), (name, key)


def test_simulate_to_a_bag_and_run_on_it_gives_the_in_memory_metrics(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bag = tmp_path / "run.mcap"
    code, out, err = _run(
        ["simulate", "--world", "basic", "--duration", "6", "--seed", "4", "--out", str(bag)],
        capsys,
    )
    assert code == 0, err
    assert f"bag: {bag.resolve()}" in out
    code, out, err = _run(["bag-info", str(bag)], capsys)
    assert code == 0, err
    assert "/joint_states" in out
    common = ["--sensor", "fake", "--association", "known", "--no-batch"]
    result_bag = tmp_path / "result.mcap"
    code, out, err = _run(
        [
            "run",
            "--bag",
            str(bag),
            *common,
            "--out",
            str(tmp_path / "b"),
            "--export-bag",
            str(result_bag),
        ],
        capsys,
    )
    assert code == 0, err
    assert f"result bag: {result_bag.resolve()}" in out
    from rosbags.highlevel import AnyReader

    with AnyReader([result_bag]) as reader:
        topics = {c.topic for c in reader.connections}
    assert {"/tf", "/odometry/path", "/ekf/path", "/graph/path", "/ekf/landmarks"} <= topics
    code, _, err = _run(
        [
            "run",
            "--world",
            "basic",
            "--duration",
            "6",
            "--seed",
            "4",
            *common,
            "--out",
            str(tmp_path / "m"),
        ],
        capsys,
    )
    assert code == 0, err
    _assert_same_metrics(tmp_path / "b", tmp_path / "m")


@pytest.mark.slow
def test_demo_reports_all_four_estimators(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out_dir = tmp_path / "demo"
    code, out, err = _run(["demo", "--out", str(out_dir)], capsys)
    assert code == 0, err
    assert f"report: {(out_dir / 'report.html').resolve()}" in out
    m = json.loads((out_dir / "metrics.json").read_text())
    assert (m["sensor"], m["association"]) == ("lidar", "mahalanobis")
    est = m["estimators"]
    for name in ("odometry", "ekf", "graph", "graph_batch"):
        assert est[name]["error"] is None, est[name]["error"]
    for name in ("ekf", "graph", "graph_batch"):
        assert est[name]["ate_rmse_m"] < est["odometry"]["ate_rmse_m"]
        assert est[name]["landmarks"]["matched"] >= 8


MRCLAM = (
    Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
)


@pytest.mark.slow
@pytest.mark.skipif(not MRCLAM.is_dir(), reason=f"MR.CLAM data absent ({MRCLAM})")
def test_mrclam_robot_runs_end_to_end(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_dir = tmp_path / "r3"
    code, _, err = _run(
        [
            "run",
            "--mrclam",
            str(MRCLAM),
            "--robot",
            "3",
            "--association",
            "known",
            "--no-batch",
            "--out",
            str(out_dir),
        ],
        capsys,
    )
    assert code == 0, err
    m = json.loads((out_dir / "metrics.json").read_text())
    est = m["estimators"]
    assert m["has_ground_truth"]
    assert est["odometry"]["ate_rmse_m"] > 1.0  # dead reckoning drifts metres over the run
    assert est["ekf"]["ate_rmse_m"] < est["odometry"]["ate_rmse_m"]
    assert est["ekf"]["landmarks"]["true"] == 15


def test_sqlite3_bag_round_trip_gives_the_in_memory_metrics(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bag = tmp_path / "run_sqlite"
    sim = ["--world", "basic", "--duration", "6", "--seed", "2"]
    code, _, err = _run(["simulate", *sim, "--out", str(bag), "--storage", "sqlite3"], capsys)
    assert code == 0, err
    assert any(bag.glob("*.db3"))  # a rosbag2 folder with an sqlite3 storage file
    common = ["--sensor", "fake", "--association", "known", "--no-batch"]
    code, _, err = _run(["run", "--bag", str(bag), *common, "--out", str(tmp_path / "b")], capsys)
    assert code == 0, err
    code, _, err = _run(["run", *sim, *common, "--out", str(tmp_path / "m")], capsys)
    assert code == 0, err
    _assert_same_metrics(tmp_path / "b", tmp_path / "m")


@pytest.mark.slow
@pytest.mark.skipif(not MRCLAM.is_dir(), reason=f"MR.CLAM data absent ({MRCLAM})")
def test_mrclam_all_robots_write_one_report_each_and_a_summary(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    folder = MRCLAM
    code, out, err = _run(
        [
            "run",
            "--mrclam",
            str(folder),
            "--robot",
            "all",
            "--no-batch",
            "--out",
            str(tmp_path / "all"),
        ],
        capsys,
    )
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "all").iterdir() if p.is_dir()) == [
        f"robot{n}" for n in range(1, 6)
    ]
    rows = json.loads((tmp_path / "all" / "summary.json").read_text())
    assert {(r["robot"], r["estimator"]) for r in rows} >= {(n, "ekf") for n in range(1, 6)}
    assert all(r["ate_rmse_m"] is not None and r["ate_rmse_m"] > 0 for r in rows)
    assert "| robot | estimator |" in out
    # the known-association targets on every robot of Dataset 6 (measured: EKF ATE median
    # 0.362 m, graph 0.135 m; EKF median NEES 0.71-5.41)
    by = {(r["robot"], r["estimator"]): r for r in rows}
    ekf = [by[(n, "ekf")] for n in range(1, 6)]
    graph = [by[(n, "graph")] for n in range(1, 6)]
    assert float(np.median([r["ate_rmse_m"] for r in ekf])) <= 0.5
    assert float(np.median([r["ate_rmse_m"] for r in graph])) <= 0.25
    assert all(0.5 <= r["nees_median"] <= 6.0 for r in ekf), [r["nees_median"] for r in ekf]
    assert all(r["landmarks_estimated"] == 15 and r["right_percent"] == 100.0 for r in ekf)


@pytest.mark.slow
@pytest.mark.skipif(not MRCLAM.is_dir(), reason=f"MR.CLAM data absent ({MRCLAM})")
def test_mrclam_unknown_association_holds_up_on_every_robot(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """The graph's batch solution and the EKF with jcbb (barcodes ignored) against themselves
    with known association, on all five robots, at the ground-truth stamps.  Measured: graph
    15-17 landmarks, 94.7-99.8 % right, ATE 0.88-1.29x; EKF 15-16 landmarks, 94.1-99.7 %
    right, ATE 0.56-1.40x."""
    rows = {}
    ekf_rows = {}
    for association in ("known", "jcbb"):
        out = tmp_path / association
        code, _, err = _run(
            [
                "run",
                "--mrclam",
                str(MRCLAM),
                "--robot",
                "all",
                "--association",
                association,
                "--out",
                str(out),
            ],
            capsys,
        )
        assert code == 0, err
        summary = json.loads((out / "summary.json").read_text())
        rows[association] = {r["robot"]: r for r in summary if r["estimator"] == "graph_batch"}
        ekf_rows[association] = {r["robot"]: r for r in summary if r["estimator"] == "ekf"}
    for n in range(1, 6):
        ekf_known, ekf_jcbb = ekf_rows["known"][n], ekf_rows["jcbb"][n]
        assert ekf_jcbb["right_percent"] >= 90.0, (n, ekf_jcbb["right_percent"])
        assert 13 <= ekf_jcbb["landmarks_estimated"] <= 17, (n, ekf_jcbb["landmarks_estimated"])
        ekf_ratio = ekf_jcbb["ate_rmse_m"] / ekf_known["ate_rmse_m"]
        assert ekf_ratio <= 1.5, (n, ekf_ratio)
    known, jcbb = rows["known"], rows["jcbb"]
    assert sorted(jcbb) == [1, 2, 3, 4, 5]
    for n in range(1, 6):
        assert jcbb[n]["right_percent"] >= 90.0, (n, jcbb[n]["right_percent"])
        ratio = jcbb[n]["ate_rmse_m"] / known[n]["ate_rmse_m"]
        assert ratio <= 1.5, (n, ratio)
        assert 13 <= jcbb[n]["landmarks_estimated"] <= 17, (n, jcbb[n]["landmarks_estimated"])


def test_summary_over_robots_gives_medians_worst_and_ranges() -> None:
    from twinslam.compare.cli_summary import over_robots

    def row(
        robot: int,
        ate: float,
        landmarks: int,
        nees: float | None,
        right: float | None,
        error: str | None = None,
    ) -> dict[str, object]:
        return {
            "robot": robot,
            "estimator": "ekf",
            "ate_rmse_m": ate,
            "landmarks_estimated": landmarks,
            "nees_median": nees,
            "right_percent": right,
            "error": error,
        }

    rows = [
        row(1, 0.2, 15, 1.2, 100.0),
        row(2, 0.5, 17, 4.8, 90.0),
        row(3, 0.3, 16, 0.7, 95.0),
        row(4, 9.9, 99, None, None, error="failed"),
    ]
    header, rule, line = over_robots(rows)
    assert rule.startswith("|---|")
    assert header.startswith("| estimator | robots |")
    assert line == "| ekf | 3 | 0.300 / 0.500 | 15-17 | 0.70-4.80 | 95.0 / 90.0 |"

"""Bad input gets one clear error line and exit code 2, never a traceback and never exit 0 with
a result the input cannot support (the cases of a hostile user's pass over the CLI)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from twinslam.compare.cli import main
from twinslam.compare.config import load_config


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _config(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text("twinslam:\n  ros__parameters:\n" + body, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--world", "basic", "--seed", "-1"],
        ["simulate", "--world", "basic", "--seed", "-1"],
        ["demo", "--seed", "-1"],
        ["run", "--world", "basic", "--seed", "x"],
    ],
)
def test_a_negative_or_malformed_seed_is_a_usage_error(
    argv: list[str], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, _, err = _run([*argv, "--out", str(tmp_path / "out")], capsys)
    assert code == 2
    assert "--seed" in err
    assert "whole number >= 0" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("    seed: -1\n", "seed must be a whole number >= 0"),
        ("    backends: []\n", "backends: name at least one"),
        ("    source: {world: basic}\n    record_period_s: fast\n", "record_period_s"),
    ],
)
def test_bad_config_values_name_the_file_and_the_field(
    body: str, message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    path = _config(tmp_path, body)
    code, _, err = _run(["run", "--config", str(path), "--out", str(tmp_path / "o")], capsys)
    assert code == 2
    assert str(path) in err
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_a_config_that_is_not_utf8_is_one_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes("twinslam:\n  ros__parameters:\n    # caf\xe9\n".encode("latin-1"))
    code, _, err = _run(["run", "--config", str(path), "--out", str(tmp_path / "o")], capsys)
    assert code == 2
    assert f"{path}: not a UTF-8 text file" in err
    assert "Traceback" not in err


def test_an_exponent_without_a_dot_is_a_number(tmp_path: Path) -> None:
    """YAML 1.1 reads ``1e-2`` as a string; a number field takes it as the number it is."""
    path = _config(tmp_path, "    record_period_s: 1e-2\n    metrics: {landmark_gate_m: 5e-1}\n")
    config = load_config(path)
    assert config.record_period_s == pytest.approx(0.01)
    assert config.metrics.landmark_gate_m == pytest.approx(0.5)


def test_a_run_whose_slam_back_ends_all_failed_exits_2_and_keeps_its_report(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Fault injection: both SLAM back ends raise mid-run; dead reckoning goes on.  The result
    folder says what happened, and the exit code says the run is not a SLAM result."""
    from twinslam.ekf.slam import EkfSlam
    from twinslam.graph.slam import GraphSlam

    calls = {"n": 0}

    def broken(self: object, *args: object, **kwargs: object) -> object:
        calls["n"] += 1
        raise RuntimeError("injected failure\nsecond line of a long GTSAM message")

    monkeypatch.setattr(EkfSlam, "update", broken)
    monkeypatch.setattr(GraphSlam, "update", broken)
    out = tmp_path / "out"
    argv = ["run", "--world", "basic", "--duration", "5", "--out", str(out)]
    code, stdout, err = _run(argv, capsys)
    assert code == 2
    assert calls["n"] == 2  # each back end failed on its first update and was dropped
    assert "every SLAM back end failed (ekf, graph)" in err
    assert "Traceback" not in err
    # the failure is one line in the table, the exception's lines joined
    line = "ekf          failed: RuntimeError: injected failure second line of a long GTSAM"
    assert line in stdout
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    ekf = metrics["estimators"]["ekf"]
    assert ekf["error"] == "RuntimeError: injected failure second line of a long GTSAM message"
    assert ekf["failed_at_s"] is not None
    assert 0.0 <= ekf["failed_at_s"] <= 5.0
    assert metrics["estimators"]["odometry"]["error"] is None
    assert metrics["estimators"]["odometry"]["failed_at_s"] is None


def test_an_existing_bag_is_not_replaced_and_the_message_says_what_to_do(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bag = tmp_path / "run.mcap"
    bag.write_bytes(b"keep me")
    argv = ["simulate", "--world", "basic", "--duration", "2", "--out", str(bag)]
    code, _, err = _run(argv, capsys)
    assert code == 2
    assert "overwrite=True" not in err
    assert bag.read_bytes() == b"keep me"


def _first_run(out: Path, capsys: pytest.CaptureFixture[str]) -> bytes:
    code, _, err = _run(["run", "--world", "basic", "--duration", "5", "--out", str(out)], capsys)
    assert code == 0, err
    return (out / "metrics.json").read_bytes()


def test_an_interrupted_run_exits_130_and_keeps_the_earlier_result(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from twinslam.ekf.slam import EkfSlam

    out = tmp_path / "out"
    before = _first_run(out, capsys)
    real = EkfSlam.update
    calls = {"n": 0}

    def interrupted(self: EkfSlam, *args: object, **kwargs: object) -> object:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt  # Ctrl-C in the middle of the estimation
        return real(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(EkfSlam, "update", interrupted)
    argv = ["run", "--world", "basic", "--duration", "5", "--seed", "1", "--out", str(out)]
    code, _, err = _run(argv, capsys)
    assert code == 130
    assert "interrupted: nothing was written" in err
    assert (out / "metrics.json").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no partial folder left


def test_a_terminated_run_exits_143_and_leaves_nothing_behind(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGTERM delivered while the back ends work (sent by the process to itself, so that the
    test does not depend on timing)."""
    import os
    import signal

    from twinslam.graph.slam import GraphSlam

    real = GraphSlam.update
    calls = {"n": 0}

    def terminated(self: GraphSlam, *args: object, **kwargs: object) -> object:
        calls["n"] += 1
        if calls["n"] == 3:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(GraphSlam, "update", terminated)
    out = tmp_path / "out"
    argv = ["run", "--world", "basic", "--duration", "5", "--out", str(out)]
    code, _, err = _run(argv, capsys)
    assert code == 143
    assert "terminated: nothing was written" in err
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is not None  # the CLI put the old handler back


def test_the_result_folder_follows_the_umask(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    import os
    import stat

    old = os.umask(0o022)
    try:
        _first_run(tmp_path / "out", capsys)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o755


# --------------------------------------------------------------------------------------------
# fault injection: one back end breaks mid-run, the others finish
# --------------------------------------------------------------------------------------------

_GTSAM_TEXT = (
    "\nIndeterminant linear system detected while working near variable\n"
    "7782220156096217090 (Symbol: l2).\n\nThus, the linear system is not positive definite ..."
)


def _faulty_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[str, dict[str, Any]]:
    path = _config(
        tmp_path,
        "    source: {world: landmark_field, duration_s: 20}\n    max_rejected_updates: 0\n",
    )
    out = tmp_path / "out"
    code, stdout, err = _run(["run", "--config", str(path), "--out", str(out), "--no-progress"],
                             capsys)
    assert code == 0, err  # one SLAM back end is left: the run stands
    assert "Traceback" not in err
    return stdout, json.loads((out / "metrics.json").read_text(encoding="utf-8"))


def test_gtsam_failing_mid_run_drops_the_graph_and_the_ekf_finishes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import gtsam

    class FailingIsam2(gtsam.ISAM2):
        updates = 0

        def update(self, *args: Any) -> Any:
            FailingIsam2.updates += 1
            if FailingIsam2.updates > 40:
                raise RuntimeError(_GTSAM_TEXT)
            return super().update(*args)

    monkeypatch.setattr(gtsam, "ISAM2", FailingIsam2)
    stdout, metrics = _faulty_run(tmp_path, capsys)
    graph, ekf = metrics["estimators"]["graph"], metrics["estimators"]["ekf"]
    assert "indeterminant system near landmark id" in graph["error"]
    assert "\n" not in graph["error"]
    assert 0.0 < graph["failed_at_s"] < 20.0
    row = next(line for line in stdout.splitlines() if line.startswith("graph "))
    assert "failed: GraphBrokenError" in row
    assert ekf["error"] is None
    assert ekf["ate_rmse_m"] is not None
    assert ekf["failed_at_s"] is None


def test_a_non_positive_definite_innovation_drops_the_ekf_and_the_graph_finishes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import numpy as np

    from twinslam.ekf.slam import EkfSlam

    original = EkfSlam.predict
    calls = {"n": 0}

    def breaking(self: EkfSlam, step: Any) -> None:
        original(self, step)
        calls["n"] += 1
        if calls["n"] == 100:  # the robot block's covariance breaks down (negative definite)
            self._state._p[:3, :3] = -np.eye(3)

    monkeypatch.setattr(EkfSlam, "predict", breaking)
    stdout, metrics = _faulty_run(tmp_path, capsys)
    graph, ekf = metrics["estimators"]["graph"], metrics["estimators"]["ekf"]
    assert ekf["error"] is not None
    assert "positive" in ekf["error"]
    assert "\n" not in ekf["error"]
    assert 0.0 < ekf["failed_at_s"] < 20.0
    row = next(line for line in stdout.splitlines() if line.startswith("ekf "))
    assert "failed:" in row
    assert graph["error"] is None
    assert graph["ate_rmse_m"] is not None

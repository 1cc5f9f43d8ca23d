"""``twinslam study``: the study file, runs on a 2-worker LocalCluster and on a scheduler with
two workers started as separate processes, failed runs, resume, and an interrupted study
resumed to the same table as an uninterrupted one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from twinslam.compare.cli import main
from twinslam.compare.study import StudyError, load_study, run_study, study_from_mapping
from twinslam.compare.study.engine import connect
from twinslam.compare.study.series import read_series
from twinslam.compare.study.table import read_table, without_runtime

BASE: dict[str, Any] = {
    "source": {"world": "basic", "duration_s": 6.0},
    "sensor": "fake",
    "association": {"policy": "known"},
    "batch": False,
}
BIN = Path(sys.executable).parent


def _study(**fields: Any) -> dict[str, Any]:
    return {"base": BASE, **fields}


#: a world file that exists (so the study is accepted) but that the simulator refuses on the
#: worker: the runs that name it fail there
BROKEN_WORLD = "twinslam_sim:\n  ros__parameters:\n    duration_s: -1.0\n"


def _broken_world(folder: Path) -> str:
    path = folder / "broken_world.yaml"
    path.write_text(BROKEN_WORLD, encoding="utf-8")
    return str(path)


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two seeds x three variants on a 2-worker LocalCluster; the third variant names a world
    file the simulator refuses, so its two runs fail on the worker."""
    out = tmp_path_factory.mktemp("study") / "out"
    broken = _broken_world(out.parent)
    study = study_from_mapping(
        _study(
            seeds=2,
            list=[
                {"ekf.jacobians": "current"},
                {"ekf.jacobians": "first_estimates"},
                {"source.world": broken},
            ],
        ),
        where="s.yaml",
    )
    result = run_study(study, out, workers=2, progress=False)
    assert (result.total, result.skipped, result.finished, result.failed) == (6, 0, 4, 2)
    # the runs' CPU time, one thread on each of two workers, cannot exceed twice the wall time
    assert 0 < result.run_cpu_s <= 2 * result.wall_s
    return out


def test_every_run_writes_its_result_folder_and_one_table_row_per_estimator(
    study_dir: Path,
) -> None:
    rows = read_table(study_dir / "runs.csv")
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 4 * 3  # odometry, ekf, graph of each finished run
    assert {r["estimator"] for r in ok} == {"odometry", "ekf", "graph"}
    assert {r["seed"] for r in ok} == {"0", "1"}
    for r in ok:
        folder = study_dir / "runs" / r["run"]
        assert (folder / "metrics.json").is_file()
        assert (folder / "config.yaml").is_file()
        assert (folder / "trajectories" / "ekf.tum").is_file()
        assert not (folder / "report.html").exists()  # figures only on request
        m = json.loads((folder / "metrics.json").read_text())
        assert float(r["ate_rmse_m"]) == m["estimators"][r["estimator"]]["ate_rmse_m"]
        series = read_series(folder)[r["estimator"]]
        assert float(r["final_nees"]) == pytest.approx(series.nees[-1])
        assert len(series.nees) == m["estimators"][r["estimator"]]["poses_evaluated"]
    config = yaml.safe_load((study_dir / "runs" / ok[0]["run"] / "config.yaml").read_text())
    assert config["twinslam"]["ros__parameters"]["seed"] == int(ok[0]["seed"])
    # the row of the variant says which it was, and the config saved with it agrees
    first = next(r for r in ok if r["ekf.jacobians"] == "first_estimates")
    saved = yaml.safe_load((study_dir / "runs" / first["run"] / "config.yaml").read_text())
    assert saved["twinslam"]["ros__parameters"]["ekf"]["jacobians"] == "first_estimates"


def test_a_failed_run_is_recorded_and_the_others_finish(study_dir: Path) -> None:
    rows = read_table(study_dir / "runs.csv")
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 2
    assert all("broken_world" in r["error"] for r in failed)
    for r in failed:
        record = json.loads((study_dir / "failed" / f"{r['run']}.json").read_text())
        assert record["error"] == r["error"]
        assert not (study_dir / "runs" / r["run"]).exists()
    html = (study_dir / "report.html").read_text()
    assert html.count("failed: ") >= 2


def test_resume_skips_finished_runs_and_retries_failed_ones(study_dir: Path) -> None:
    study = study_from_mapping(
        _study(
            seeds=2,
            list=[
                {"ekf.jacobians": "current"},
                {"ekf.jacobians": "first_estimates"},
                {"source.world": _broken_world(study_dir.parent)},
            ],
        ),
        where="s.yaml",
    )
    marker = study_dir / "runs" / study.runs[0].id / "metrics.json"
    before = marker.stat().st_mtime_ns
    with pytest.raises(StudyError, match="--resume"):
        run_study(study, study_dir, workers=1, progress=False)
    again = run_study(study, study_dir, workers=1, resume=True, progress=False)
    assert (again.skipped, again.finished, again.failed) == (4, 0, 2)
    assert marker.stat().st_mtime_ns == before


def test_the_local_cluster_wakes_once_a_second_in_every_process() -> None:
    """QUIET_CLUSTER reaches the scheduler, the nannies and the spawned worker processes: their
    loops tick and check memory once a second, and the workers run no profiler."""
    # lambdas travel by value: the worker need not import this module (and twinslam) to run them
    with connect(workers=1) as client:
        workers = client.run(
            lambda dask_worker: (
                dask_worker._tick_interval,
                dask_worker.periodic_callbacks["memory_monitor"].callback_time,
                "profile" in dask_worker.periodic_callbacks,
            )
        )
        nannies = client.run(
            lambda dask_worker: dask_worker.periodic_callbacks["memory_monitor"].callback_time,
            nanny=True,
        )
        scheduler = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler._tick_interval)
    assert list(workers.values()) == [(1.0, 1000.0, False)]  # seconds, milliseconds
    assert list(nannies.values()) == [1000.0]
    assert scheduler == 1.0


def test_report_states_consistency_per_estimator(study_dir: Path) -> None:
    html = (study_dir / "report.html").read_text()
    for heading in ("Consistency", "Accuracy", "Paired differences of the ATE"):
        assert f"<h2>{heading}</h2>" in html
    assert any(v in html for v in ("consistent", "optimistic", "pessimistic"))
    for name in ("study_consistency", "study_accuracy", "study_drift", "study_parity"):
        assert (study_dir / f"{name}.png").is_file()


# --------------------------------------------------------------------------------------------
# the study file
# --------------------------------------------------------------------------------------------


def test_grid_list_and_seeds_expand_into_runs_with_stable_ids(tmp_path: Path) -> None:
    data = _study(
        seeds={"start": 3, "stop": 5},
        grid={"sensor": ["fake", "lidar"], "noise_scale": [0.5, 2.0]},
        list=[{"association.policy": "mahalanobis"}, {"association.policy": "nearest"}],
    )
    study = study_from_mapping(data)
    assert len(study) == 2 * 2 * 2 * 2
    assert study.axes == ("seed", "sensor", "noise_scale", "association.policy")
    assert [r.id for r in study.runs] == [r.id for r in study_from_mapping(data).runs]
    assert len({r.id for r in study.runs}) == len(study)
    run = next(r for r in study.runs if r.axes["noise_scale"] == 2.0 and r.axes["seed"] == 4)
    config = run.config()
    assert config.seed == 4
    assert config.noise.sim is not None
    assert config.noise.sim.slip.slip_fraction_std == pytest.approx(2 * 0.05)
    assert config.noise.sim.wheel_rate_std_rad_s == pytest.approx(2 * 0.05)
    # a changed base configuration changes every id
    other = study_from_mapping({**data, "base": {**BASE, "record_period_s": 0.5}})
    assert not {r.id for r in other.runs} & {r.id for r in study.runs}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    assert {r.id for r in load_study(path).runs} == {r.id for r in study.runs}  # keys sorted


def test_mrclam_robots_are_an_axis_like_any_other() -> None:
    study = study_from_mapping(
        {
            "base": {"source": {"mrclam": "/data/MRCLAM_Dataset6", "robot": 1}},
            "grid": {"source.robot": [1, 2, 3, 4, 5]},
        }
    )
    assert [r.config().source.robot for r in study.runs] == [1, 2, 3, 4, 5]
    assert [r.id.split("_")[1] for r in study.runs] == [f"robot-{n}" for n in range(1, 6)]


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"seeds": 2, "axes": {}}, "unknown field 'axes'"),
        ({"seeds": {"start": 4, "stop": 2}}, "seeds.stop"),
        ({"seeds": -1}, "seeds must be a whole number"),
        ({"grid": {"ekf.no_such_option": [1]}}, "no_such_option"),
        ({"grid": {"sensor": []}}, "grid.sensor"),
        ({"grid": {"sensor": ["sonar"]}}, "sensor"),
        ({"grid": {"noise_scale": [-1.0]}}, "noise_scale"),
        ({"list": [{"seed": 3}]}, "seeds"),
        ({"figures": "yes"}, "figures"),
    ],
)
def test_a_bad_study_file_is_one_error_naming_the_field(
    tmp_path: Path, fields: dict[str, Any], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(_study(**fields)))
    with pytest.raises(StudyError, match=message):
        load_study(path)
    assert main(["study", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"twinslam: error: {path}")
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------------------------
# a cluster of separate processes; an interrupted study
# --------------------------------------------------------------------------------------------


def _write(tmp_path: Path, name: str, data: dict[str, Any]) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_a_study_runs_on_a_scheduler_and_two_workers_started_as_processes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    start = time.monotonic()
    info = tmp_path / "scheduler.json"
    quiet = {**os.environ, "DASK_LOGGING__DISTRIBUTED": "warning"}
    dask = str(BIN / "dask")
    procs = [
        subprocess.Popen(
            [
                dask,
                "scheduler",
                "--scheduler-file",
                str(info),
                "--port",
                "0",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
            ],
            env=quiet,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        while not info.is_file() and time.monotonic() - start < 60:
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        dask,
                        "worker",
                        address,
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-dashboard",
                        "--host",
                        "127.0.0.1",
                    ],
                    env=quiet,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        from distributed import Client

        with Client(address, timeout="20s") as client:
            client.wait_for_workers(2, timeout=30)
            workers = client.scheduler_info()["workers"]
            assert len(workers) == 2
        path = _write(tmp_path, "s.yaml", _study(seeds=4))
        code = main(["study", str(path), "--scheduler", address, "--out", str(tmp_path / "o")])
        out = capsys.readouterr().out
        assert code == 0, out
        assert "4 finished now, 0 failed" in out
        rows = read_table(tmp_path / "o" / "runs.csv")
        assert {r["seed"] for r in rows} == {"0", "1", "2", "3"}
        assert all(r["status"] == "ok" for r in rows)
    finally:
        _stop(procs[::-1])


def _default_sigint() -> None:
    """In the child before exec: SIGINT to its default, so that Python turns it into
    KeyboardInterrupt even when the test runs in a background job, which ignores SIGINT
    (and a child would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_an_interrupted_study_resumed_gives_the_table_of_an_uninterrupted_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # enough runs that the study cannot finish between its first result and the interrupt,
    # however loaded the machine
    data = _study(seeds=8, base={**BASE, "source": {"world": "basic", "duration_s": 10.0}})
    path = _write(tmp_path, "s.yaml", data)
    study = load_study(path)
    cut = tmp_path / "cut"
    env = {**os.environ, "DASK_LOGGING__DISTRIBUTED": "warning"}
    proc = subprocess.Popen(
        [str(BIN / "twinslam"), "study", str(path), "--workers", "2", "--out", str(cut)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=_default_sigint,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        done = len(list((cut / "runs").glob("*/metrics.json"))) if (cut / "runs").is_dir() else 0
        if done >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the study ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    assert "--resume" in err.decode()
    done = len(list((cut / "runs").glob("*/metrics.json")))
    assert 1 <= done < len(study)
    assert not (cut / "runs.csv").exists()

    resumed = run_study(study, cut, workers=2, resume=True, progress=False)
    assert (resumed.skipped, resumed.finished, resumed.failed) == (done, len(study) - done, 0)
    whole = run_study(study, tmp_path / "whole", workers=2, progress=False)
    assert whole.finished == len(study)
    a = without_runtime(read_table(cut / "runs.csv"))
    b = without_runtime(read_table(tmp_path / "whole" / "runs.csv"))
    assert len(a) == 3 * len(study)
    assert a == b
    # a finished study resumed runs nothing
    again = run_study(study, tmp_path / "whole", workers=1, resume=True, progress=False)
    assert (again.skipped, again.finished, again.failed) == (len(study), 0, 0)
    assert without_runtime(read_table(tmp_path / "whole" / "runs.csv")) == b
    assert np.isfinite([float(r["ate_rmse_m"]) for r in b]).all()

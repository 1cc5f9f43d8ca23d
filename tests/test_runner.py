"""The runner's boundaries: sources are adapters asked through one table, back ends declare
their capabilities as protocols asked by type, and a saved configuration reproduces a run."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from tests.metrics_json import without_runtimes
from twinslam.compare.config import SourceConfig
from twinslam.compare.runner import run
from twinslam.compare.sources import SOURCES
from twinslam.frontend.backend import BatchSolution, Diagnostics, Smoother
from twinslam.frontend.dead_reckoning import OdometryOnly
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.pipeline import FrontEnd
from twinslam.sim.run import simulate

ROOT = Path(__file__).resolve().parents[1]


def test_no_part_of_compare_branches_on_the_kind_of_source() -> None:
    offenders = [
        f"{path.name}:{n}"
        for path in sorted((ROOT / "compare").glob("*.py"))
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if re.search(r"\bkind\s*[!=]=", line)
    ]
    assert offenders == []


def test_every_source_kind_has_an_adapter() -> None:
    kinds = {
        SourceConfig(world="basic").kind,
        SourceConfig(bag="x.mcap").kind,
        SourceConfig(mrclam="d", robot=1).kind,
    }
    assert kinds == set(SOURCES)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({}, "exactly one of world, bag, mrclam"),
        ({"world": "basic", "bag": "x.mcap"}, "exactly one"),
        ({"world": "basic", "robot": 2}, "source.robot applies to a MR.CLAM source only"),
        ({"mrclam": "d", "scan_topic": "/scan"}, "source.scan_topic applies to a bag source"),
        ({"mrclam": "d"}, "source.robot: a MR.CLAM source needs it"),
        ({"bag": "x.mcap", "duration_s": -1.0}, "duration_s"),
    ],
)
def test_source_options_are_checked_by_kind(values: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        SourceConfig(**values)  # type: ignore[arg-type]


def test_duration_applies_to_every_source() -> None:
    for values in ({"world": "basic"}, {"bag": "x.mcap"}, {"mrclam": "d", "robot": 1}):
        assert SourceConfig(**values, duration_s=5.0).duration_s == 5.0


class _Counting(OdometryOnly):
    """Dead reckoning that declares two capabilities: diagnostics and a batch solution."""

    name = "counting"

    def diagnostics(self) -> Mapping[str, float]:
        return {"predicts": float(len(self.trajectory()))}

    def batch(self) -> BatchSolution:
        return BatchSolution(
            tuple(self.trajectory()), self.estimate(), {"iterations": 1.0}, ((1, 0, 6),)
        )


def test_capabilities_are_asked_by_type_not_by_name() -> None:
    rec = simulate("basic", 0, duration_s=5.0)
    backend = _Counting(initial_pose=rec.initial_pose, initial_cov=np.eye(3) * 1e-6)
    assert isinstance(backend, Diagnostics)
    assert isinstance(backend, Smoother)
    result = run(rec, FrontEnd(rec, sensor="fake"), [backend], progress=False)
    assert set(result.estimators) == {"counting", "counting_batch"}
    assert result.estimators["counting"].diagnostics["predicts"] > 1
    batch = result.estimators["counting_batch"]
    assert batch.extra == {"iterations": 1.0, "reassociated": 1}
    assert batch.reassociated == ((1, 0, 6),)
    plain = OdometryOnly(initial_pose=rec.initial_pose, initial_cov=np.eye(3) * 1e-6)
    assert not isinstance(plain, Smoother)
    assert set(run(rec, FrontEnd(rec, sensor="fake"), [plain], progress=False).estimators) == {
        "odometry"
    }


def test_shared_association_is_explicit_wiring() -> None:
    rec = simulate("basic", 0, duration_s=2.0)

    def odo(name: str) -> OdometryOnly:
        b = OdometryOnly(initial_pose=rec.initial_pose, initial_cov=np.eye(3) * 1e-6)
        b.name = name
        return b

    frontend = FrontEnd(rec, sensor="fake")
    with pytest.raises(ConfigError, match="no back end named 'ekf'"):
        run(rec, frontend, [odo("graph")], association_from={"graph": "ekf"}, progress=False)
    with pytest.raises(ConfigError, match="must come before"):
        run(
            rec,
            frontend,
            [odo("graph"), odo("ekf")],
            association_from={"graph": "ekf"},
            progress=False,
        )


def test_rerun_from_the_saved_config_reproduces_a_simulated_run(tmp_path: Path) -> None:
    from twinslam.compare.cli import main

    first, second = tmp_path / "first", tmp_path / "second"
    argv = ["run", "--world", "basic", "--duration", "20", "--association", "mahalanobis"]
    assert main([*argv, "--seed", "3", "--out", str(first)]) == 0
    assert main(["run", "--config", str(first / "config.yaml"), "--out", str(second)]) == 0
    a = json.loads((first / "metrics.json").read_text(encoding="utf-8"))
    b = json.loads((second / "metrics.json").read_text(encoding="utf-8"))
    assert without_runtimes(a) == without_runtimes(b)
    # the noise models the simulator supplied are written into the saved configuration
    saved = (first / "config.yaml").read_text(encoding="utf-8")
    assert "wheel:" in saved
    assert "slip_fraction_std" in saved

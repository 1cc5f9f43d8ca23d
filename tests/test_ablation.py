"""``twinslam ablation``: the table's figures on a short corridor run, the corner angles of a
map, and the report rendering offline in headless Chromium like the run report."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from tests.test_report_browser import CHECK, CHROMIUM, _rendered_images
from twinslam.compare.ablation import corner_angle_errors_deg
from twinslam.compare.cli import main
from twinslam.frontend.landmarks import LandmarkKind, TrueLandmarks
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import Estimate


def test_corner_angles_of_a_map() -> None:
    ring = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]])
    truth = TrueLandmarks(np.arange(4), ring.copy(), np.zeros(4),
                          np.full(4, int(LandmarkKind.CORNER)))
    sheared = ring + np.array([[0.0, 0.0], [0.0, 0.0], [0.1, 0.0], [0.1, 0.0]])
    est = Estimate(0, Pose2.identity(), np.eye(3), np.arange(4), sheared, np.zeros((4, 2, 2)))
    pairs = tuple((i, i) for i in range(4))
    errors = corner_angle_errors_deg(est, pairs, truth, (ring,))
    shear = math.degrees(math.atan2(0.1, 2.0))
    np.testing.assert_allclose(np.sort(np.abs(errors)), [shear] * 4, atol=1e-9)
    # a vertex is scored only with both neighbours mapped
    assert len(corner_angle_errors_deg(est, pairs[:3], truth, (ring,))) == 1


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")
def test_ablation_report_renders_and_every_figure_loads(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    out = tmp_path / "ablation"
    code = main(["ablation", "--world", "corridor", "--seed", "3", "--duration", "15",
                 "--out", str(out), "--no-progress"])
    assert code == 0
    assert "report:" in capsys.readouterr().out
    table = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    rows = {(r["variant"], r["estimator"]): r for r in table["rows"]}
    assert set(rows) == {("propagation", "odometry")} | {
        (v, e) for v in ("landmarks", "compass") for e in ("ekf", "graph", "graph_batch")
    }
    assert rows[("compass", "ekf")]["mapped"] > 0
    assert rows[("propagation", "odometry")]["mapped"] == 0
    for variant in ("landmarks", "compass"):
        assert (out / variant / "report.html").is_file()
        assert (out / variant / "config.yaml").is_file()
    html = (out / "ablation.html").read_text(encoding="utf-8")
    assert "<script" not in html
    assert "http://" not in html
    assert "https://" not in html
    figures = re.findall(r'<img src="([^"]+)"', html)
    assert set(figures) == {"map_ekf.png", "map_graph.png", "loop_closure.png"}
    page = out / "check.html"
    page.write_text(html.replace("</body>", CHECK + "</body>"), encoding="utf-8")
    assert _rendered_images(page, tmp_path / "profile") == (3, 3)

"""The study report renders offline in headless Chromium and every figure on it loads (the
check of tests/test_report_browser.py on a study folder)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.test_report_browser import CHECK, CHROMIUM, _rendered_images
from twinslam.compare.study import study_from_mapping
from twinslam.compare.study.report import write_report
from twinslam.compare.study.table import write_table
from twinslam.compare.study.worker import run_one

pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="chromium is not installed (apt-get install chromium; .ci/run installs it)",
)


def test_study_report_renders_and_every_figure_loads(tmp_path: Path) -> None:
    study = study_from_mapping(
        {
            "base": {
                "source": {"world": "basic", "duration_s": 6.0},
                "sensor": "fake",
                "association": {"policy": "known"},
                "batch": False,
            },
            "seeds": 3,
            "grid": {"noise_scale": [0.5, 1.0]},
        }
    )
    out = tmp_path / "study"
    for spec in study.runs:  # the worker's function, in this process: no cluster needed here
        assert run_one(spec, str(out)).ok
    write_table(study, out)
    page = write_report(study, out)
    html = page.read_text(encoding="utf-8")
    assert "<script" not in html
    assert "http://" not in html
    assert "https://" not in html
    figures = re.findall(r'<img src="([^"]+)"', html)
    assert set(figures) == {
        "study_consistency.png",
        "study_accuracy.png",
        "study_paired.png",
        "study_drift.png",
        "study_parity.png",
        "study_axes.png",
    }
    check = out / "check.html"
    check.write_text(html.replace("</body>", CHECK + "</body>"), encoding="utf-8")
    assert _rendered_images(check, tmp_path / "profile") == (len(figures), len(figures))

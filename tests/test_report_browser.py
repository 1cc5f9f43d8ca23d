"""report.html renders offline in headless Chromium and every figure on it loads.

The report itself holds no script.  The test writes a copy of it beside the original with a
small script appended that, on the window's ``load`` event (after every image has loaded or
failed), stamps the count of images with a decoded bitmap onto ``<body>``; Chromium's
``--dump-dom`` prints the DOM after that.  A copy with one broken image shows the check fails
when a figure is missing.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from twinslam.compare.report import evaluate
from twinslam.compare.results import write_result_folder
from twinslam.compare.runner import run
from twinslam.frontend.dead_reckoning import OdometryOnly
from twinslam.frontend.pipeline import FrontEnd
from twinslam.sim.run import simulate

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="chromium is not installed (apt-get install chromium; .ci/run installs it)",
)

CHECK = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; });
  document.body.setAttribute("data-images", ok.length + "/" + imgs.length);
});
</script>"""


def _rendered_images(page: Path, profile: Path) -> tuple[int, int]:
    assert CHROMIUM is not None
    proc = subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={profile}",
            "--allow-file-access-from-files",
            "--virtual-time-budget=10000",
            "--dump-dom",
            page.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    match = re.search(r'data-images="(\d+)/(\d+)"', proc.stdout)
    assert match, f"no result in the dumped DOM (chromium stderr: {proc.stderr[-500:]})"
    return int(match.group(1)), int(match.group(2))


def test_report_renders_and_every_figure_loads(tmp_path: Path) -> None:
    rec = simulate("basic", 0, duration_s=10.0)
    backend = OdometryOnly(initial_pose=rec.initial_pose, initial_cov=np.eye(3) * 1e-6)
    result = run(rec, FrontEnd(rec, sensor="fake"), [backend], progress=False)
    folder = write_result_folder(evaluate(result), tmp_path / "out", config_yaml="seed: 0\n")
    html = folder.report.read_text(encoding="utf-8")
    assert "<script" not in html  # opens offline, no scripts, nothing remote
    assert "http://" not in html
    assert "https://" not in html
    figures = re.findall(r'<img src="([^"]+)"', html)
    assert set(figures) == {
        "trajectories.png",
        "map.png",
        "errors.png",
        "consistency.png",
        "drift.png",
    }

    page = folder.path / "check.html"
    page.write_text(html.replace("</body>", CHECK + "</body>"), encoding="utf-8")
    loaded, total = _rendered_images(page, tmp_path / "profile")
    assert (loaded, total) == (len(figures), len(figures))

    broken = folder.path / "broken.html"
    broken.write_text(
        html.replace("</body>", '<img src="missing.png">' + CHECK + "</body>"), encoding="utf-8"
    )
    loaded, total = _rendered_images(broken, tmp_path / "profile2")
    assert (loaded, total) == (len(figures), len(figures) + 1)

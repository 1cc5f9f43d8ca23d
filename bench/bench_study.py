"""What the study machinery costs and what two workers gain, measured in one process.

The same N runs (seeds 0 .. N-1 of one world, lidar cylinders, Mahalanobis association, no
figures) three ways:

- ``plain``: a loop of :func:`twinslam.compare.results.execute` in this process, each run into
  its own result folder: what a user's own serial loop over ``twinslam run`` costs;
- ``study, 1 worker``: :func:`twinslam.compare.study.run_study` on a LocalCluster of one worker
  process (cluster start, task submission, ``series.npz``, the table; no report): the per-run
  overhead of the study machinery is ``(study_1 - plain) / N`` against ``plain / N``;
- ``study, 2 workers``: the same on two worker processes: the speed-up is ``plain / study_2``.

The three are run in this order in one invocation, so that they see the same machine; on a
machine shared with other work the figures are only as steady as its load.  Usage::

    python bench/bench_study.py [--runs 40] [--world basic] [--duration S]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from twinslam.compare.results import execute
from twinslam.compare.study import run_study, study_from_mapping


def _study(runs: int, world: str, duration_s: float | None) -> Any:
    source: dict[str, Any] = {"world": world}
    if duration_s is not None:
        source["duration_s"] = duration_s
    return study_from_mapping(
        {
            "base": {
                "source": source,
                "sensor": "lidar",
                "association": {"policy": "mahalanobis"},
                "backends": ["odometry", "ekf", "graph"],
                "batch": False,
            },
            "seeds": runs,
        },
        where="bench_study",
    )


def _line(what: str, seconds: float, n: int) -> None:
    print(f"{what + ':':30s}{seconds:8.1f} s  ({seconds / n:.2f} s per run)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--world", default="basic")
    parser.add_argument("--duration", type=float, default=None, help="seconds of each run")
    a = parser.parse_args()
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
    study = _study(a.runs, a.world, a.duration)
    n = len(study)
    print(f"{n} runs of {a.world} (lidar, mahalanobis, odometry + ekf + graph, no figures)")
    with tempfile.TemporaryDirectory(prefix="bench_study.") as tmp:
        root = Path(tmp)
        start = time.perf_counter()
        for spec in study.runs:
            execute(spec.config(), root / "plain" / spec.id, progress=False, figures=False)
        plain = time.perf_counter() - start
        _line("plain serial loop of execute", plain, n)

        one = run_study(study, root / "one", workers=1, progress=False, report=False)
        assert one.failed == 0, "a run failed"
        _line("study, 1 worker", one.wall_s, n)
        two = run_study(study, root / "two", workers=2, progress=False, report=False)
        assert two.failed == 0, "a run failed"
        _line("study, 2 workers", two.wall_s, n)
    overhead = (one.wall_s - plain) / n
    print(
        f"per-run overhead of the study machinery: {overhead:+.3f} s = "
        f"{100 * overhead / (plain / n):+.1f} % of a plain run (target < 5 %)"
    )
    print(
        f"speed-up of 2 workers: {plain / two.wall_s:.2f}x over the plain serial loop, "
        f"{one.wall_s / two.wall_s:.2f}x over 1 worker (target >= 1.8x)"
    )


if __name__ == "__main__":
    main()

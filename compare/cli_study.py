"""``twinslam study STUDY.yaml [--scheduler ADDRESS] [--workers N] [--out DIR] [--resume]``.

Parses the options and calls :func:`twinslam.compare.study.run_study`.  Exit codes: 0 every run
finished, 1 some runs failed (each recorded in ``DIR/failed/``; the others finished), 2 a bad
study file or option, 130 interrupted (Ctrl-C) and 143 terminated (SIGTERM): the finished runs
are kept and ``--resume`` continues.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

EXIT_FAILED_RUNS = 1


class _Terminated(KeyboardInterrupt):
    """SIGTERM during a study: stops it like Ctrl-C (finished runs kept), exit code 143."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {value}")
    return value


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "study",
        help="run a Monte Carlo study (many runs) on dask.distributed and write its report",
        description="Run every run of STUDY.yaml on a Dask cluster (a local one by default), "
        "each into DIR/runs/<id>/, then write DIR/runs.csv and DIR/report.html.",
    )
    p.add_argument("study", type=Path, help="the study file (base config and axes)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (tcp://host:8786); default: a local cluster",
    )
    p.add_argument(
        "--workers",
        type=_workers,
        help="worker processes of the local cluster (default: one per core)",
    )
    p.add_argument("--out", type=Path, default=None, help="study folder (default: results/NAME)")
    p.add_argument(
        "--resume", action="store_true", help="continue a study in --out: skip finished runs"
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None)
    g.add_argument("--no-progress", dest="progress", action="store_false")


def command(a: argparse.Namespace) -> int:
    from twinslam.compare.study import load_study, run_study

    if a.verbose == 0:
        # dask logs every worker's start and stop at INFO; the environment variable reaches the
        # worker processes too (Dask reads DASK_* variables when it is imported)
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
        logging.getLogger("distributed").setLevel(logging.WARNING)
    study = load_study(a.study)
    out = a.out if a.out is not None else Path("results") / study.name
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        result = run_study(
            study,
            out,
            scheduler=a.scheduler,
            workers=a.workers,
            resume=a.resume,
            progress=a.progress,
        )
    except KeyboardInterrupt as exc:
        stopped = "terminated" if isinstance(exc, _Terminated) else "interrupted"
        print(
            f"twinslam: {stopped}: finished runs are kept in {out}; --resume continues the study",
            file=sys.stderr,
        )
        return 143 if isinstance(exc, _Terminated) else 130
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    print(
        f"study {study.name}: {result.total} runs, {result.skipped} finished before, "
        f"{result.finished} finished now, {result.failed} failed ({result.wall_s:.1f} s; "
        f"CPU of the runs {result.run_cpu_s:.1f} s)"
    )
    print(f"table: {result.table}")
    if result.report is not None:
        print(f"report: {result.report}")
    if result.failed:
        print(f"failed runs: {result.folder / 'failed'}", file=sys.stderr)
        return EXIT_FAILED_RUNS
    return 0


__all__ = ["add_parser", "command"]

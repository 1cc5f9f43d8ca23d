"""A study on dask.distributed: one task per run, results that survive, a table and a report.

:func:`run_study` connects to a cluster, a ``LocalCluster`` with one single-threaded worker
process per core by default or an existing scheduler at ``tcp://host:port`` (the same code
from there on), submits every run not yet finished as one task of
:func:`twinslam.compare.study.worker.run_one` (work is spread per run, not per step; a task
carries the run's options, the worker simulates or reads the recording itself, and what comes
back is a small :class:`RunOutcome`), shows progress with the finished and failed counts and an
ETA, and finally gathers the table (:mod:`twinslam.compare.study.table`) and the report
(:mod:`twinslam.compare.study.report`).

The study folder::

    DIR/study.yaml          the study file as given
    DIR/runs/<id>/          one result folder per finished run (written atomically)
    DIR/failed/<id>.json    the error of each failed run
    DIR/runs.csv            one row per run and estimator
    DIR/report.html         the study report, PNG figures beside it

``resume=True`` skips every run with a result folder and runs the rest (failed runs again);
a finished study resumed runs nothing and only writes the table and the report again.
"""

from __future__ import annotations

import logging
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinslam.compare.study.spec import RunSpec, Study, StudyError
from twinslam.compare.study.table import write_table
from twinslam.compare.study.worker import (
    FAILED,
    RUNS,
    RunOutcome,
    atomic_write_text,
    finished,
    record_failure,
    run_one,
)

log = logging.getLogger(__name__)

STUDY_MARKER = "study.yaml"

#: Dask settings of the study's LocalCluster.  A run is one long pure-Python task, and every
#: wake-up of a worker's event loop takes the GIL from it; Dask's defaults suit many short
#: tasks watched on a dashboard.  ``dask worker`` on other machines takes the same settings as
#: environment variables (``DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s`` and so on).
QUIET_CLUSTER: dict[str, Any] = {
    # the statistical profiler samples the running task's stack every 10 ms
    "distributed.worker.profile.enabled": False,
    # every server (scheduler, nanny, worker) wakes every 20 ms to measure its loop's latency;
    # the warning about an unresponsive loop (after 3 s) still works with one tick a second
    "distributed.admin.tick.interval": "1s",
    # the worker's spill/pause and the nanny's terminate checks read the process's memory
    # every 100 ms; a run's memory grows over seconds, not milliseconds
    "distributed.worker.memory.monitor-interval": "1s",
}


@dataclass(frozen=True)
class StudyResult:
    """What a study did: runs in the study, skipped as finished, finished now, failed now."""

    folder: Path
    total: int
    skipped: int
    finished: int
    failed: int
    table: Path
    report: Path | None
    wall_s: float
    run_cpu_s: float
    """CPU time of the runs done now, summed over the threads that ran them (RunOutcome.cpu_s)."""


def check_study_folder(out: Path, *, resume: bool) -> None:
    """Refuse a file, a non-empty folder that is no study, and an existing study unless
    ``resume`` (so that nothing is replaced by accident)."""
    if out.exists() and not out.is_dir():
        raise StudyError(f"{out}: exists and is not a folder; choose another --out")
    if not out.is_dir() or not any(out.iterdir()):
        return
    if not (out / STUDY_MARKER).is_file():
        raise StudyError(
            f"{out}: folder is not empty and holds no {STUDY_MARKER}; choose another --out"
        )
    if not resume:
        raise StudyError(f"{out}: holds a study already; pass --resume to continue it")


@contextmanager
def connect(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler`` if given, else to a new ``LocalCluster`` of
    ``workers`` single-threaded worker processes (default: one per core)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise StudyError("--workers applies to a local cluster only, not with --scheduler")
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise StudyError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise StudyError(f"--workers must be at least 1, got {n}")
    import dask

    with dask.config.set(QUIET_CLUSTER):
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_study(
    study: Study,
    out: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    progress: bool | None = None,
    report: bool = True,
) -> StudyResult:
    """Run ``study`` into ``out`` (module docstring); returns the counts.  A run that fails is
    recorded and the others go on; Ctrl-C stops the study, keeping every finished run."""
    start = time.perf_counter()
    out = Path(out).resolve()
    check_study_folder(out, resume=resume)
    (out / RUNS).mkdir(parents=True, exist_ok=True)
    (out / FAILED).mkdir(exist_ok=True)
    _remove_partials(out / RUNS)
    atomic_write_text(out / STUDY_MARKER, study.text)
    todo = [s for s in study.runs if not finished(out, s.id)]
    skipped = len(study.runs) - len(todo)
    if skipped:
        log.info("%d of %d runs finished before: skipped", skipped, len(study.runs))
    counts = [0, 0]
    run_cpu_s = 0.0
    if todo:
        with connect(scheduler, workers) as client, _progress(len(todo), progress) as tick:
            for outcome in _submit(client, todo, out, study.figures):
                counts[0 if outcome.ok else 1] += 1
                run_cpu_s += outcome.cpu_s
                tick(outcome)
    table = write_table(study, out)
    page = None
    if report:
        from twinslam.compare.study.report import write_report

        page = write_report(study, out)
    return StudyResult(
        folder=out,
        total=len(study.runs),
        skipped=skipped,
        finished=counts[0],
        failed=counts[1],
        table=table,
        report=page,
        wall_s=time.perf_counter() - start,
        run_cpu_s=run_cpu_s,
    )


def _submit(client: Any, todo: Sequence[RunSpec], out: Path, figures: bool) -> Iterator[RunOutcome]:
    """Submit every run; yield each outcome as it finishes.  A task that dies with its worker
    (the scheduler gives up after its allowed failures) is recorded as failed here."""
    from distributed import as_completed

    futures = client.map(
        run_one,
        list(todo),
        study_dir=str(out),
        figures=figures,
        key=[f"twinslam-run-{s.id}" for s in todo],
        pure=False,
    )
    by_key = {f.key: s for f, s in zip(futures, todo, strict=True)}
    try:
        for future in as_completed(futures):
            try:
                outcome: RunOutcome = future.result()
            except Exception as exc:
                spec = by_key[future.key]
                message = f"{type(exc).__name__}: {exc}".splitlines()[0]
                record_failure(out, spec, message)
                outcome = RunOutcome(spec.id, False, message, 0.0, 0.0)
            yield outcome
    finally:
        client.cancel(futures)


@contextmanager
def _progress(total: int, show: bool | None) -> Iterator[Callable[[RunOutcome], None]]:
    """A rich progress bar on a terminal (finished/failed counts, ETA); log lines otherwise."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(file=sys.stderr)
    if show is None:
        show = console.is_terminal
    failed = [0]
    if not show:

        def tick_log(outcome: RunOutcome) -> None:
            failed[0] += not outcome.ok
            state = "finished" if outcome.ok else f"failed: {outcome.error}"
            log.info(
                "run %s %s (%.1f s, CPU %.1f s)", outcome.id, state, outcome.wall_s, outcome.cpu_s
            )

        yield tick_log
        return
    columns = (
        TextColumn("study"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("[red]{task.fields[failed]} failed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    # rich redraws 10 times a second by default, a few per cent of a core that the main process
    # (client, scheduler, nannies) takes from the workers; the elapsed time and ETA are shown in
    # whole seconds
    with Progress(*columns, console=console, refresh_per_second=1) as bar:
        task = bar.add_task("runs", total=total, failed=0)

        def tick(outcome: RunOutcome) -> None:
            failed[0] += not outcome.ok
            bar.update(task, advance=1, failed=failed[0])

        yield tick


def _remove_partials(runs: Path) -> None:
    """Temporary folders of runs that were stopped while writing."""
    for p in runs.glob(".*.partial"):
        shutil.rmtree(p, ignore_errors=True)


__all__ = [
    "QUIET_CLUSTER",
    "STUDY_MARKER",
    "StudyResult",
    "check_study_folder",
    "connect",
    "run_study",
]

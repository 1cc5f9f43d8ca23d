"""One run of a study, as a worker executes it.

:func:`run_one` gets a :class:`RunSpec` (a few kilobytes of options), builds the run's
configuration, loads or simulates the recording *on the worker*, and executes it through the
same path as ``twinslam run`` (:func:`twinslam.compare.results.execute`): the result folder
``RUNS/<id>/`` is written atomically with ``metrics.json``, ``config.yaml``, the TUM
trajectories, ``series.npz`` (:mod:`twinslam.compare.study.series`) and, on request, the report
and its figures.  What returns to the client is a small :class:`RunOutcome`.  A run that fails
leaves no result folder and ``FAILED/<id>.json`` with its error; the next attempt that succeeds
removes it.

``RUNS`` and ``FAILED`` are paths every worker sees the same way (one machine, or a file system
shared by the machines of a cluster).
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from twinslam.compare.study.series import write_series
from twinslam.compare.study.spec import RunSpec

log = logging.getLogger(__name__)

RUNS = "runs"
FAILED = "failed"
RESULT_MARKER = "metrics.json"


@dataclass(frozen=True)
class RunOutcome:
    """What a worker sends back: the run's id, whether it finished, its error, its wall time
    and the CPU time of the thread that ran it (user + system, ``time.thread_time``: unlike the
    wall time it does not count the time the run waited for a core on a busy machine)."""

    id: str
    ok: bool
    error: str | None
    wall_s: float
    cpu_s: float


def finished(study_dir: Path, run_id: str) -> bool:
    """Whether ``run_id`` has a complete result folder in ``study_dir``."""
    return (study_dir / RUNS / run_id / RESULT_MARKER).is_file()


def failure_path(study_dir: Path, run_id: str) -> Path:
    return study_dir / FAILED / f"{run_id}.json"


def run_one(spec: RunSpec, study_dir: str, figures: bool = False) -> RunOutcome:
    """Execute ``spec`` into ``study_dir/runs/<id>/`` (module docstring).  Never raises for a
    failure of the run itself: the error is recorded and returned."""
    from twinslam.compare.results import execute

    root = Path(study_dir)
    start = time.perf_counter()
    cpu = time.thread_time()
    try:
        config = spec.config()
        execute(
            config,
            root / RUNS / spec.id,
            progress=False,
            figures=figures,
            extra=write_series,
        )
    except Exception as exc:
        wall, cpu = time.perf_counter() - start, time.thread_time() - cpu
        message = f"{type(exc).__name__}: {exc}".splitlines()[0]
        record_failure(root, spec, message, traceback.format_exc(limit=8))
        log.warning("run %s failed: %s", spec.id, message)
        return RunOutcome(spec.id, False, message, wall, cpu)
    failure_path(root, spec.id).unlink(missing_ok=True)
    return RunOutcome(spec.id, True, None, time.perf_counter() - start, time.thread_time() - cpu)


def record_failure(root: Path, spec: RunSpec, message: str, trace: str = "") -> Path:
    """Write ``failed/<id>.json`` (atomically: a temporary file renamed into place)."""
    path = failure_path(root, spec.id)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(
        {"id": spec.id, "axes": dict(spec.axes), "error": message, "traceback": trace},
        indent=2,
        default=str,
    )
    atomic_write_text(path, text + "\n")
    return path


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``path`` through a temporary file beside it, renamed into place (mode per umask)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        mask = os.umask(0o022)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


__all__ = [
    "FAILED",
    "RUNS",
    "RunOutcome",
    "atomic_write_text",
    "failure_path",
    "finished",
    "record_failure",
    "run_one",
]

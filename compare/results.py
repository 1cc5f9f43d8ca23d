"""The result folder of ``twinslam run``, written atomically.

Layout::

    OUT/config.yaml            the effective configuration and seed (``twinslam run --config``)
    OUT/metrics.json           every metric (report.Evaluation.metrics), null where unknown
    OUT/report.html            the report, PNG figures beside it
    OUT/*.png
    OUT/trajectories/*.tum     ground_truth, odometry, ekf, graph, graph_batch (evo file format)

Everything is written into a temporary folder beside ``OUT`` and moved into place with one
``rename`` at the end, so that ``OUT`` either holds a complete result or is left as it was;
an existing result folder at ``OUT`` is replaced only after the new one is complete.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from evo.tools import file_interface

from twinslam.compare.metrics import points_to_evo, truth_to_evo
from twinslam.compare.report import Evaluation, evaluate, write_figures, write_html
from twinslam.compare.runner import load_recording, resolve, run_config
from twinslam.frontend.errors import InputError
from twinslam.frontend.types import Recording

if TYPE_CHECKING:
    from twinslam.compare.config import RunConfig

log = logging.getLogger(__name__)

RESULT_MARKER = "metrics.json"


@dataclass(frozen=True)
class ResultFolder:
    path: Path
    report: Path
    metrics: Path
    config: Path
    trajectories: dict[str, Path]


def check_output_folder(out: Path) -> None:
    """Refuse (before any work) an output path that is a file or a non-empty folder that is not
    a twinslam result folder, so that nothing else is ever replaced."""
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not (out / RESULT_MARKER).is_file():
        raise InputError(
            f"{out}: folder is not empty and holds no {RESULT_MARKER}; "
            "refusing to replace it (choose another --out)"
        )
    check_writable(out)


def check_writable(path: Path) -> None:
    """Refuse (before any work) a ``path`` that cannot be created: its nearest existing
    ancestor must be a folder this process may write into."""
    ancestor = Path(os.path.abspath(path)).parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{path}: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"{path}: {ancestor} is not writable")


def check_new_file(path: Path, flag: str, *, overwrite: bool) -> None:
    """Refuse (before any work) an output file ``path`` (given with ``flag``) that is a folder,
    exists without ``overwrite``, or cannot be created."""
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a folder, expected a file name")
    if path.exists() and not overwrite:
        raise InputError(f"{flag} {path}: exists; pass --overwrite to replace it")
    if not Path(os.path.abspath(path)).parent.is_dir():
        raise InputError(f"{flag} {path}: its folder does not exist")
    check_writable(path)


def write_result_folder(
    evaluation: Evaluation,
    out: Path,
    *,
    config_yaml: str,
    figures: bool = True,
    extra: Callable[[Evaluation, Path], None] | None = None,
) -> ResultFolder:
    """Write the whole result folder for ``evaluation`` at ``out`` (module docstring).

    ``figures=False`` leaves out ``report.html`` and its figures (a study's runs); ``extra``
    writes further files into the folder before it is moved into place.
    """
    out = Path(out)
    check_output_folder(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a result folder follows the umask
        (tmp / "config.yaml").write_text(config_yaml, encoding="utf-8")
        trajectories = _write_trajectories(evaluation, tmp / "trajectories")
        if figures:
            names = write_figures(evaluation, tmp)
            write_html(evaluation, tmp, names, config_text=config_yaml)
        if extra is not None:
            extra(evaluation, tmp)
        text = json.dumps(evaluation.metrics(), indent=2, allow_nan=False)
        (tmp / RESULT_MARKER).write_text(text + "\n", encoding="utf-8")
        _replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("result folder written: %s", out)
    return ResultFolder(
        path=out,
        report=out / "report.html",
        metrics=out / RESULT_MARKER,
        config=out / "config.yaml",
        trajectories={k: out / "trajectories" / v.name for k, v in trajectories.items()},
    )


def _umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_trajectories(evaluation: Evaluation, folder: Path) -> dict[str, Path]:
    folder.mkdir()
    written: dict[str, Path] = {}
    run = evaluation.run
    if run.truth:
        path = folder / "ground_truth.tum"
        file_interface.write_tum_trajectory_file(str(path), truth_to_evo(run.truth))
        written["ground_truth"] = path
    for name, er in run.estimators.items():
        if not er.ok or not er.trajectory:
            continue
        path = folder / f"{name}.tum"
        file_interface.write_tum_trajectory_file(str(path), points_to_evo(er.trajectory))
        written[name] = path
    return written


def _replace(tmp: Path, out: Path) -> None:
    """Move ``tmp`` to ``out``; an existing result folder is swapped out first, then removed."""
    if not out.exists():
        os.replace(tmp, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    old.rmdir()
    os.replace(out, old)
    try:
        os.replace(tmp, out)
    except BaseException:
        os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def run_labels(config: RunConfig) -> dict[str, Any]:
    """What the report states about the run next to its numbers."""
    from twinslam.compare.sources import adapter

    return {
        "source": adapter(config).description,
        "sensor": config.sensor,
        "association": config.association.policy,
        "seed": config.seed,
        # which EKF ran (ekf.jacobians): the textbook, first-estimates or
        # observability-constrained linearisation
        "ekf_linearisation": config.ekf.jacobians if "ekf" in config.backends else None,
    }


def execute(
    config: RunConfig,
    out: Path,
    *,
    recording: Recording | None = None,
    progress: bool | None = None,
    figures: bool = True,
    extra: Callable[[Evaluation, Path], None] | None = None,
) -> tuple[ResultFolder, Evaluation]:
    """The whole ``twinslam run``: source -> one pass -> evaluation -> result folder
    (``figures`` and ``extra`` as :func:`write_result_folder`)."""
    from twinslam.compare.config import config_to_yaml

    out = Path(out)
    check_output_folder(out)
    rec = recording if recording is not None else load_recording(config)
    config = resolve(config, rec)
    result = run_config(config, recording=rec, progress=progress)
    if result.interrupted:
        # a part of a run is not its result: nothing is written, an earlier result stays
        raise KeyboardInterrupt
    evaluation = evaluate(result, config.metrics, labels=run_labels(config))
    folder = write_result_folder(
        evaluation, out, config_yaml=config_to_yaml(config), figures=figures, extra=extra
    )
    return folder, evaluation


def export_result_bag(evaluation: Evaluation, path: Path, *, overwrite: bool = False) -> Path:
    """The estimates of a run as a result bag (MCAP) for Foxglove or ``ros2 bag play``: per
    estimator ``/tf`` under its own frame prefix, its path and its landmarks."""
    from twinslam.compare.export import ResultTrack, write_result_bag

    run = evaluation.run
    odom = list(run.odom_poses)
    tracks = {
        name: ResultTrack(
            trajectory=list(er.trajectory),
            odom_poses=odom if name != "graph_batch" else None,
            final=er.final,
        )
        for name, er in run.estimators.items()
        if er.ok and er.trajectory
    }
    return write_result_bag(
        path,
        tracks,
        landmarks=run.true_landmarks,
        truth=list(run.truth) or None,
        overwrite=overwrite,
    )

"""The table of a study: one row per run and estimator, gathered from the run folders.

``runs.csv`` (``runs.parquet`` as well when pyarrow is installed) has the run's id, its axis
values (one column per swept axis, seed first), ``status`` (``ok`` or ``failed``), ``error``,
the estimator and its numbers from ``metrics.json`` (ATE, final errors, NEES/NIS summaries,
landmarks), ``final_nees`` (the NEES at the last ground-truth stamp, from ``series.npz``), the
run's EKF-graph parity in units of either's sigma (the same on every row of a run), and the
runtimes.  A failed run is one row with an empty estimator.  Rows are in the study's run order,
so that the table of a study does not depend on the order its runs finished in.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twinslam.compare.study.series import read_series
from twinslam.compare.study.spec import Study
from twinslam.compare.study.worker import RESULT_MARKER, RUNS, atomic_write_text, failure_path

#: (column, dotted key in an estimator's metrics.json entry)
METRICS: tuple[tuple[str, str], ...] = (
    ("ate_rmse_m", "ate_rmse_m"),
    ("final_position_error_m", "final_position_error_m"),
    ("final_heading_error_rad", "final_heading_error_rad"),
    ("rpe_m_per_m", "rpe_m_per_m"),
    ("drift_percent", "drift_percent"),
    ("path_length_m", "path_length_m"),
    ("nees_mean", "nees_mean"),
    ("nees_median", "nees_median"),
    ("nees_inside_95", "nees_inside_95"),
    ("nees_count", "nees_count"),
    ("nis_mean", "nis_mean"),
    ("nis_inside_95", "nis_inside_95"),
    ("nis_count", "nis_count"),
    ("landmarks_estimated", "landmarks.estimated"),
    ("landmarks_matched", "landmarks.matched"),
    ("landmark_rmse_m", "landmarks.rmse_m"),
    ("right_fraction", "association.right_fraction"),
)
PARITY: tuple[tuple[str, str], ...] = (
    ("parity_pose_sigma_ekf", "final_pose_diff_sigma_a"),
    ("parity_pose_sigma_graph", "final_pose_diff_sigma_b"),
    ("parity_landmarks_sigma_ekf", "landmark_diff_rms_sigma_a"),
    ("parity_landmarks_sigma_graph", "landmark_diff_rms_sigma_b"),
)
#: columns that measure time on the machine: they differ between two runs of the same study
RUNTIME_COLUMNS = ("runtime_s", "run_total_s")


def _get(d: Mapping[str, Any], dotted: str) -> Any:
    value: Any = d
    for part in dotted.split("."):
        if not isinstance(value, Mapping):
            return None
        value = value.get(part)
    return value


def columns(study: Study) -> list[str]:
    return [
        "run",
        *study.axes,
        "status",
        "error",
        "estimator",
        *(c for c, _ in METRICS),
        "final_nees",
        *(c for c, _ in PARITY),
        *RUNTIME_COLUMNS,
    ]


def _cell(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (Mapping, list, tuple)):
        return json.dumps(value, sort_keys=True)
    return value


def study_rows(study: Study, study_dir: Path) -> list[dict[str, Any]]:
    """Every row of the table (runs neither finished nor failed are left out)."""
    rows: list[dict[str, Any]] = []
    for spec in study.runs:
        folder = study_dir / RUNS / spec.id
        base = {"run": spec.id, **{a: _cell(spec.axes.get(a)) for a in study.axes}}
        marker = folder / RESULT_MARKER
        if not marker.is_file():
            failed = failure_path(study_dir, spec.id)
            if failed.is_file():
                error = json.loads(failed.read_text(encoding="utf-8"))["error"]
                rows.append({**base, "status": "failed", "error": error, "estimator": None})
            continue
        m = json.loads(marker.read_text(encoding="utf-8"))
        parity = m.get("parity") or {}
        series = read_series(folder)
        for name, e in m["estimators"].items():
            if e.get("runtime_s") is None and e.get("error") == "not run":
                continue
            s = series.get(name)
            final_nees = None
            if s is not None and len(s.nees) and math.isfinite(float(s.nees[-1])):
                final_nees = float(s.nees[-1])
            rows.append(
                {
                    **base,
                    "status": "ok",
                    "error": e.get("error"),
                    "estimator": name,
                    **{c: _cell(_get(e, k)) for c, k in METRICS},
                    "final_nees": final_nees,
                    **{c: _cell(parity.get(k)) for c, k in PARITY},
                    "runtime_s": e.get("runtime_s"),
                    "run_total_s": _get(m, "timing.total_s"),
                }
            )
    return rows


def write_table(study: Study, study_dir: Path) -> Path:
    """Write ``runs.csv`` (and ``runs.parquet`` with pyarrow) atomically; returns the CSV."""
    rows = study_rows(study, study_dir)
    names = columns(study)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in names})
    path = study_dir / "runs.csv"
    atomic_write_text(path, buf.getvalue())
    try:
        import pyarrow as pa  # type: ignore[import-not-found, unused-ignore]
        import pyarrow.parquet as pq  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        return path
    table = pa.Table.from_pylist([{k: r.get(k) for k in names} for r in rows])
    pq.write_table(table, study_dir / "runs.parquet")
    return path


def read_table(path: Path) -> list[dict[str, str]]:
    """The rows of a ``runs.csv`` as strings (empty cells are ``""``)."""
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def without_runtime(rows: Sequence[Mapping[str, str]]) -> list[dict[str, str]]:
    """Rows with the runtime columns taken out: what two runs of one study share."""
    return [{k: v for k, v in r.items() if k not in RUNTIME_COLUMNS} for r in rows]


__all__ = [
    "METRICS",
    "RUNTIME_COLUMNS",
    "columns",
    "read_table",
    "study_rows",
    "without_runtime",
    "write_table",
]

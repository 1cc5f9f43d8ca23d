"""The time series of one run that a study averages, kept beside its ``metrics.json``.

``series.npz`` (numpy's compressed archive) holds, per estimator ``E`` with ground truth,
``E.stamps_s``, ``E.nees`` (pose NEES, 3 dof, NaN where undefined), ``E.distance_m`` (distance
travelled along the ground truth) and ``E.position_error_m``; per estimator that matched
observations ``E.nis_stamps_s`` and ``E.nis`` (2 dof).  ``metrics.json`` holds the run's
summary numbers; these arrays are what an average over runs against time needs (Bar-Shalom,
Li & Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001, sec. 5.4).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinslam.compare.evaluation import Evaluation
from twinslam.frontend.types import FloatArray

SERIES_FILE = "series.npz"


@dataclass(frozen=True)
class EstimatorSeries:
    """One estimator's series of one run (empty arrays where it has none)."""

    stamps_s: FloatArray
    nees: FloatArray
    distance_m: FloatArray
    position_error_m: FloatArray
    nis_stamps_s: FloatArray
    nis: FloatArray


def write_series(evaluation: Evaluation, folder: Path) -> None:
    """Write ``series.npz`` of ``evaluation`` into ``folder`` (the ``extra`` of a result)."""
    arrays: dict[str, FloatArray] = {}
    for name, e in evaluation.estimators.items():
        t = e.trajectory
        if t is not None:
            arrays[f"{name}.stamps_s"] = t.stamps_s
            arrays[f"{name}.nees"] = t.nees
            arrays[f"{name}.distance_m"] = t.distance_m
            arrays[f"{name}.position_error_m"] = t.position_error_m
        if e.nis is not None and len(e.nis.nis):
            arrays[f"{name}.nis_stamps_s"] = e.nis.stamps_s
            arrays[f"{name}.nis"] = e.nis.nis
    path = folder / SERIES_FILE
    with path.open("wb") as f:
        np.savez_compressed(f, **arrays)  # type: ignore[arg-type]


def read_series(folder: Path) -> dict[str, EstimatorSeries]:
    """The series of every estimator in ``folder/series.npz`` (empty if the file is absent)."""
    path = folder / SERIES_FILE
    if not path.is_file():
        return {}
    with np.load(path) as data:
        arrays = {k: np.asarray(data[k], dtype=np.float64) for k in data.files}
    empty = np.zeros(0)
    names = sorted({k.split(".", 1)[0] for k in arrays})
    return {
        n: EstimatorSeries(
            *(
                arrays.get(f"{n}.{field}", empty)
                for field in (
                    "stamps_s",
                    "nees",
                    "distance_m",
                    "position_error_m",
                    "nis_stamps_s",
                    "nis",
                )
            )
        )
        for n in names
    }


__all__ = ["SERIES_FILE", "EstimatorSeries", "read_series", "write_series"]

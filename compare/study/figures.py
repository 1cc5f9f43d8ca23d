"""The figures of a study report (matplotlib, Agg, PNG), each from a :class:`StudyData`.

Consistency (average NEES and NIS over runs against time with their chi-square bands), accuracy
(ATE and final position error per estimator and axis value, box plots), the paired EKF-minus-
graph ATE difference, drift (error against distance travelled, median and 90 % band), parity
(EKF-graph differences in units of sigma) and, per swept axis, the median ATE and NEES against
the axis value.  Colours are the run report's (:data:`twinslam.compare.report_figures.COLOURS`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinslam.compare.evaluation import LABELS
from twinslam.compare.metrics import CONFIDENCE
from twinslam.compare.report_figures import COLOURS, _finish, _pyplot
from twinslam.compare.study.stats import AveragedChi2, Band, PairedDifference


@dataclass(frozen=True)
class StudyData:
    """What the report shows, gathered from a study folder (:func:`report.collect`)."""

    estimators: tuple[str, ...]
    rows: Sequence[Mapping[str, Any]]
    axes: tuple[str, ...]  # swept axes other than the seed
    nees: Mapping[str, AveragedChi2]
    nis: Mapping[str, AveragedChi2]
    drift: Mapping[str, Band]
    paired: Mapping[str, PairedDifference]  # "ekf-graph", ... over all runs
    differences: Mapping[str, Sequence[float]]  # the per-run differences behind ``paired``
    runs: int


def _label(name: str) -> str:
    return LABELS.get(name, name)


def _colour(name: str) -> str:
    return COLOURS.get(name, "grey")


def _values(data: StudyData, name: str, column: str, **match: Any) -> list[float]:
    out = []
    for r in data.rows:
        if r.get("estimator") != name or any(r.get(k) != v for k, v in match.items()):
            continue
        v = r.get(column)
        if isinstance(v, (int, float)) and np.isfinite(v):
            out.append(float(v))
    return out


def _axis_values(data: StudyData, axis: str) -> list[Any]:
    seen: list[Any] = []
    for r in data.rows:
        v = r.get(axis)
        if r.get("estimator") and v not in seen:
            seen.append(v)
    return seen


def _chi2_panel(ax: Any, averages: Mapping[str, AveragedChi2], ylabel: str, title: str) -> None:
    for name, a in averages.items():
        if not len(a.times_s):
            continue
        c = _colour(name)
        inside = a.share("inside")
        share = "" if inside is None else f" ({100 * inside:.0f} % inside)"
        ax.plot(a.times_s, a.mean, color=c, lw=1.0, label=f"{_label(name)}{share}")
        ax.fill_between(a.times_s, a.lo, a.hi, color=c, alpha=0.12, lw=0)
        ax.plot(a.times_s, a.hi, color=c, lw=0.6, ls="--")
        ax.plot(a.times_s, a.lo, color=c, lw=0.6, ls="--")
    ax.set_yscale("log")
    # the limits follow the bands and the bulk of the averages, not the start: a start pose
    # known exactly has an error near zero there, which would stretch a log axis over decades
    lows = [a.lo[np.isfinite(a.lo)] for a in averages.values()]
    highs = [a.hi[np.isfinite(a.hi)] for a in averages.values()]
    means = [a.mean[np.isfinite(a.mean) & (a.mean > 0)] for a in averages.values()]
    bands = np.concatenate([*lows, *highs])
    values = np.concatenate(means) if means else np.zeros(0)
    if len(bands) and len(values):
        bottom = min(float(bands.min()) / 2.0, float(np.percentile(values, 2)))
        top = max(float(bands.max()) * 2.0, float(np.percentile(values, 98)))
        ax.set_ylim(bottom, top)
    _finish(ax, "time [s]", ylabel, title)


def consistency_figure(data: StudyData) -> Any | None:
    if not any(len(a.times_s) for a in data.nees.values()):
        return None
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7.5))
    n = data.runs
    _chi2_panel(
        ax1,
        data.nees,
        "average NEES [-]",
        f"pose NEES (3 dof) averaged over {n} runs, {CONFIDENCE:.0%} band of chi2(3N)/N",
    )
    _chi2_panel(
        ax2,
        data.nis,
        "average NIS [-]",
        f"NIS (2 dof) of the matched observations pooled per time bin, "
        f"{CONFIDENCE:.0%} band of chi2(2M)/M",
    )
    return fig


def _groups(data: StudyData) -> list[tuple[str, dict[str, Any]]]:
    """The box groups: every value of every swept axis, or one group of all runs."""
    if not data.axes:
        return [("all runs", {})]
    return [
        (f"{axis.split('.')[-1]}={v}", {axis: v})
        for axis in data.axes
        for v in _axis_values(data, axis)
    ]


def _boxes(ax: Any, data: StudyData, column: str, ylabel: str, title: str) -> None:
    groups = _groups(data)
    names = [n for n in data.estimators if _values(data, n, column)]
    width = 0.8 / max(1, len(names))
    for j, name in enumerate(names):
        series = [_values(data, name, column, **match) or [np.nan] for _, match in groups]
        pos = np.arange(len(groups)) + (j - (len(names) - 1) / 2) * width
        box = ax.boxplot(
            series, positions=pos, widths=width * 0.9, patch_artist=True, showfliers=True
        )
        for patch in box["boxes"]:
            patch.set_facecolor(_colour(name))
            patch.set_alpha(0.45)
        ax.plot([], [], color=_colour(name), lw=6, alpha=0.45, label=_label(name))
    ax.set_xticks(np.arange(len(groups)))
    ax.set_xticklabels([g for g, _ in groups], rotation=20 if len(groups) > 3 else 0, fontsize=8)
    ax.set_yscale("log")
    _finish(ax, "", ylabel, title)


def accuracy_figure(data: StudyData) -> Any | None:
    if not any(_values(data, n, "ate_rmse_m") for n in data.estimators):
        return None
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7.5))
    _boxes(ax1, data, "ate_rmse_m", "ATE RMSE [m]", "APE translation RMSE per run (no alignment)")
    _boxes(
        ax2,
        data,
        "final_position_error_m",
        "final position error [m]",
        "final position error per run",
    )
    return fig


def paired_figure(data: StudyData) -> Any | None:
    pairs = [(k, v) for k, v in data.differences.items() if len(v) >= 2]
    if not pairs:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(pairs), figsize=(5 * len(pairs), 3.8), squeeze=False)
    for ax, (key, diffs) in zip(axes[0], pairs, strict=True):
        p = data.paired[key]
        a, b = key.split("-", 1)
        ax.hist(diffs, bins=min(40, max(5, len(diffs) // 3)), color="grey", alpha=0.6)
        ax.axvline(0.0, color="black", lw=0.8)
        if p.mean is not None:
            ax.axvline(p.mean, color="red", lw=1.2, label=f"mean {p.mean:.3g} m")
        if p.low is not None and p.high is not None:
            ax.axvspan(
                p.low, p.high, color="red", alpha=0.2, label=f"bootstrap {CONFIDENCE:.0%} CI"
            )
        _finish(
            ax,
            f"ATE {_label(a)} - {_label(b)} [m]",
            "runs",
            f"paired by run ({p.runs} runs): > 0 means {_label(b)} is better",
        )
    return fig


def drift_figure(data: StudyData) -> Any | None:
    bands = {n: b for n, b in data.drift.items() if len(b.x)}
    if not bands:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for name, b in bands.items():
        c = _colour(name)
        ax.plot(b.x, b.median, color=c, lw=1.2, label=f"{_label(name)} median")
        ax.fill_between(b.x, b.low, b.high, color=c, alpha=0.15, lw=0)
    ax.set_yscale("log")
    _finish(
        ax,
        "distance travelled [m]",
        "position error [m]",
        "position error against distance travelled: median and 90 % band over runs",
    )
    return fig


PARITY_COLUMNS = (
    ("parity_pose_sigma_ekf", "final pose [σ EKF]"),
    ("parity_pose_sigma_graph", "final pose [σ graph]"),
    ("parity_landmarks_sigma_ekf", "landmarks RMS [σ EKF]"),
    ("parity_landmarks_sigma_graph", "landmarks RMS [σ graph]"),
)


def parity_figure(data: StudyData) -> Any | None:
    first = data.estimators[0] if data.estimators else ""
    series = [(label, _values(data, first, column)) for column, label in PARITY_COLUMNS]
    series = [(label, v) for label, v in series if v]
    if not series:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.boxplot([v for _, v in series], showfliers=True)
    ax.set_xticks(np.arange(1, len(series) + 1))
    ax.set_xticklabels([label for label, _ in series], fontsize=8)
    ax.set_yscale("log")
    _finish(ax, "", "EKF - graph difference [σ]", "parity: EKF against the graph (iSAM2) per run")
    return fig


def axes_figure(data: StudyData) -> Any | None:
    if not data.axes:
        return None
    plt = _pyplot()
    fig, grid = plt.subplots(len(data.axes), 2, figsize=(10, 3.4 * len(data.axes)), squeeze=False)
    for (ax1, ax2), axis in zip(grid, data.axes, strict=True):
        values = _axis_values(data, axis)
        x = np.arange(len(values))
        for name in data.estimators:
            c = _colour(name)
            for ax, column in ((ax1, "ate_rmse_m"), (ax2, "nees_mean")):
                med = [
                    np.median(v) if (v := _values(data, name, column, **{axis: val})) else np.nan
                    for val in values
                ]
                ax.plot(x, med, "o-", color=c, label=_label(name))
        for ax, ylabel in ((ax1, "median ATE RMSE [m]"), (ax2, "median of run NEES mean [-]")):
            ax.set_xticks(x)
            ax.set_xticklabels([str(v) for v in values], fontsize=8)
            ax.set_yscale("log")
            _finish(ax, axis, ylabel, f"{ylabel.split(' [')[0]} against {axis}")
        ax2.axhline(3.0, color="black", lw=0.6, ls=":")
    return fig


FIGURES: tuple[tuple[str, Callable[[StudyData], Any | None]], ...] = (
    ("study_consistency", consistency_figure),
    ("study_accuracy", accuracy_figure),
    ("study_paired", paired_figure),
    ("study_drift", drift_figure),
    ("study_parity", parity_figure),
    ("study_axes", axes_figure),
)


def write_figures(data: StudyData, folder: Path) -> list[str]:
    """Draw every figure that has something to show into ``folder``; returns the file names."""
    plt = _pyplot()
    written = []
    for name, draw in FIGURES:
        fig = draw(data)
        if fig is None:
            continue
        fig.tight_layout()
        fig.savefig(folder / f"{name}.png", dpi=100)
        plt.close(fig)
        written.append(f"{name}.png")
    return written


__all__ = ["FIGURES", "StudyData", "write_figures"]

"""The figures of a pass: :func:`write_figures` (matplotlib, Agg backend, PNG).

One function per figure, each returning a matplotlib figure (or ``None`` when it has nothing to
show): trajectories, the map with 95 % ellipses, errors against time with ±3σ bands, drift
against distance, and NEES/NIS against their chi-square bands.  Colours: ground truth red,
odometry blue, EKF green; the iSAM2 graph orange, its batch solution purple.  Heading errors are
drawn wrapped into (-pi, pi], with the line broken where it wraps (:func:`wrapped_for_plot`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from twinslam.compare import drift_events
from twinslam.compare.evaluation import LABELS, EstimatorEvaluation, Evaluation
from twinslam.compare.geometry import ellipse_points
from twinslam.compare.metrics import CONFIDENCE, Alignment, chi2_band
from twinslam.frontend.landmarks import LandmarkKind
from twinslam.frontend.se2 import wrap_angles
from twinslam.frontend.types import FloatArray

COLOURS: Mapping[str, str] = {
    "truth": "red",
    "odometry": "blue",
    "ekf": "green",
    "graph": "darkorange",
    "graph_batch": "purple",
}

FIGURES = ("trajectories", "map", "errors", "consistency", "drift")


def wrapped_for_plot(t: FloatArray, angles: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(t, wrap(angles))`` with a NaN between two samples whose wrapped values are more than
    pi apart, so that a plotted line breaks where the angle wraps instead of drawing a vertical
    bar of 2 pi across the axis."""
    y = wrap_angles(angles)
    x = np.asarray(t, dtype=np.float64)
    jumps = np.flatnonzero(np.abs(np.diff(y)) > math.pi) + 1
    return np.insert(x, jumps, np.nan), np.insert(y, jumps, np.nan)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _stride(n: int, limit: int = 3000) -> slice:
    """Every k-th point so that a plotted series has at most about ``limit`` points (the
    figures only; every metric uses all of them)."""
    return slice(None, None, max(1, -(-n // limit)))


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)


def _finish(ax: Any, xlabel: str, ylabel: str, title: str) -> None:
    """Axis labels, title, legend and grid of one panel."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    _legend(ax)
    ax.grid(True, alpha=0.3)


def _present(evaluation: Evaluation) -> list[EstimatorEvaluation]:
    return [e for e in evaluation.estimators.values() if e.run is not None and e.run.ok]


def _cylinders(evaluation: Evaluation, ax: Any) -> None:
    from matplotlib.patches import Circle

    tl = evaluation.run.true_landmarks
    if tl is None:
        return
    for k, (x, y) in enumerate(tl.positions):
        r = float(tl.radii_m[k]) if k < len(tl.radii_m) else math.nan
        r = r if math.isfinite(r) and r > 0 else 0.05
        label = "true cylinders" if k == 0 else None
        ax.add_patch(Circle((x, y), r, color="black", fill=False, lw=1.2, label=label))
    features = evaluation.run.true_features
    if features is not None and evaluation.run.sensor in ("corners", "lidar+corners"):
        for kind, marker in ((LandmarkKind.CORNER, "s"), (LandmarkKind.DOOR_EDGE, "^")):
            pts = features.of_kinds([kind]).positions
            if len(pts):
                ax.plot(pts[:, 0], pts[:, 1], marker, mfc="none", color="black", ms=7,
                        label=f"true {kind.label.replace('_', ' ')}s")


def _ellipse(ax: Any, mean: FloatArray, cov: FloatArray, colour: str) -> None:
    """The 95 % ellipse of ``N(mean, cov)``; an unusable covariance draws none."""
    try:
        pts = ellipse_points(mean, cov, confidence=CONFIDENCE)
    except ValueError:
        return
    ax.plot(pts[:, 0], pts[:, 1], color=colour, lw=0.8)


def trajectories_figure(evaluation: Evaluation) -> Any:
    """Every estimator's trajectory and the ground truth in the map frame, as estimated."""
    plt = _pyplot()
    run = evaluation.run
    fig, ax = plt.subplots(figsize=(7, 6))
    if run.truth:
        xy = np.array([[s.pose.x, s.pose.y] for s in run.truth[_stride(len(run.truth))]])
        ax.plot(xy[:, 0], xy[:, 1], color=COLOURS["truth"], lw=2.0, label=LABELS["truth"])
    for e in _present(evaluation):
        assert e.run is not None
        traj = e.run.trajectory[_stride(len(e.run.trajectory))]
        pts = np.array([[p.pose.x, p.pose.y] for p in traj]).reshape(-1, 2)
        style = "--" if e.name.endswith("_batch") else "-"
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            style,
            color=COLOURS.get(e.name, "gray"),
            lw=1.2,
            label=LABELS.get(e.name, e.name),
        )
    _cylinders(evaluation, ax)
    ax.set_aspect("equal", adjustable="datalim")
    _finish(
        ax,
        "x [m]",
        "y [m]",
        f"Trajectories [m], map frame, as estimated (metrics: {evaluation.alignment.label})",
    )
    return fig


def map_figure(evaluation: Evaluation) -> Any:
    """Final landmarks with 95 % ellipses; beside them, where true cylinders are matched, each
    landmark's error against its matched true cylinder [mm]."""
    plt = _pyplot()
    run = evaluation.run
    present = _present(evaluation)
    has_pairs = any(e.map is not None and e.map.pairs for e in present)
    if has_pairs:
        fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(13, 6))
    else:
        fig, ax = plt.subplots(figsize=(7, 6))
    _cylinders(evaluation, ax)
    for e in present:
        assert e.run is not None
        final = e.run.final
        if final is None or len(final.landmarks) == 0:
            continue
        colour = COLOURS.get(e.name, "gray")
        ax.plot(
            final.landmarks[:, 0],
            final.landmarks[:, 1],
            "+",
            color=colour,
            label=f"{LABELS.get(e.name, e.name)} ({len(final.landmarks)})",
        )
        for mean, cov in zip(final.landmarks, final.landmark_covs, strict=True):
            _ellipse(ax, mean, cov, colour)
        truth = run.scored_truth
        if has_pairs and e.map is not None and truth is not None:
            for i, j in e.map.pairs:
                err_mm = 1e3 * (final.landmarks[i] - truth.positions[j])
                _ellipse(ax_err, err_mm, 1e6 * final.landmark_covs[i], colour)
                ax_err.plot(err_mm[0], err_mm[1], "+", color=colour)
    ax.set_aspect("equal", adjustable="datalim")
    _finish(
        ax,
        "x [m]",
        "y [m]",
        f"Map [m], not aligned: final landmarks with {CONFIDENCE:.0%} ellipses, true cylinders",
    )
    if has_pairs:
        ax_err.axhline(0.0, color="black", lw=0.6)
        ax_err.axvline(0.0, color="black", lw=0.6)
        ax_err.set_aspect("equal", adjustable="datalim")
        ax_err.set_xlabel("x error [mm]")
        ax_err.set_ylabel("y error [mm]")
        ax_err.set_title(
            f"Landmark error (estimate - matched true) [mm], {CONFIDENCE:.0%} ellipses"
        )
        ax_err.grid(True, alpha=0.3)
    return fig


def _with_truth(evaluation: Evaluation) -> list[EstimatorEvaluation]:
    return [e for e in _present(evaluation) if e.trajectory is not None]


def errors_figure(evaluation: Evaluation) -> Any | None:
    """x, y and heading error against time with ±3σ bands; a right column zooms on the SLAM
    back ends when odometry is shown too.  Heading errors are wrapped into (-pi, pi] and their
    bands clipped to ±pi (a heading error cannot be larger).  ``None`` without ground truth."""
    with_truth = _with_truth(evaluation)
    if not with_truth:
        return None
    plt = _pyplot()
    run = evaluation.run
    align = evaluation.alignment.label
    slam = [e for e in with_truth if e.name != "odometry"]
    columns = 2 if slam and len(slam) < len(with_truth) else 1
    fig, axes = plt.subplots(3, columns, figsize=(9 * columns, 8), sharex=True, squeeze=False)
    units = ("x error [m]", "y error [m]", "heading error [rad]")
    for col, group in enumerate((with_truth, slam)[:columns]):
        for e in group:
            t = e.trajectory
            assert t is not None
            colour = COLOURS.get(e.name, "gray")
            label = LABELS.get(e.name, e.name)
            k_ = _stride(len(t.stamps_s))
            t0 = t.stamps_s[k_] - (run.truth[0].stamp_ns / 1e9)
            err, sig = t.error_xyt[k_], t.sigma_xyt[k_]
            for k in range(2):
                ax = axes[k, col]
                ax.plot(t0, err[:, k], color=colour, lw=1.0, label=label)
                ax.fill_between(t0, -3 * sig[:, k], 3 * sig[:, k], color=colour, alpha=0.12)
            ax = axes[2, col]
            ax.plot(*wrapped_for_plot(t0, err[:, 2]), color=colour, lw=1.0, label=label)
            band = np.minimum(3 * sig[:, 2], math.pi)
            ax.fill_between(t0, -band, band, color=colour, alpha=0.12)
        for k, unit in enumerate(units):
            axes[k, col].set_ylabel(unit)
            axes[k, col].grid(True, alpha=0.3)
            drift_events.mark(axes[k, col], evaluation, resighted_by=_resighting_source(slam))
            mark_episodes(axes[k, col], evaluation, run.truth[0].stamp_ns)
        axes[-1, col].set_xlabel("time [s]")
        _legend(axes[0, col])
    axes[0, 0].set_title(f"Error against time (estimate - truth) with ±3σ bands, {align}")
    if columns == 2:
        axes[0, 1].set_title(f"SLAM back ends only (zoom), ±3σ bands, {align}")
    fig.text(0.01, 0.005, "red: unmodelled events of the recording (dashed: an instant); grey "
             f"dotted: a landmark matched again after {evaluation.config.resighting_gap_s:g} s "
             "without, green dotted: a landmark seen for the first time "
             f"(by the {LABELS.get(_resighting_source(slam) or '', 'SLAM')}); shaded in an "
             "estimator's colour: its inconsistency episodes", fontsize=7)
    return fig


def mark_episodes(ax: Any, evaluation: Evaluation, origin_ns: int) -> None:
    """Shade each estimator's inconsistency episodes (its consistency monitor's windows above
    their chi-square band, :mod:`twinslam.frontend.consistency`) in its colour; times in
    seconds from ``origin_ns``.  An episode still open at the end runs to the last stamp."""
    end_ns = evaluation.run.truth[-1].stamp_ns if evaluation.run.truth else None
    for e in _present(evaluation):
        record = e.run.consistency if e.run is not None else None
        if record is None:
            continue
        for episode in record.episodes:
            stop = episode.end_ns if episode.end_ns is not None else end_ns
            if stop is None:
                continue
            ax.axvspan((episode.start_ns - origin_ns) / 1e9, (stop - origin_ns) / 1e9,
                       color=COLOURS.get(e.name, "gray"), alpha=0.15, lw=0)


def _resighting_source(slam: list[EstimatorEvaluation]) -> str | None:
    """The estimator whose re-sightings are marked: the EKF if it ran, else the first."""
    names = [e.name for e in slam]
    return "ekf" if "ekf" in names else (names[0] if names else None)


def drift_figure(evaluation: Evaluation) -> Any | None:
    """Position error against distance travelled along the ground truth (``None`` without)."""
    with_truth = _with_truth(evaluation)
    if not with_truth:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    for e in with_truth:
        t = e.trajectory
        assert t is not None
        k_ = _stride(len(t.distance_m))
        ax.plot(
            t.distance_m[k_],
            t.position_error_m[k_],
            color=COLOURS.get(e.name, "gray"),
            label=LABELS.get(e.name, e.name),
        )
    _finish(
        ax,
        "distance travelled (ground truth) [m]",
        "position error [m]",
        f"Drift: position error against distance travelled [m], {evaluation.alignment.label}",
    )
    return fig


def consistency_figure(evaluation: Evaluation) -> Any:
    """Pose NEES (3 dof) and NIS of each matched observation (2 dof) with chi-square bands."""
    plt = _pyplot()
    run = evaluation.run
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7))
    lo3, hi3 = chi2_band(3)
    lo2, hi2 = chi2_band(2)
    t_start = run.truth[0].stamp_ns / 1e9 if run.truth else None
    for e in _present(evaluation):
        colour = COLOURS.get(e.name, "gray")
        t = e.trajectory
        if t is not None and np.isfinite(t.nees).any():
            k_ = _stride(len(t.stamps_s))
            ax1.semilogy(
                t.stamps_s[k_] - (t_start or 0.0),
                np.clip(t.nees[k_], 1e-3, None),
                color=colour,
                lw=0.8,
                label=LABELS.get(e.name, e.name),
            )
        if e.nis is not None and len(e.nis.nis):
            origin = t_start if t_start is not None else float(e.nis.stamps_s[0])
            ax2.semilogy(
                e.nis.stamps_s - origin,
                np.clip(e.nis.nis, 1e-3, None),
                ".",
                color=colour,
                ms=2,
                label=LABELS.get(e.name, e.name),
            )
    for ax, lo, hi, dof in ((ax1, lo3, hi3, 3), (ax2, lo2, hi2, 2)):
        ax.axhline(lo, color="black", ls="--", lw=0.8)
        ax.axhline(
            hi, color="black", ls="--", lw=0.8, label=f"{CONFIDENCE:.0%} χ² band ({dof} dof)"
        )
        ax.grid(True, alpha=0.3)
        _legend(ax)
    ax1.set_ylabel("pose NEES [-]")
    nees_title = "Pose NEES [-] (heading wrapped), no alignment"
    if evaluation.alignment is not Alignment.NONE:
        nees_title = "Pose NEES [-]: not defined under alignment"
    if not run.truth:
        nees_title += " - absent: no ground truth"
    ax1.set_title(f"{nees_title}, {CONFIDENCE:.0%} chi-square band")
    ax2.set_ylabel("NIS [-]")
    ax2.set_xlabel("time [s]")
    ax2.set_title(f"NIS [-] of each matched observation, {CONFIDENCE:.0%} chi-square band")
    return fig


def write_figures(evaluation: Evaluation, folder: Path) -> list[str]:
    """Draw the figures into ``folder``; returns the file names written (in the order
    trajectories, map, errors, drift, consistency; errors and drift need ground truth)."""
    plt = _pyplot()
    written: list[str] = []
    for name, draw in (
        ("trajectories", trajectories_figure),
        ("map", map_figure),
        ("errors", errors_figure),
        ("drift", drift_figure),
        ("consistency", consistency_figure),
    ):
        fig = draw(evaluation)
        if fig is None:
            continue
        fig.tight_layout()
        fig.savefig(folder / f"{name}.png", dpi=110)
        plt.close(fig)
        written.append(f"{name}.png")
    return written


__all__ = [
    "COLOURS",
    "FIGURES",
    "consistency_figure",
    "drift_figure",
    "errors_figure",
    "map_figure",
    "mark_episodes",
    "trajectories_figure",
    "wrapped_for_plot",
    "write_figures",
]

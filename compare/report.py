"""The judge's verdict on a pass: metrics per estimator, parity, figures and an HTML page.

:func:`evaluate` turns a :class:`RunResult` into an :class:`Evaluation` (all numbers, through
:mod:`twinslam.compare.metrics` and :mod:`twinslam.compare.parity`); :meth:`Evaluation.metrics`
is the ``metrics.json`` structure, in which a value that cannot be known (no ground truth, an
estimator that failed or was not run) is ``None`` (JSON ``null``), never zero.
:func:`write_figures` draws the PNG figures (matplotlib, Agg backend) and :func:`write_html`
the page that shows them with every metric and the timing; it opens offline (no scripts, no
remote resources).  Colours follow the seed's robots: ground truth red, odometry blue, EKF
green; the iSAM2 graph orange, its batch solution purple.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from twinslam.compare.metrics import (
    CONFIDENCE,
    Alignment,
    AssociationScores,
    Consistency,
    MapErrors,
    NisSeries,
    TrajectoryErrors,
    association_scores,
    chi2_band,
    consistency,
    map_errors,
    nis_series,
    trajectory_errors,
)
from twinslam.compare.parity import Parity, parity
from twinslam.compare.runner import ESTIMATORS, EstimatorRun, RunResult
from twinslam.frontend.errors import InputError
from twinslam.frontend.types import Decision, FloatArray, TrajectoryPoint

COLOURS: Mapping[str, str] = {
    "truth": "red",
    "odometry": "blue",
    "ekf": "green",
    "graph": "darkorange",
    "graph_batch": "purple",
}
LABELS: Mapping[str, str] = {
    "truth": "ground truth",
    "odometry": "odometry",
    "ekf": "EKF",
    "graph": "graph (iSAM2)",
    "graph_batch": "graph (batch LM)",
}

FIGURES = ("trajectories", "map", "errors", "consistency", "drift")


# --------------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EstimatorEvaluation:
    name: str
    run: EstimatorRun | None
    trajectory: TrajectoryErrors | None
    map: MapErrors | None
    consistency: Consistency | None
    nis: NisSeries | None
    decisions: Mapping[str, int]
    online: TrajectoryErrors | None = None
    note: str | None = None
    association: AssociationScores | None = None

    @property
    def error(self) -> str | None:
        if self.run is None:
            return "not run"
        return self.run.error


@dataclass(frozen=True)
class Evaluation:
    run: RunResult
    alignment: Alignment
    estimators: Mapping[str, EstimatorEvaluation]
    parity: Parity | None
    parity_batch: Parity | None
    labels: Mapping[str, Any]

    def metrics(self) -> dict[str, Any]:
        """The ``metrics.json`` structure (keys of issue 6 plus the rest of the figures)."""
        run = self.run
        out: dict[str, Any] = {
            "recording": run.recording_name,
            "has_ground_truth": bool(run.truth),
            "alignment": self.alignment.value,
            "alignment_label": self.alignment.label,
            "confidence": CONFIDENCE,
            **dict(self.labels),
            "shared_association": run.shared_association,
            "interrupted": run.interrupted,
            "estimators": {name: _estimator_dict(e) for name, e in self.estimators.items()},
            "parity": _parity_dict(self.parity),
            "parity_batch": _parity_dict(self.parity_batch),
            "timing": {
                "frontend_s": run.frontend_s,
                "total_s": run.total_s,
                "odometry_steps": run.steps,
                "updates": run.updates,
                "observations": run.observations,
                **{
                    f"{name}_s": (e.run.runtime_s if e.run is not None else None)
                    for name, e in self.estimators.items()
                },
            },
            "failures": dict(run.failures),
            "notes": list(run.notes) + [e.note for e in self.estimators.values() if e.note],
            "warnings": list(run.metadata.get("warnings", [])),
        }
        cleaned: dict[str, Any] = _clean(out)
        return cleaned


def _clean(value: Any) -> Any:
    """JSON-safe: NaN and infinities become ``None``; numpy scalars become Python numbers."""
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _estimator_dict(e: EstimatorEvaluation) -> dict[str, Any]:
    t, m, c = e.trajectory, e.map, e.consistency
    drift = t.drift_fraction if t is not None else None
    return {
        "ate_rmse_m": t.ate_rmse_m if t else None,
        "final_position_error_m": t.final_position_error_m if t else None,
        "final_heading_error_rad": t.final_heading_error_rad if t else None,
        "online_ate_rmse_m": e.online.ate_rmse_m if e.online else None,
        "online_poses": len(e.online.stamps_s) if e.online else 0,
        "rpe_m_per_m": t.rpe_m_per_m if t else None,
        "rpe_m_per_s": t.rpe_m_per_s if t else None,
        "drift_percent": None if drift is None else 100.0 * drift,
        "path_length_m": t.path_length_m if t else None,
        "poses_evaluated": len(t.stamps_s) if t else 0,
        "landmarks": {
            "estimated": m.estimated if m else None,
            "true": m.true if m and m.true else None,
            "rmse_m": m.rmse_m if m else None,
            "matched": m.matched if m and m.true else None,
            "duplicates": m.duplicates if m and m.true else None,
            "spurious": m.spurious if m and m.true else None,
            "missed": m.missed if m and m.true else None,
            "gate_m": m.gate_m if m else None,
        },
        "nees_mean": c.nees_mean if c else None,
        "nees_median": c.nees_median if c else None,
        "nees_inside_95": c.nees_inside if c else None,
        "nees_count": c.nees_count if c else 0,
        "nis_mean": c.nis_mean if c else None,
        "nis_inside_95": c.nis_inside if c else None,
        "nis_count": c.nis_count if c and e.decisions else None,
        "decisions": dict(e.decisions),
        "association": {
            "scored": e.association.scored if e.association else 0,
            "right_fraction": e.association.right_fraction if e.association else None,
            "split_true_landmarks": e.association.split if e.association else None,
        },
        "rejected_updates": len(e.run.rejected_updates) if e.run is not None else None,
        "heading_updates": len(e.run.headings) if e.run is not None else None,
        **(
            {"mixture_updates": e.run.mixture_updates}
            if e.run is not None and e.run.mixture_updates is not None
            else {}
        ),
        "runtime_s": e.run.runtime_s if e.run is not None else None,
        "query_s": e.run.query_s if e.run is not None else None,
        "error": e.error,
        **({"batch": dict(e.run.extra)} if e.run is not None and e.run.extra else {}),
    }


def _parity_dict(p: Parity | None) -> dict[str, Any]:
    keys = (
        "final_position_diff_m",
        "final_heading_diff_rad",
        "landmark_diff_rms_m",
        "final_pose_diff_sigma_a",
        "final_pose_diff_sigma_b",
        "landmarks_paired",
        "landmark_diff_max_m",
        "landmark_diff_rms_sigma_a",
        "landmark_diff_rms_sigma_b",
    )
    out: dict[str, Any] = {k: (getattr(p, k) if p is not None else None) for k in keys}
    out["a"] = p.a if p is not None else None
    out["b"] = p.b if p is not None else None
    out["paired_by"] = p.paired_by if p is not None else None
    return out


def evaluate(
    run: RunResult,
    *,
    alignment: Alignment = Alignment.NONE,
    max_time_diff_s: float = 0.01,
    landmark_gate_m: float = 0.3,
    labels: Mapping[str, Any] | None = None,
) -> Evaluation:
    """Every metric of every estimator of ``run`` (those not run get ``None`` throughout)."""
    estimators: dict[str, EstimatorEvaluation] = {}
    names = list(ESTIMATORS) + [n for n in run.estimators if n not in ESTIMATORS]
    for name in names:
        er = run.estimators.get(name)
        if er is None or not er.ok:
            estimators[name] = EstimatorEvaluation(name, er, None, None, None, None, {})
            continue
        note: str | None = None
        try:
            traj = trajectory_errors(
                run.truth, er.trajectory, alignment=alignment, max_time_diff_s=max_time_diff_s
            )
        except InputError as exc:  # e.g. an alignment of a degenerate (straight) trajectory
            traj, note = None, f"{LABELS.get(name, name)}: {exc}"
        # the estimate as it was at the time (a smoother's trajectory is revised afterwards)
        online_points = [TrajectoryPoint(e.stamp_ns, e.pose, e.pose_cov) for e in er.online]
        online = trajectory_errors(run.truth, online_points, max_time_diff_s=max_time_diff_s)
        landmarks = er.final.landmarks if er.final is not None else np.zeros((0, 2))
        nis = nis_series(er.reports)
        decides = any(r.outcomes for r in er.reports)  # dead reckoning decides nothing
        decisions = (
            {d.value: sum(r.count(d) for r in er.reports) for d in Decision} if decides else {}
        )
        estimators[name] = EstimatorEvaluation(
            name=name,
            run=er,
            trajectory=traj,
            map=map_errors(landmarks, run.true_landmarks, gate_m=landmark_gate_m),
            consistency=consistency(traj.nees if traj else None, nis),
            nis=nis,
            decisions=decisions,
            online=online,
            note=note,
            association=association_scores(er.associations),
        )

    def _parity(a: str, b: str) -> Parity | None:
        ea, eb = run.estimators.get(a), run.estimators.get(b)
        if ea is None or eb is None or ea.final is None or eb.final is None:
            return None
        return parity(a, ea.final, b, eb.final, gate_m=landmark_gate_m)

    return Evaluation(
        run=run,
        alignment=alignment,
        estimators=estimators,
        parity=_parity("ekf", "graph"),
        parity_batch=_parity("ekf", "graph_batch"),
        labels=dict(labels or {}),
    )


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------


def _ellipse_points(mean: FloatArray, cov: FloatArray, scale: float, n: int = 48) -> FloatArray:
    """Points of the ellipse ``(p - mean)^T cov^-1 (p - mean) = scale``."""
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    values = np.clip(values, 0.0, None)
    t = np.linspace(0.0, 2.0 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)])
    out: FloatArray = (vectors @ (np.sqrt(scale * values)[:, None] * circle)).T + mean
    return out


def _stride(n: int, limit: int = 3000) -> slice:
    """Every k-th point so that a plotted series has at most about ``limit`` points (the
    figures only; every metric uses all of them)."""
    return slice(None, None, max(1, -(-n // limit)))


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)


def _present(evaluation: Evaluation) -> list[EstimatorEvaluation]:
    return [e for e in evaluation.estimators.values() if e.run is not None and e.run.ok]


def write_figures(evaluation: Evaluation, folder: Path) -> list[str]:
    """Draw the figures into ``folder``; returns the file names written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    run = evaluation.run
    align = evaluation.alignment.label
    present = _present(evaluation)
    written: list[str] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(folder / f"{name}.png", dpi=110)
        plt.close(fig)
        written.append(f"{name}.png")

    def cylinders(ax: Any) -> None:
        tl = run.true_landmarks
        if tl is None:
            return
        for k, (x, y) in enumerate(tl.positions):
            r = float(tl.radii_m[k]) if k < len(tl.radii_m) else math.nan
            r = r if math.isfinite(r) and r > 0 else 0.05
            label = "true cylinders" if k == 0 else None
            ax.add_patch(Circle((x, y), r, color="black", fill=False, lw=1.2, label=label))

    # trajectories
    fig, ax = plt.subplots(figsize=(7, 6))
    if run.truth:
        xy = np.array([[s.pose.x, s.pose.y] for s in run.truth[_stride(len(run.truth))]])
        ax.plot(xy[:, 0], xy[:, 1], color=COLOURS["truth"], lw=2.0, label=LABELS["truth"])
    for e in present:
        assert e.run is not None
        traj = e.run.trajectory[_stride(len(e.run.trajectory))]
        pts = np.array([[p.pose.x, p.pose.y] for p in traj]).reshape(-1, 2)
        style = "--" if e.name == "graph_batch" else "-"
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            style,
            color=COLOURS.get(e.name, "gray"),
            lw=1.2,
            label=LABELS.get(e.name, e.name),
        )
    cylinders(ax)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Trajectories [m], map frame, as estimated (metrics: {align})")
    _legend(ax)
    ax.grid(True, alpha=0.3)
    save(fig, "trajectories")

    # map with 95 % ellipses; beside it each landmark's error against its matched true cylinder
    scale = float(chi2.ppf(CONFIDENCE, 2))
    has_pairs = any(e.map is not None and e.map.pairs for e in present)
    if has_pairs:
        fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(13, 6))
    else:
        fig, ax = plt.subplots(figsize=(7, 6))
    cylinders(ax)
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
            pts = _ellipse_points(mean, cov, scale)
            ax.plot(pts[:, 0], pts[:, 1], color=colour, lw=0.8)
        if has_pairs and e.map is not None and run.true_landmarks is not None:
            for i, j in e.map.pairs:
                err_mm = 1e3 * (final.landmarks[i] - run.true_landmarks.positions[j])
                pts = _ellipse_points(err_mm, 1e6 * final.landmark_covs[i], scale)
                ax_err.plot(pts[:, 0], pts[:, 1], color=colour, lw=0.8)
                ax_err.plot(err_mm[0], err_mm[1], "+", color=colour)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"Map [m], not aligned: final landmarks with {CONFIDENCE:.0%} ellipses, true cylinders"
    )
    _legend(ax)
    ax.grid(True, alpha=0.3)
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
    save(fig, "map")

    with_truth = [e for e in present if e.trajectory is not None]
    if with_truth:
        # error against time with +/- 3 sigma bands; right column: the SLAM back ends alone
        slam = [e for e in with_truth if e.name != "odometry"]
        columns = 2 if slam and len(slam) < len(with_truth) else 1
        fig, axes = plt.subplots(3, columns, figsize=(9 * columns, 8), sharex=True, squeeze=False)
        units = ("x error [m]", "y error [m]", "heading error [rad]")
        for col, group in enumerate((with_truth, slam)[:columns]):
            for e in group:
                t = e.trajectory
                assert t is not None
                colour = COLOURS.get(e.name, "gray")
                k_ = _stride(len(t.stamps_s))
                t0 = t.stamps_s[k_] - (run.truth[0].stamp_ns / 1e9)
                err, sig = t.error_xyt[k_], t.sigma_xyt[k_]
                for k in range(3):
                    ax = axes[k, col]
                    ax.plot(t0, err[:, k], color=colour, lw=1.0, label=LABELS.get(e.name, e.name))
                    ax.fill_between(t0, -3 * sig[:, k], 3 * sig[:, k], color=colour, alpha=0.12)
            for k, unit in enumerate(units):
                axes[k, col].set_ylabel(unit)
                axes[k, col].grid(True, alpha=0.3)
            axes[-1, col].set_xlabel("time [s]")
            _legend(axes[0, col])
        axes[0, 0].set_title(f"Error against time (estimate - truth) with ±3σ bands, {align}")
        if columns == 2:
            axes[0, 1].set_title(f"SLAM back ends only (zoom), ±3σ bands, {align}")
        save(fig, "errors")

        # drift against distance travelled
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
        ax.set_xlabel("distance travelled (ground truth) [m]")
        ax.set_ylabel("position error [m]")
        ax.set_title(f"Drift: position error against distance travelled [m], {align}")
        _legend(ax)
        ax.grid(True, alpha=0.3)
        save(fig, "drift")

    # consistency: NEES and NIS with chi-square bands
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7))
    lo3, hi3 = chi2_band(3)
    lo2, hi2 = chi2_band(2)
    t_start = run.truth[0].stamp_ns / 1e9 if run.truth else None
    for e in present:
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
    save(fig, "consistency")
    return written


# --------------------------------------------------------------------------------------------
# HTML
# --------------------------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return '<span class="na">—</span>'
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return '<span class="na">—</span>'
        return f"{value:.{digits}g}"
    return html.escape(str(value))


METRIC_ROWS: tuple[tuple[str, str], ...] = (
    ("ate_rmse_m", "APE translation RMSE [m]"),
    ("online_ate_rmse_m", "APE RMSE of the estimate as it was online [m] (sampled)"),
    ("final_position_error_m", "final position error [m]"),
    ("final_heading_error_rad", "final heading error [rad]"),
    ("rpe_m_per_m", "RPE translation per metre [m]"),
    ("rpe_m_per_s", "RPE translation per second [m]"),
    ("drift_percent", "drift: final error / distance [%]"),
    ("path_length_m", "distance travelled [m]"),
    ("landmarks.estimated", "landmarks estimated"),
    ("landmarks.true", "landmarks true"),
    ("landmarks.matched", "landmarks matched (gate)"),
    ("landmarks.rmse_m", "landmark RMSE of matched [m]"),
    ("landmarks.duplicates", "landmark duplicates"),
    ("landmarks.spurious", "spurious landmarks"),
    ("landmarks.missed", "true landmarks missed"),
    ("nees_mean", "pose NEES mean (3 dof)"),
    ("nees_median", "pose NEES median (3 dof)"),
    ("nees_inside_95", "pose NEES inside 95 % band [fraction]"),
    ("nis_mean", "NIS mean (2 dof)"),
    ("nis_inside_95", "NIS inside 95 % band [fraction]"),
    ("nis_count", "matched observations"),
    ("decisions.new", "landmarks created (NEW)"),
    ("decisions.rejected", "observations rejected"),
    ("mixture_updates", "rejected observations used in a mixture update"),
    ("association.right_fraction", "assignments to the right landmark [fraction]"),
    ("association.split_true_landmarks", "true landmarks mapped more than once"),
    ("rejected_updates", "updates refused by the back end"),
    ("runtime_s", "runtime [s]"),
)


def _get(d: Mapping[str, Any], dotted: str) -> Any:
    value: Any = d
    for part in dotted.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return None
        value = value[part]
    return value


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{h}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em;
color:#222;max-width:1100px}
table{border-collapse:collapse;margin:0.5em 0 1.5em}
th,td{border:1px solid #ccc;padding:4px 8px;text-align:right}
th:first-child,td:first-child{text-align:left}
thead th{background:#f2f2f2}
.na{color:#999}
.err{color:#b00}
figure{margin:1em 0}
figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:0.9em;color:#555}
pre{background:#f7f7f7;padding:0.8em;overflow:auto;font-size:0.85em}
"""

_CAPTIONS: Mapping[str, str] = {
    "trajectories": "Trajectories: ground truth red, odometry blue, EKF green, graph orange "
    "(iSAM2 solid, batch dashed); true cylinders black.",
    "map": "Final maps with 95 % confidence ellipses of each landmark; true cylinders black.",
    "errors": "Signed error of x, y and heading against time, with each estimator's own "
    "±3σ band (shaded).",
    "consistency": "Pose NEES (3 dof) and NIS of each matched observation (2 dof) against "
    "their two-sided 95 % chi-square bands (dashed).",
    "drift": "Position error against distance travelled along the ground truth.",
}


def write_html(
    evaluation: Evaluation, folder: Path, figures: Sequence[str], *, config_text: str = ""
) -> Path:
    """Write ``report.html`` beside the figures; returns its path."""
    m = evaluation.metrics()
    run = evaluation.run
    names = list(m["estimators"])
    est = m["estimators"]
    heads = ["metric"] + [LABELS.get(n, n) for n in names]
    rows = [[label] + [_fmt(_get(est[n], key)) for n in names] for key, label in METRIC_ROWS]
    status = [
        "status",
        *[
            '<span class="err">' + html.escape(str(est[n]["error"])) + "</span>"
            if est[n]["error"]
            else "ok"
            for n in names
        ],
    ]
    rows.append(status)

    timing = m["timing"]
    steps = max(1, int(timing["odometry_steps"]))
    t_rows = [
        [
            "front end (odometry, detection)",
            _fmt(timing["frontend_s"]),
            _fmt(1e3 * timing["frontend_s"] / steps),
        ]
    ]
    for n in names:
        e = evaluation.estimators[n]
        if e.run is None:
            continue
        t_rows.append(
            [LABELS.get(n, n), _fmt(e.run.runtime_s), _fmt(1e3 * e.run.runtime_s / steps)]
        )
        if e.run.query_s:
            t_rows.append([f"{LABELS.get(n, n)}: estimate queries", _fmt(e.run.query_s), ""])
    t_rows.append(["whole pass", _fmt(timing["total_s"]), _fmt(1e3 * timing["total_s"] / steps)])

    p_rows: list[list[str]] = []
    for key, pd in (("parity", m["parity"]), ("parity_batch", m["parity_batch"])):
        if pd["a"] is None:
            continue
        p_rows.append(
            [
                f"{LABELS.get(pd['a'], pd['a'])} vs {LABELS.get(pd['b'], pd['b'])}",
                _fmt(pd["final_position_diff_m"]),
                _fmt(pd["final_heading_diff_rad"]),
                _fmt(pd["final_pose_diff_sigma_a"]),
                _fmt(pd["final_pose_diff_sigma_b"]),
                _fmt(pd["landmarks_paired"]),
                _fmt(pd["landmark_diff_rms_m"]),
                _fmt(pd["landmark_diff_rms_sigma_a"]),
                _fmt(pd["landmark_diff_rms_sigma_b"]),
            ]
        )
        del key

    notes = list(m["notes"]) + list(m["warnings"])
    if not m["has_ground_truth"]:
        notes.insert(
            0,
            "This source has no ground truth: error metrics are absent (—), "
            "not zero; estimates, parity and NIS are shown.",
        )
    for n, err in m["failures"].items():
        notes.append(f"{LABELS.get(n, n)} failed and was dropped: {err}")
    for n, e in evaluation.estimators.items():
        if e.run is not None and e.run.rejected_updates:
            first = e.run.rejected_updates[0][1]
            notes.append(
                f"{LABELS.get(n, n)} refused {len(e.run.rejected_updates)} update(s) and went on "
                f"without them (first: {first})"
            )

    fig_html = "".join(
        f'<figure><img src="{html.escape(f)}" alt="{html.escape(f)}">'
        f"<figcaption>{html.escape(_CAPTIONS.get(Path(f).stem, ''))}</figcaption></figure>"
        for f in figures
    )
    labels = "".join(
        f"<li>{html.escape(str(k))}: {html.escape(str(v))}</li>"
        for k, v in evaluation.labels.items()
    )
    parts = [
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
        f"<title>twinslam report: {html.escape(run.recording_name)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>twinslam report: {html.escape(run.recording_name)}</h1>",
        f"<ul><li>alignment: {html.escape(evaluation.alignment.label)}</li>"
        f"<li>confidence level of bands and ellipses: {CONFIDENCE:.0%}</li>"
        f"<li>shared association: {'yes' if run.shared_association else 'no'}</li>{labels}</ul>",
        "".join(f'<p class="err">{html.escape(n)}</p>' for n in notes),
        f"<h2>Metrics ({html.escape(evaluation.alignment.label)})</h2>",
        _table(heads, rows),
        "<h2>Parity: EKF against the graph</h2>",
        _table(
            [
                "pair",
                "final position diff [m]",
                "final heading diff [rad]",
                "pose diff [σ of first]",
                "pose diff [σ of second]",
                "landmarks paired",
                "landmark diff RMS [m]",
                "landmark diff RMS [σ of first]",
                "landmark diff RMS [σ of second]",
            ],
            p_rows,
        )
        if p_rows
        else "<p>Parity needs both the EKF and the graph.</p>",
        "<h2>Timing (wall clock)</h2>",
        _table(["component", "total [s]", "per odometry step [ms]"], t_rows),
        "<h2>Figures</h2>",
        fig_html,
        "<h2>Configuration</h2>",
        f"<pre>{html.escape(config_text)}</pre>",
        "</body></html>",
    ]
    path = folder / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path

"""The ablation's report: the table, the map figures and the loop-closure view, in one folder.

Layout::

    OUT/metrics.json        the table (:func:`twinslam.compare.ablation.table_dict`)
    OUT/ablation.html       the report (no script, opens offline), PNG figures beside it
    OUT/scenario.yaml       the simulated scenario (the source of the saved configurations
                            when the scanner is not the world's own)
    OUT/landmarks/, OUT/compass/   each landmark variant's own result folder (twinslam run)

The map figures draw, per back end, one panel per variant and the ground truth beside them:
the scans placed at the estimated poses (what the map looks like to someone who trusts the
estimate), the 3-sigma ellipses of the pose at intervals and the mapped landmarks.  The
loop-closure view gives the online position error against time with its 3-sigma band and
marks the moments the robot sees its first landmarks again.
"""

from __future__ import annotations

import html
import json
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from twinslam.compare.ablation import ESTIMATORS, VARIANTS, Ablation, AblationRow, table_dict
from twinslam.compare.config import config_to_yaml
from twinslam.compare.geometry import PoseTrack, ellipse_points
from twinslam.compare.report_figures import COLOURS, _pyplot
from twinslam.compare.results import (
    RESULT_MARKER,
    _replace,
    check_output_folder,
    write_result_folder,
)
from twinslam.frontend.landmarks import LandmarkKind
from twinslam.frontend.types import Decision, FloatArray, ScanSample, TrajectoryPoint
from twinslam.sim.scenario import scenario_to_yaml

#: The probability inside a 3-sigma ellipse of a 2-D Gaussian (``chi2_2 = 9``).
THREE_SIGMA = float(chi2.cdf(9.0, 2))
#: At most this many scans are drawn per panel.
_SCANS = 250
#: A landmark matched again after this long unseen is a re-observation [s].
_REVISIT_S = 60.0
#: How many of the first landmarks the loop-closure view follows.
_FIRST = 3

_MARKERS = {int(LandmarkKind.CORNER): "s", int(LandmarkKind.DOOR_EDGE): "^",
            int(LandmarkKind.CYLINDER): "o", int(LandmarkKind.SENSOR): "D"}


def _scan_points(ablation: Ablation, poses: FloatArray, scans: list[ScanSample]) -> FloatArray:
    mount = ablation.recording.robot.lidar_mount
    out = []
    for (x, y, th), scan in zip(poses, scans, strict=True):
        r = np.asarray(scan.ranges, dtype=np.float64)
        ok = np.isfinite(r) & (r >= scan.range_min) & (r <= min(scan.range_max, 8.0))
        a = scan.angles()[ok] + mount.theta + th
        ox = x + math.cos(th) * mount.x - math.sin(th) * mount.y
        oy = y + math.sin(th) * mount.x + math.cos(th) * mount.y
        out.append(np.column_stack([ox + r[ok] * np.cos(a), oy + r[ok] * np.sin(a)]))
    return np.vstack(out) if out else np.zeros((0, 2))


def _walls(ax: Any, ablation: Ablation) -> None:
    for ring in ablation.rings:
        closed = np.vstack([ring, ring[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="0.75", lw=0.8, zorder=0)


def _panel(ax: Any, ablation: Ablation, trajectory: tuple[TrajectoryPoint, ...] | None,
           landmarks: FloatArray, kinds: FloatArray, title: str, colour: str) -> None:
    scans = ablation.recording.of_type(ScanSample)
    scans = scans[:: max(1, len(scans) // _SCANS)]
    t_ns = np.array([s.stamp_ns for s in scans], dtype=np.float64)
    truth = ablation.recording.truth()
    poses = PoseTrack(trajectory if trajectory else truth).at(t_ns)
    pts = _scan_points(ablation, poses, scans)
    _walls(ax, ablation)
    ax.scatter(pts[:, 0], pts[:, 1], s=0.2, color="0.2", alpha=0.35, linewidths=0)
    ax.plot(poses[:, 0], poses[:, 1], color=colour, lw=1.0)
    if trajectory:
        stamps = np.array([p.stamp_ns for p in trajectory])
        marks = np.arange(stamps[0], stamps[-1], 20e9)
        for t in marks:
            p = trajectory[int(np.clip(np.searchsorted(stamps, t), 0, len(stamps) - 1))]
            try:
                e = ellipse_points(np.array([p.pose.x, p.pose.y]), p.cov[:2, :2],
                                   confidence=THREE_SIGMA)
            except ValueError:
                continue
            ax.plot(e[:, 0], e[:, 1], color=colour, lw=0.7)
    for kind, marker in _MARKERS.items():
        sel = kinds == kind
        if sel.any():
            ax.plot(landmarks[sel, 0], landmarks[sel, 1], marker, mfc="none", color="crimson",
                    ms=5, mew=0.9)
    ax.set_aspect("equal", adjustable="box")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x [m]")
    ax.grid(True, alpha=0.25)


def map_figure(ablation: Ablation, backend: str) -> Any:
    """Truth and one panel per variant for one back end (module docstring)."""
    plt = _pyplot()
    fig, grid = plt.subplots(2, 2, figsize=(16, 10.5), sharex=True, sharey=True)
    axes = grid.ravel()
    truth_features = ablation.recording.true_features
    assert truth_features is not None
    _panel(axes[0], ablation, None, truth_features.positions,
           truth_features.kind_array().astype(np.float64), "ground truth: scans at the true "
           "poses,\ntrue corners (squares) and door edges (triangles)", COLOURS["truth"])
    rows = {(r.variant, r.estimator): r for r in ablation.rows}
    for ax, variant in zip(axes[1:], VARIANTS, strict=True):
        name = "odometry" if variant == "propagation" else backend
        ev = ablation.evaluations["landmarks" if variant == "propagation" else variant]
        er = ev.run.estimators.get(name)
        row = rows.get((variant, name))
        if er is None or not er.ok or er.final is None or row is None:
            ax.set_title(f"{VARIANTS[variant]}: failed")
            continue
        lm = er.final.landmarks
        kinds = (er.final.landmark_kinds if er.final.landmark_kinds is not None
                 else np.zeros(len(lm), dtype=np.int64))
        label = "dead reckoning" if variant == "propagation" else ESTIMATORS[backend]
        _panel(ax, ablation, er.trajectory, lm, kinds.astype(np.float64),
               f"{VARIANTS[variant]} ({label}):\nATE {_m(row.ate_m)}, heading RMSE "
               f"{_deg(row.heading_rmse_rad)}, {row.mapped} landmarks", COLOURS.get(name, "C0"))
    for ax in grid[:, 0]:
        ax.set_ylabel("y [m]")
    fig.suptitle(f"Maps of {ablation.world} (seed {ablation.seed}): scans at the estimated poses,"
                 " 3-sigma pose ellipses every 20 s, mapped landmarks; map frame, not aligned")
    fig.tight_layout()
    return fig


def loop_closure_figure(ablation: Ablation) -> Any:
    """Online position error and its 3-sigma band against time, re-observations marked."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(15, 4.8))
    truth = ablation.recording.truth()
    t0 = ablation.recording.start_ns
    for ax, variant in zip(axes, ("landmarks", "compass"), strict=True):
        run = ablation.runs[variant]
        for name in ("ekf", "graph"):
            er = run.estimators.get(name)
            if er is None or not er.ok or not er.online:
                continue
            t = np.array([e.stamp_ns for e in er.online], dtype=np.float64)
            true = PoseTrack(truth).at(t)
            est = np.array([[e.pose.x, e.pose.y] for e in er.online])
            err = np.hypot(*(est - true[:, :2]).T)
            sigma = np.array([math.sqrt(max(np.linalg.eigvalsh(e.pose_cov[:2, :2])[-1], 0.0))
                              for e in er.online])
            ts = (t - t0) * 1e-9
            colour = COLOURS.get(name, "C0")
            ax.plot(ts, err, color=colour, lw=1.2, label=f"{ESTIMATORS[name]} error")
            ax.fill_between(ts, 0.0, 3.0 * sigma, color=colour, alpha=0.15,
                            label=f"{ESTIMATORS[name]} 3-sigma (largest axis)")
        for i, stamp in enumerate(revisits(ablation, variant)):
            ax.axvline((stamp - t0) * 1e-9, color="black", lw=0.8, ls=":",
                       label="first landmarks seen again" if i == 0 else None)
        ax.set_title(f"{VARIANTS[variant]}: online position error [m] against time")
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[0].set_ylabel("position error [m]")
    fig.tight_layout()
    return fig


def revisits(ablation: Ablation, variant: str) -> list[int]:
    """Stamps at which the EKF matches one of its first landmarks after ``_REVISIT_S`` unseen."""
    er = ablation.runs[variant].estimators.get("ekf")
    if er is None:
        return []
    first: list[int] = []
    last: dict[int, int] = {}
    out: list[int] = []
    for report in er.reports:
        for o in report.outcomes:
            if o.landmark_id is None or o.decision is Decision.REJECTED:
                continue
            lid = int(o.landmark_id)
            if o.decision is Decision.NEW and len(first) < _FIRST:
                first.append(lid)
            if lid in first and lid in last and report.stamp_ns - last[lid] > _REVISIT_S * 1e9:
                out.append(report.stamp_ns)
            last[lid] = report.stamp_ns
    return sorted(set(out))


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f} m"


def _deg(v: float | None) -> str:
    return "-" if v is None else f"{math.degrees(v):.2f} deg"


def _cell(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _table_html(rows: tuple[AblationRow, ...]) -> str:
    head = ("variant", "estimator", "ATE [m]", "final error [m]", "heading RMSE [deg]",
            "mapped / true", "matched", "duplicates", "spurious", "missed",
            "map corner angle error max / RMS [deg] (vertices)")
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        name = "dead reckoning" if r.estimator == "odometry" else ESTIMATORS.get(r.estimator,
                                                                                 r.estimator)
        heading = None if r.heading_rmse_rad is None else math.degrees(r.heading_rmse_rad)
        cells = (VARIANTS[r.variant], name, _cell(r.ate_m), _cell(r.final_error_m),
                 _cell(heading, 2), f"{r.mapped} / {r.true}", str(r.matched),
                 str(r.duplicates), str(r.spurious), str(r.missed),
                 f"{_cell(r.corner_angle_max_deg, 2)} / {_cell(r.corner_angle_rms_deg, 2)} "
                 f"({r.corner_angles})")
        out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    return "\n".join([*out, "</table>"])


def write_ablation(ablation: Ablation, out: Path, *, command: str) -> Path:
    """Write the ablation folder (module docstring) atomically; returns ``out/ablation.html``."""
    out = Path(out)
    check_output_folder(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    plt = _pyplot()
    try:
        for variant, evaluation in ablation.evaluations.items():
            write_result_folder(evaluation, tmp / variant,
                                config_yaml=config_to_yaml(ablation.configs[variant]))
        figures = []
        for name, fig in (("map_ekf.png", map_figure(ablation, "ekf")),
                          ("map_graph.png", map_figure(ablation, "graph")),
                          ("loop_closure.png", loop_closure_figure(ablation))):
            fig.savefig(tmp / name, dpi=110)
            plt.close(fig)
            figures.append(name)
        (tmp / RESULT_MARKER).write_text(
            json.dumps(_clean(table_dict(ablation)), indent=2, allow_nan=False) + "\n",
            encoding="utf-8",
        )
        (tmp / "ablation.html").write_text(_html(ablation, figures, command), encoding="utf-8")
        (tmp / "scenario.yaml").write_text(scenario_to_yaml(ablation.scenario), encoding="utf-8")
        _replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out / "ablation.html"


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _html(ablation: Ablation, figures: list[str], command: str) -> str:
    imgs = "\n".join(f'<p><img src="{html.escape(f)}" alt="{html.escape(f)}" '
                     'style="max-width:100%"></p>' for f in figures)
    links = " &middot; ".join(f'<a href="{v}/report.html">{html.escape(VARIANTS[v])} report</a>'
                              for v in ablation.evaluations)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>twinslam ablation: {html.escape(ablation.world)} seed {ablation.seed}</title>
<style>body{{font-family:sans-serif;margin:1.5em}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 7px;text-align:right}} th{{background:#eee}}</style>
</head><body>
<h1>Ablation on {html.escape(ablation.world)} (seed {ablation.seed}, scanner
{html.escape(ablation.scanner)})</h1>
<p>One recording, corner and door-edge landmarks, Mahalanobis gating.  Propagation only is the
dead reckoning (an EKF or graph without measurements gives the same).  ATE and errors against
ground truth in the map frame, not aligned; landmarks matched to true landmarks of their own kind
within {ablation.configs["landmarks"].metrics.landmark_gate_m} m.  The map corner angle error is
the map's angle at a wall vertex whose two neighbours are mapped, minus the true angle.</p>
<p><code>{html.escape(command)}</code></p>
{_table_html(ablation.rows)}
<p>{links}</p>
{imgs}
</body></html>
"""

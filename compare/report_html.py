"""The HTML page of a pass: :func:`write_html`.

One self-contained ``report.html`` beside the PNG figures of
:mod:`twinslam.compare.report_figures`: every metric per estimator, the parity between the EKF
and the graph, the timing per component, notes and warnings, the figures with captions and the
run's configuration.  It opens offline (no scripts, no remote resources).
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twinslam.compare.evaluation import LABELS, Evaluation
from twinslam.compare.metrics import CONFIDENCE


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


#: the drift table's columns: (key of ``estimators.X.drift`` in metrics.json, header)
DRIFT_ROWS: Sequence[tuple[str, str]] = (
    ("landmark_free_stretches", "landmark-free stretches"),
    ("landmark_free_m", "their length [m]"),
    ("growth_per_m_median", "error growth, median [m/m]"),
    ("growth_per_m_max", "error growth, largest [m/m]"),
    ("nees_mean_landmark_free", "pose NEES in them (3 dof)"),
    ("loop_closures", "loop closures"),
    ("correction_mean_m", "correction, mean [m]"),
    ("correction_max_m", "correction, largest [m]"),
)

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
    "errors": "Signed error of x, y and heading (wrapped into (-π, π]) against time, with each "
    "estimator's own ±3σ band (shaded; the heading's clipped at ±π).",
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

    d_rows = [
        [LABELS.get(n, n)] + [_fmt(est[n]["drift"].get(key)) for key, _ in DRIFT_ROWS]
        for n in names
        if est[n].get("drift")
    ]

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
        "<h2>Drift: landmark-free stretches and loop closures (online estimates)</h2>",
        _table(["estimator"] + [label for _, label in DRIFT_ROWS], d_rows)
        + f"<p>A stretch is landmark-free when no landmark is matched for at least "
        f"{evaluation.config.landmark_free_s:g} s; a loop closure is a landmark matched again "
        f"after {evaluation.config.resighting_gap_s:g} s without, its correction the position "
        "error just before it minus the error just after.</p>"
        if d_rows
        else "<p>The drift table needs ground truth and a back end that matched landmarks.</p>",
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


__all__ = ["DRIFT_ROWS", "METRIC_ROWS", "write_html"]

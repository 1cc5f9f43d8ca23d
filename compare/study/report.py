"""The study report: ``DIR/report.html`` beside its PNG figures.

:func:`collect` gathers from a study folder the table's rows and every finished run's series
(:mod:`twinslam.compare.study.series`) and computes the statistics over runs
(:mod:`twinslam.compare.study.stats`); :func:`write_report` writes the figures
(:mod:`twinslam.compare.study.figures`) and one self-contained page like the run report's
(:mod:`twinslam.compare.report_html`): no scripts, no remote resources.  The page states per
estimator the share of time its average NEES and NIS are inside their 95 % bands and the
verdict, the accuracy per estimator and axis value, the paired differences with their bootstrap
intervals, the failed runs and the study file.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twinslam.compare.evaluation import LABELS
from twinslam.compare.metrics import CONFIDENCE
from twinslam.compare.report_html import _CSS, _fmt, _table
from twinslam.compare.runner import ESTIMATORS
from twinslam.compare.study.figures import StudyData, write_figures
from twinslam.compare.study.series import read_series
from twinslam.compare.study.spec import Study
from twinslam.compare.study.stats import (
    CONSISTENT_SHARE,
    average_nees,
    average_nis,
    drift_band,
    paired_difference,
)
from twinslam.compare.study.table import study_rows
from twinslam.compare.study.worker import RUNS, atomic_write_text, finished

#: the paired differences the report shows (first minus second), where both were run
PAIRS = (("ekf", "graph"), ("ekf", "graph_batch"))


def collect(study: Study, study_dir: Path) -> StudyData:
    """Everything the report shows, from the finished runs of ``study`` in ``study_dir``."""
    rows = study_rows(study, study_dir)
    present = {r["estimator"] for r in rows if r.get("estimator") and not r.get("error")}
    names = [n for n in ESTIMATORS if n in present] + sorted(present - set(ESTIMATORS))
    nees: dict[str, list[tuple[Any, Any]]] = {n: [] for n in names}
    nis: dict[str, list[tuple[Any, Any]]] = {n: [] for n in names}
    drift: dict[str, list[tuple[Any, Any]]] = {n: [] for n in names}
    runs = 0
    for spec in study.runs:
        if not finished(study_dir, spec.id):
            continue
        runs += 1
        for name, s in read_series(study_dir / RUNS / spec.id).items():
            if name not in nees:
                continue
            if len(s.stamps_s):
                nees[name].append((s.stamps_s, s.nees))
                drift[name].append((s.distance_m, s.position_error_m))
            if len(s.nis):
                nis[name].append((s.nis_stamps_s, s.nis))
    ate: dict[tuple[str, str], float] = {
        (r["run"], r["estimator"]): float(r["ate_rmse_m"])
        for r in rows
        if r.get("estimator") and r.get("ate_rmse_m") is not None
    }
    run_ids = [s.id for s in study.runs]
    differences: dict[str, list[float]] = {}
    paired = {}
    for a, b in PAIRS:
        if a in present and b in present:
            both = [i for i in run_ids if (i, a) in ate and (i, b) in ate]
            first, second = [ate[(i, a)] for i in both], [ate[(i, b)] for i in both]
            paired[f"{a}-{b}"] = paired_difference(first, second)
            differences[f"{a}-{b}"] = [x - y for x, y in zip(first, second, strict=True)]
    return StudyData(
        estimators=tuple(names),
        rows=rows,
        axes=tuple(a for a in study.axes if a != "seed"),
        nees={n: average_nees(v) for n, v in nees.items() if v},
        nis={n: average_nis(v) for n, v in nis.items() if v},
        drift={n: drift_band(v) for n, v in drift.items() if v},
        paired=paired,
        differences=differences,
        runs=runs,
    )


def _label(name: str) -> str:
    return LABELS.get(name, name)


def _pct(value: float | None) -> str:
    return _fmt(None if value is None else 100.0 * value, 3)


def _consistency_rows(data: StudyData) -> list[list[str]]:
    rows = []
    for name in data.estimators:
        a, b = data.nees.get(name), data.nis.get(name)
        rows.append(
            [
                _label(name),
                _pct(a.share("inside")) if a else _fmt(None),
                _pct(a.share("above")) if a else _fmt(None),
                _pct(a.share("below")) if a else _fmt(None),
                html.escape(a.verdict) if a else _fmt(None),
                _pct(b.share("inside")) if b else _fmt(None),
                html.escape(b.verdict) if b else _fmt(None),
            ]
        )
    return rows


def _median(values: Sequence[Any]) -> float | None:
    v = [float(x) for x in values if isinstance(x, (int, float)) and np.isfinite(x)]
    return float(np.median(v)) if v else None


def _accuracy_rows(data: StudyData) -> list[list[str]]:
    groups: list[tuple[str, dict[str, Any]]] = [("all runs", {})]
    for axis in data.axes:
        for v in dict.fromkeys(r.get(axis) for r in data.rows if r.get("estimator")):
            groups.append((f"{axis} = {v}", {axis: v}))
    out = []
    for label, match in groups:
        for name in data.estimators:
            sel = [
                r
                for r in data.rows
                if r.get("estimator") == name and all(r.get(k) == v for k, v in match.items())
            ]
            if not sel:
                continue
            out.append(
                [
                    html.escape(label),
                    _label(name),
                    _fmt(len(sel)),
                    _fmt(_median([r.get("ate_rmse_m") for r in sel])),
                    _fmt(_median([r.get("final_position_error_m") for r in sel])),
                    _fmt(_median([r.get("nees_mean") for r in sel])),
                    _fmt(_median([r.get("final_nees") for r in sel])),
                ]
            )
    return out


def _paired_rows(data: StudyData) -> list[list[str]]:
    out = []
    for key, p in data.paired.items():
        a, b = key.split("-", 1)
        out.append(
            [
                f"{_label(a)} − {_label(b)}",
                _fmt(p.runs),
                _fmt(p.mean),
                _fmt(p.low),
                _fmt(p.high),
                _pct(p.a_better),
            ]
        )
    return out


_CAPTIONS: Mapping[str, str] = {
    "study_consistency": "Average pose NEES over the runs and pooled NIS against time, each with "
    "its two-sided 95 % chi-square band (shaded, dashed edges; Bar-Shalom, Li & Kirubarajan "
    "2001, sec. 5.4).  Above the band: optimistic, below: pessimistic.",
    "study_accuracy": "ATE RMSE and final position error per run, per estimator and axis value.",
    "study_paired": "ATE difference run by run (same recording), with the mean and its BCa "
    "bootstrap 95 % confidence interval.",
    "study_drift": "Position error against the distance travelled along the ground truth: "
    "median and the central 90 % over runs.",
    "study_parity": "EKF against the graph at the end of each run, in units of either's sigma.",
    "study_axes": "Per swept axis: median ATE and median of each run's mean NEES (3 = the "
    "expected value of a consistent estimator, dotted) against the axis value.",
}


def write_report(study: Study, study_dir: Path) -> Path:
    """Write the study report into ``study_dir``; returns the page's path."""
    data = collect(study, study_dir)
    figures = write_figures(data, study_dir)
    failed = [r for r in data.rows if r.get("status") == "failed"]
    broken = [r for r in data.rows if r.get("estimator") and r.get("error")]
    notes = [f"run {r['run']} failed: {r['error']}" for r in failed]
    notes += [f"run {r['run']}: {_label(r['estimator'])} failed: {r['error']}" for r in broken]
    pending = len(study.runs) - data.runs - len(failed)
    if pending:
        notes.insert(0, f"{pending} of {len(study.runs)} runs have not finished yet.")
    fig_html = "".join(
        f'<figure><img src="{html.escape(f)}" alt="{html.escape(f)}">'
        f"<figcaption>{html.escape(_CAPTIONS.get(Path(f).stem, ''))}</figcaption></figure>"
        for f in figures
    )
    title = f"twinslam study: {html.escape(study.name)}"
    axes = ", ".join(study.axes)
    parts = [
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
        f"<title>{title}</title><style>{_CSS}</style></head><body>",
        f"<h1>{title}</h1>",
        f"<ul><li>runs: {len(study.runs)} ({data.runs} finished, {len(failed)} failed)</li>"
        f"<li>swept: {html.escape(axes)}</li>"
        f"<li>confidence level of every band and interval: {CONFIDENCE:.0%}</li>"
        "<li>errors without alignment, at the ground-truth stamps</li></ul>",
        "".join(f'<p class="err">{html.escape(n)}</p>' for n in notes),
        "<h2>Consistency</h2>",
        f"<p>Verdict: consistent when the average is inside its band for at least "
        f"{CONSISTENT_SHARE:.0%} of the time, else the side it leaves the band to more often "
        "(optimistic: above, the covariance too small for the errors).</p>",
        _table(
            [
                "estimator",
                "NEES inside [%]",
                "above [%]",
                "below [%]",
                "NEES verdict",
                "NIS inside [%]",
                "NIS verdict",
            ],
            _consistency_rows(data),
        ),
        "<h2>Accuracy</h2>",
        _table(
            [
                "runs",
                "estimator",
                "n",
                "median ATE [m]",
                "median final error [m]",
                "median NEES mean",
                "median final NEES",
            ],
            _accuracy_rows(data),
        ),
        "<h2>Paired differences of the ATE</h2>",
        _table(
            [
                "difference",
                "runs",
                "mean [m]",
                "95 % CI low [m]",
                "95 % CI high [m]",
                "runs first is better [%]",
            ],
            _paired_rows(data),
        )
        if data.paired
        else "<p>Paired differences need both the EKF and the graph.</p>",
        "<h2>Figures</h2>",
        fig_html,
        "<h2>Study file</h2>",
        f"<pre>{html.escape(study.text)}</pre>",
        "</body></html>",
    ]
    path = study_dir / "report.html"
    atomic_write_text(path, "\n".join(parts))
    return path


__all__ = ["PAIRS", "collect", "write_report"]

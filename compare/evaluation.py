"""The judge's numbers on a pass: metrics per estimator and parity, as ``metrics.json``.

:func:`evaluate` turns a :class:`RunResult` into an :class:`Evaluation` (all numbers, through
:mod:`twinslam.compare.metrics`, :mod:`twinslam.compare.map_metrics` and
:mod:`twinslam.compare.parity`); :meth:`Evaluation.metrics` is the ``metrics.json`` structure,
in which a value that cannot be known (no ground truth, an estimator that failed or was not
run) is ``None`` (JSON ``null``), never zero.  The figures and
the HTML page that show an Evaluation are :mod:`twinslam.compare.report_figures` and
:mod:`twinslam.compare.report_html`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twinslam.compare.config import MetricsConfig
from twinslam.compare.drift_table import DriftTable, drift_table
from twinslam.compare.map_metrics import MapErrors, map_errors, map_errors_by_kind
from twinslam.compare.metrics import (
    CONFIDENCE,
    Alignment,
    AssociationScores,
    Consistency,
    NisSeries,
    TrajectoryErrors,
    association_scores,
    consistency,
    nis_series,
    trajectory_errors,
)
from twinslam.compare.parity import Parity, parity
from twinslam.compare.runner import ESTIMATORS, EstimatorRun, RunResult
from twinslam.frontend.errors import InputError
from twinslam.frontend.landmarks import LandmarkKind
from twinslam.frontend.types import Decision, TrajectoryPoint

#: How each estimator is named in figures, tables and notes.
LABELS: Mapping[str, str] = {
    "truth": "ground truth",
    "odometry": "odometry",
    "ekf": "EKF",
    "graph": "graph (iSAM2)",
    "graph_batch": "graph (batch LM)",
}


@dataclass(frozen=True)
class EstimatorEvaluation:
    """Every metric of one estimator (``None`` where it cannot be known)."""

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
    #: the map scored kind by kind, where the run's landmarks have kinds
    map_by_kind: Mapping[LandmarkKind, MapErrors] = field(default_factory=dict)
    #: landmark-free stretches and loop closures of the online trajectory
    drift: DriftTable | None = None

    @property
    def error(self) -> str | None:
        if self.run is None:
            return "not run"
        return self.run.error


@dataclass(frozen=True)
class Evaluation:
    """Every metric of every estimator of a pass, the parity between back ends, and labels."""

    run: RunResult
    alignment: Alignment
    estimators: Mapping[str, EstimatorEvaluation]
    parity: Parity | None
    parity_batch: Parity | None
    labels: Mapping[str, Any]
    #: how it was measured
    config: MetricsConfig = field(default_factory=MetricsConfig)

    @property
    def time_origin_ns(self) -> int:
        """Time zero of the report's time axes: the first ground-truth stamp, else the run's
        start."""
        return self.run.truth[0].stamp_ns if self.run.truth else self.run.start_ns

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
            "estimators": {
                name: _estimator_dict(e, run.start_ns) for name, e in self.estimators.items()
            },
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
        from twinslam.compare.self_metrics import clutter_warnings, without_truth

        out["without_truth"] = without_truth(self)
        out["clutter"] = clutter_warnings(out["without_truth"])
        out["notes"] += out["clutter"]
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


def _estimator_dict(e: EstimatorEvaluation, start_ns: int) -> dict[str, Any]:
    t, m, c = e.trajectory, e.map, e.consistency
    failed_ns = e.run.error_stamp_ns if e.run is not None else None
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
            # the rigid fit (x, y, theta) laid on a map built in its own frame, else null
            "rigid_fit": list(m.fit) if m and m.fit else None,
            "matched": m.matched if m and m.true else None,
            "duplicates": m.duplicates if m and m.true else None,
            "spurious": m.spurious if m and m.true else None,
            "missed": m.missed if m and m.true else None,
            "gate_m": m.gate_m if m else None,
        },
        **(
            {"landmarks_by_kind": {k.label: _map_dict(v) for k, v in e.map_by_kind.items()}}
            if e.map_by_kind
            else {}
        ),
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
        **(
            {"diagnostics": dict(e.run.diagnostics)}
            if e.run is not None and e.run.diagnostics
            else {}
        ),
        "drift": e.drift.as_dict() if e.drift is not None else None,
        # measurement noise as the innovations show it, beside the configured noise
        "innovation_noise": (
            {k: dict(v) for k, v in e.run.innovation_noise.items()}
            if e.run is not None and e.run.innovation_noise
            else None
        ),
        **_consistency_dict(e, start_ns),
        "runtime_s": e.run.runtime_s if e.run is not None else None,
        "query_s": e.run.query_s if e.run is not None else None,
        "error": e.error,
        # when the back end failed [s into the recording]; null: it did not, or at the end
        "failed_at_s": None if failed_ns is None else (failed_ns - start_ns) / 1e9,
        **({"batch": dict(e.run.extra)} if e.run is not None and e.run.extra else {}),
    }


def _consistency_dict(e: EstimatorEvaluation, start_ns: int) -> dict[str, Any]:
    """The consistency monitor's summary and its inconsistency episodes (times in seconds from
    the recording's start), for a back end that has one."""
    record = e.run.consistency if e.run is not None else None
    if record is None:
        return {}
    return {
        "consistency": record.summary(),
        "episodes": [episode.as_dict(start_ns) for episode in record.episodes],
    }


def _map_dict(m: MapErrors) -> dict[str, Any]:
    return {
        "estimated": m.estimated,
        "true": m.true,
        "matched": m.matched,
        "rmse_m": m.rmse_m,
        "duplicates": m.duplicates,
        "spurious": m.spurious,
        "missed": m.missed,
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


def _fit_pairs(
    run: RunResult, er: EstimatorRun, scores: AssociationScores | None
) -> list[tuple[int, int]]:
    """Without robot ground truth the map is in the run's own frame: the pairs ``(estimated
    index, true index)`` its rigid fit uses, each mapped landmark with the true landmark that
    owns most of its observations (by the observations' true identities)."""
    true = run.scored_truth
    if run.truth or true is None or scores is None or er.final is None:
        return []
    true_index = {int(t): k for k, t in enumerate(true.ids)}
    return [
        (i, true_index[owner])
        for i, lid in enumerate(er.final.landmark_ids.tolist())
        if (owner := scores.owners.get(int(lid))) is not None and owner in true_index
    ]


def evaluate(
    run: RunResult,
    metrics: MetricsConfig | None = None,
    *,
    labels: Mapping[str, Any] | None = None,
) -> Evaluation:
    """Every metric of every estimator of ``run`` (those not run get ``None`` throughout),
    measured as ``metrics`` says (its defaults when ``None``)."""
    metrics = metrics if metrics is not None else MetricsConfig()
    alignment = Alignment(metrics.alignment)
    max_time_diff_s, landmark_gate_m = metrics.max_time_diff_s, metrics.landmark_gate_m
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
        scores = association_scores(er.associations)
        kinds = er.final.landmark_kinds if er.final is not None else None
        scored = run.scored_truth
        nis = nis_series(er.reports)
        decides = any(r.outcomes for r in er.reports)  # dead reckoning decides nothing
        decisions = (
            {d.value: sum(r.count(d) for r in er.reports) for d in Decision} if decides else {}
        )
        estimators[name] = EstimatorEvaluation(
            name=name,
            run=er,
            trajectory=traj,
            map=map_errors(
                landmarks,
                run.scored_truth,
                gate_m=landmark_gate_m,
                kinds=kinds,
                fit_pairs=_fit_pairs(run, er, scores),
            ),
            map_by_kind=(
                map_errors_by_kind(landmarks, scored, gate_m=landmark_gate_m, kinds=kinds)
                if scored is not None and scored.kinds is not None
                else {}
            ),
            consistency=consistency(traj.nees if traj else None, nis),
            nis=nis,
            decisions=decisions,
            online=online,
            note=note,
            association=scores,
            drift=drift_table(
                er.reports,
                online,
                run.truth[0].stamp_ns if run.truth else run.start_ns,
                landmark_free_s=metrics.landmark_free_s,
                resighting_gap_s=metrics.resighting_gap_s,
            ),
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
        config=metrics,
    )


__all__ = ["LABELS", "EstimatorEvaluation", "Evaluation", "evaluate"]

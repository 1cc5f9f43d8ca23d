"""What a report marks about drift: the simulator's unmodelled events, the times a landmark is
seen again after a gap (where drift is corrected), and what the estimators did not explain.

- **Unmodelled events**: the recording's metadata ``events`` (the simulator's slip patches,
  bumps, kidnaps and collisions, :mod:`twinslam.sim.events`), as :class:`Marker` spans.
- **First sightings**: per estimator, the times it created a landmark.
- **Re-sightings**: per estimator, each time a landmark is matched again after at least
  ``metrics.resighting_gap_s`` without a match of it (a return to mapped ground: the loop
  closures of a landmark map), from its update reports
  (:func:`~twinslam.compare.drift_table.resightings`).
- **Unexplained** (:func:`unexplained`): per estimator, innovations far out of the gate
  (rejected by the known-association gate, or applied with ``d2`` above
  ``metrics.unexplained_d2``), and the intervals where the estimate's error leaves its own
  ±3σ band in x, y or heading (a jump or a drift that its covariance does not cover).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinslam.compare.drift_table import first_sightings, resightings
from twinslam.compare.evaluation import EstimatorEvaluation, Evaluation
from twinslam.frontend.types import Decision

#: an error outside the band for less than this is not reported [s]
MIN_OUTSIDE_S = 1.0


@dataclass(frozen=True)
class Marker:
    """A span ``[start_s, end_s]`` (equal for an instant) from the start of the run."""

    kind: str
    start_s: float
    end_s: float


def sim_events(evaluation: Evaluation) -> list[Marker]:
    """The recording's unmodelled events (metadata ``events``), times from the run's start."""
    t0 = evaluation.time_origin_ns
    out = []
    for item in evaluation.run.metadata.get("events", []) or []:
        try:
            out.append(
                Marker(str(item["kind"]), (int(item["start_ns"]) - t0) / 1e9,
                       (int(item["end_ns"]) - t0) / 1e9)
            )
        except (KeyError, TypeError, ValueError):
            continue  # a foreign recording's metadata: nothing to mark
    return out


def _outside(e: EstimatorEvaluation, t0_ns: int) -> list[Marker]:
    t = e.trajectory
    if t is None or len(t.stamps_s) == 0:
        return []
    err, sig = np.abs(t.error_xyt), t.sigma_xyt
    out_mask = np.any(err > 3.0 * sig, axis=1)
    times = t.stamps_s - t0_ns / 1e9
    spans = []
    edges = np.flatnonzero(np.diff(np.r_[0, out_mask.astype(np.int8), 0]))
    for a, b in edges.reshape(-1, 2):
        start, end = float(times[a]), float(times[b - 1])
        if end - start >= MIN_OUTSIDE_S:
            spans.append(Marker("outside 3σ", start, end))
    return spans


def unexplained(evaluation: Evaluation) -> list[str]:
    """One line per estimator that met something its models did not explain (module
    docstring); empty when nothing was found."""
    gate_d2 = evaluation.config.unexplained_d2
    t0 = evaluation.time_origin_ns
    known = evaluation.labels.get("association") == "known"
    lines = []
    for name, e in evaluation.estimators.items():
        if e.run is None or not e.run.ok or name == "odometry":
            continue
        far: list[float] = []
        for report in e.run.reports:
            for o in report.outcomes:
                rejected = known and o.decision is Decision.REJECTED
                applied_far = (
                    o.decision is Decision.MATCHED
                    and o.mahalanobis_sq is not None
                    and o.mahalanobis_sq > gate_d2
                )
                if rejected or applied_far:
                    far.append((report.stamp_ns - t0) / 1e9)
        parts = []
        if far:
            parts.append(
                f"{len(far)} innovations far out of the gate (d2 > {gate_d2:g}), "
                f"{far[0]:.1f}-{far[-1]:.1f} s"
            )
        spans = _outside(e, t0)
        if spans:
            total = sum(s.end_s - s.start_s for s in spans)
            first = ", ".join(f"{s.start_s:.1f}-{s.end_s:.1f} s" for s in spans[:3])
            more = f" and {len(spans) - 3} more" if len(spans) > 3 else ""
            parts.append(f"error beyond its 3σ for {total:.1f} s ({first}{more})")
        if parts:
            lines.append(f"unexplained: {name}: " + "; ".join(parts))
    events = sim_events(evaluation)
    if events and lines:
        listed = ", ".join(
            f"{m.kind} {m.start_s:.1f} s" if m.end_s == m.start_s
            else f"{m.kind} {m.start_s:.1f}-{m.end_s:.1f} s"
            for m in events
        )
        lines.append(f"unmodelled events in the recording: {listed}")
    return lines


def mark(ax: object, evaluation: Evaluation, *, resighted_by: str | None = None) -> None:
    """Draw the events (red spans and lines) and, for ``resighted_by``'s reports, the
    re-sightings (grey dotted lines) and first sightings (green dotted lines) on a matplotlib
    axis whose x is time [s] from the start."""
    from typing import Any

    axis: Any = ax
    for m in sim_events(evaluation):
        if m.end_s > m.start_s:
            axis.axvspan(m.start_s, m.end_s, color="red", alpha=0.10, lw=0)
        else:
            axis.axvline(m.start_s, color="red", lw=1.0, ls="--")
    if resighted_by is None:
        return
    e = evaluation.estimators.get(resighted_by)
    if e is None or e.run is None or not e.run.ok:
        return
    gap_s = evaluation.config.resighting_gap_s
    for t, _ in resightings(e.run.reports, evaluation.time_origin_ns, gap_s):
        axis.axvline(t, color="0.4", lw=0.6, ls=":")
    for t in sorted({t for t, _ in first_sightings(e.run.reports, evaluation.time_origin_ns)}):
        axis.axvline(t, color="tab:green", lw=0.6, ls=(0, (1, 3)), alpha=0.7)

"""What the report marks about drift (compare/drift_events.py): re-sightings after a gap and
the recording's unmodelled events."""

from __future__ import annotations

from twinslam.compare.drift_events import resightings
from twinslam.frontend.types import Decision, ObservationOutcome, UpdateReport

S = 1_000_000_000


def _report(t_s: float, *ids: int, decision: Decision = Decision.MATCHED) -> UpdateReport:
    return UpdateReport(
        round(t_s * S), tuple(ObservationOutcome(i, decision, lid) for i, lid in enumerate(ids))
    )


def test_a_landmark_matched_after_the_gap_is_a_resighting_and_a_rejection_is_not() -> None:
    reports = [
        _report(0.0, 1, 2),
        _report(5.0, 1),
        _report(14.0, 2),  # 14 s after its last match
        _report(16.0, 1, decision=Decision.REJECTED),  # not a sighting
        _report(17.0, 1),  # 12 s after its last match
        _report(20.0, 1, 2),  # too soon for either
    ]
    assert resightings(reports, start_ns=0, gap_s=10.0) == [(14.0, 2), (17.0, 1)]
    assert resightings(reports, start_ns=2 * S, gap_s=13.0) == [(12.0, 2)]

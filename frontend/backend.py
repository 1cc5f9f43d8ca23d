"""The protocol every back end follows, and the capabilities a back end may declare.

``predict(step)`` with every :class:`OdometryStep`; ``update(observations)`` with every batch
of range-bearing observations, returning what it did; ``estimate()`` for the current belief;
``trajectory()`` for the poses it estimated (online for a filter, smoothed for a graph).
In "shared association" mode the runner passes another back end's decisions to ``update``.

Capabilities are small protocols the runner asks by type (``isinstance``), never by name:
:class:`HeadingUpdates` (structural-compass headings), :class:`Smoother` (a batch solution at the
end), :class:`Diagnostics` (counts for the report).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from twinslam.frontend.lines import HeadingObservation
from twinslam.frontend.types import (
    Association,
    Estimate,
    ObservationOutcome,
    Observations,
    OdometryStep,
    TrajectoryPoint,
    UpdateReport,
)


class Backend(Protocol):
    name: str

    def predict(self, step: OdometryStep) -> None:
        ...

    def update(
        self, observations: Observations, associations: Sequence[Association] | None = None
    ) -> UpdateReport:
        ...

    def estimate(self) -> Estimate:
        ...

    def trajectory(self) -> list[TrajectoryPoint]:
        """The estimated trajectory: a filter's per-step history, a smoother's current solution."""
        ...


@runtime_checkable
class HeadingUpdates(Protocol):
    """A back end that takes structural-compass heading measurements."""

    def heading(self) -> tuple[float, float]: ...

    def update_heading(self, heading: HeadingObservation) -> ObservationOutcome: ...


@dataclass(frozen=True)
class BatchSolution:
    """A smoother's solution over the whole run (the ``graph_batch`` estimator).

    ``diagnostics`` holds the solver's figures (iterations, initial and final error, ...);
    ``reassociated`` the ``(stamp_ns, observation index, landmark id)`` of observations the
    online policy rejected that the smoother placed, ``unmatched`` those of online matches it
    took out.
    """

    trajectory: tuple[TrajectoryPoint, ...]
    estimate: Estimate
    diagnostics: Mapping[str, float] = field(default_factory=dict)
    reassociated: tuple[tuple[int, int, int], ...] = ()
    unmatched: tuple[tuple[int, int, int], ...] = ()


@runtime_checkable
class Smoother(Protocol):
    """A back end that can also solve the whole problem at once at the end of a run."""

    def batch(self) -> BatchSolution: ...


@runtime_checkable
class Diagnostics(Protocol):
    """A back end that counts things worth reporting (for example updates of a variant)."""

    def diagnostics(self) -> Mapping[str, float]: ...


def diagnostics_of(part: object) -> dict[str, float]:
    """``part``'s diagnostics (a back end's or an association policy's), ``{}`` without any."""
    return dict(part.diagnostics()) if isinstance(part, Diagnostics) else {}

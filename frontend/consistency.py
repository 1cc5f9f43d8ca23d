"""A consistency monitor: normalised squared errors over a sliding window against their
chi-square band, and the inconsistency episodes it opens and closes.

Under a consistent estimator the normalised innovation squared of an accepted update,
``eps = y^T S^-1 y``, is chi-square with ``n_z`` degrees of freedom (the measurement's
dimension); the sum over a window of updates is chi-square with the summed dimensions ``D``.
The window is consistent while ::

    chi2.ppf((1 - c) / 2, D)  <=  sum eps  <=  chi2.ppf((1 + c) / 2, D)

at confidence ``c`` (Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, 2001, section 5.4.2, the time-average NIS test, here over a sliding window of
``window_s`` seconds instead of Monte Carlo runs).  A sum above the band means the estimator's
innovations are larger than its covariance admits: it is overconfident or lost.  That opens an
**inconsistency episode** (:class:`Episode`); the episode closes at the first test of a fresh
window that is back at or below the upper bound.  A sum below the band (the estimator is too
cautious) is counted, never an episode.

:class:`ConsistencyMonitor` takes the normalised errors batch by batch (one test per batch, once
the window holds ``min_updates`` of them) and keeps every episode with what was done during it
(:meth:`ConsistencyMonitor.note`); what to do is the estimator's business (the EKF's is
:mod:`twinslam.ekf.lost`).  The same monitor serves a smoother's whitened factor errors, for
which the band is only a report: a residual evaluated at an estimate that used it is smaller
than an innovation (its expectation is ``n_z`` less the measurement's leverage).

:class:`ConsistencyReport` is the capability a back end declares to hand its record to the
comparison layer (``metrics.json``, the error plot).
"""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from scipy.stats import chi2

from twinslam.frontend.checks import require_fraction, require_positive
from twinslam.frontend.errors import ConfigError

__all__ = [
    "ConsistencyConfig",
    "ConsistencyMonitor",
    "ConsistencyRecord",
    "ConsistencyReport",
    "Episode",
    "WindowTest",
]


@dataclass(frozen=True)
class ConsistencyConfig:
    """The sliding-window chi-square test of a back end's normalised errors.

    - ``enabled``: run the monitor (its record goes to ``metrics.json``).
    - ``window_s``: the window [s]: the normalised errors of the updates of the last this many
      seconds are summed.  Choose it long enough to hold tens of updates (a test over few
      updates says little) and short against the time in which an estimator gets lost.
    - ``min_updates``: no test until the window holds this many normalised errors (also the
      size of the fresh window that must pass before an episode closes).
    - ``confidence``: the two-sided band's confidence ``c``; the upper bound is
      ``chi2.ppf((1 + c) / 2, D)``.  The window is tested after every batch and successive
      windows overlap, so a consistent estimator exceeds the bound somewhere in a long run more
      often than ``(1 - c) / 2`` of the time: keep ``c`` close to 1.
    """

    enabled: bool = True
    window_s: float = 5.0
    min_updates: int = 20
    confidence: float = 0.9999

    def __post_init__(self) -> None:
        require_positive("consistency", error=ConfigError, window_s=self.window_s)
        require_fraction("consistency", error=ConfigError, confidence=self.confidence)
        if not 0.0 < self.confidence < 1.0:
            raise ConfigError(f"consistency.confidence must be in (0, 1), got {self.confidence}")
        if isinstance(self.min_updates, bool) or not (
            isinstance(self.min_updates, int) and self.min_updates >= 1
        ):
            raise ConfigError(
                f"consistency.min_updates must be an integer >= 1, got {self.min_updates!r}"
            )


@functools.lru_cache(maxsize=4096)
def _band(dof: int, confidence: float) -> tuple[float, float]:
    tail = 0.5 * (1.0 - confidence)
    return float(chi2.ppf(tail, dof)), float(chi2.ppf(1.0 - tail, dof))


@dataclass(frozen=True)
class WindowTest:
    """One test of the window: the sum of the normalised errors, its degrees of freedom, the
    band's bounds and the number of updates summed."""

    stamp_ns: int
    total: float
    dof: int
    lower: float
    upper: float
    count: int

    @property
    def above(self) -> bool:
        return self.total > self.upper

    @property
    def below(self) -> bool:
        return self.total < self.lower

    @property
    def ratio(self) -> float:
        """The window's mean normalised error per degree of freedom (1 when consistent)."""
        return self.total / self.dof


@dataclass
class Episode:
    """An inconsistency episode: when it opened and closed (``end_ns`` ``None``: still open
    at the end of the run), the window test that opened it, the largest mean normalised error
    per degree of freedom seen during it, and the count of each action taken."""

    start_ns: int
    trigger: WindowTest
    end_ns: int | None = None
    peak_ratio: float = 0.0
    actions: dict[str, int] = field(default_factory=dict)

    def as_dict(self, origin_ns: int) -> dict[str, object]:
        """The episode for ``metrics.json``, times in seconds from ``origin_ns``."""
        t = self.trigger
        return {
            "start_s": (self.start_ns - origin_ns) / 1e9,
            "end_s": None if self.end_ns is None else (self.end_ns - origin_ns) / 1e9,
            "trigger_sum": t.total,
            "trigger_dof": t.dof,
            "trigger_upper": t.upper,
            "trigger_ratio": t.ratio,
            "peak_ratio": self.peak_ratio,
            "actions": dict(self.actions),
        }


@dataclass(frozen=True)
class ConsistencyRecord:
    """What a monitor saw over a run: ``statistic`` names the normalised error (``"nis"``,
    ``"whitened_residual"``), ``tests`` the windows tested, ``above`` / ``below`` how many were
    outside the band, ``max_ratio`` the largest window mean per degree of freedom."""

    statistic: str
    window_s: float
    confidence: float
    samples: int
    tests: int
    above: int
    below: int
    max_ratio: float | None
    episodes: tuple[Episode, ...]

    def summary(self) -> dict[str, object]:
        """The record without its episodes, for ``metrics.json``."""
        return {
            "statistic": self.statistic,
            "window_s": self.window_s,
            "confidence": self.confidence,
            "samples": self.samples,
            "tests": self.tests,
            "above": self.above,
            "below": self.below,
            "max_ratio": self.max_ratio,
            "episodes": len(self.episodes),
        }


@runtime_checkable
class ConsistencyReport(Protocol):
    """A back end that monitors its own consistency and hands its record to the report."""

    def consistency(self) -> ConsistencyRecord: ...


class ConsistencyMonitor:
    """The sliding window, its tests and the episodes (module docstring).

    Call :meth:`add` once per batch with the ``(normalised error, dof)`` of its accepted
    updates; it returns the window test (``None`` while the window holds fewer than
    ``min_updates``).  :attr:`episode` is the open episode, if any.  After an action that
    changes the estimator (e.g. an inflated covariance), :meth:`restart` empties the window,
    so that the next test judges only errors made after the action.
    """

    def __init__(self, config: ConsistencyConfig, statistic: str = "nis") -> None:
        self.config = config
        self.statistic = statistic
        self._window: deque[tuple[int, float, int]] = deque()
        self._total = 0.0
        self._dof = 0
        self._episodes: list[Episode] = []
        self.episode: Episode | None = None
        self._samples = self._tests = self._above = self._below = 0
        self._max_ratio: float | None = None

    def add(self, stamp_ns: int, errors: Iterable[tuple[float, int]]) -> WindowTest | None:
        """Add one batch's normalised errors at ``stamp_ns``, drop those older than the
        window, test; open or close the episode on the test."""
        for value, dof in errors:
            self._window.append((stamp_ns, float(value), int(dof)))
            self._total += float(value)
            self._dof += int(dof)
            self._samples += 1
        oldest = stamp_ns - int(self.config.window_s * 1e9)
        while self._window and self._window[0][0] <= oldest:
            _, value, dof = self._window.popleft()
            self._total -= value
            self._dof -= dof
        if len(self._window) < self.config.min_updates or self._dof <= 0:
            return None
        # the running sum drifts by rounding: recompute it when the window is small enough
        total = self._total if len(self._window) > 64 else sum(v for _, v, _ in self._window)
        lower, upper = _band(self._dof, self.config.confidence)
        test = WindowTest(stamp_ns, max(total, 0.0), self._dof, lower, upper, len(self._window))
        self._record(test)
        return test

    def restart(self) -> None:
        """Empty the window (the errors in it were judged and acted on)."""
        self._window.clear()
        self._total = 0.0
        self._dof = 0

    def note(self, action: str, count: int = 1) -> None:
        """Count ``action`` on the open episode (nothing outside an episode)."""
        if self.episode is not None and count:
            self.episode.actions[action] = self.episode.actions.get(action, 0) + count

    def record(self) -> ConsistencyRecord:
        return ConsistencyRecord(
            statistic=self.statistic,
            window_s=self.config.window_s,
            confidence=self.config.confidence,
            samples=self._samples,
            tests=self._tests,
            above=self._above,
            below=self._below,
            max_ratio=self._max_ratio,
            episodes=tuple(self._episodes),
        )

    @property
    def episodes(self) -> tuple[Episode, ...]:
        return tuple(self._episodes)

    def _record(self, test: WindowTest) -> None:
        self._tests += 1
        self._above += test.above
        self._below += test.below
        ratio = test.ratio
        self._max_ratio = ratio if self._max_ratio is None else max(self._max_ratio, ratio)
        if self.episode is None:
            if test.above:
                self.episode = Episode(test.stamp_ns, test, peak_ratio=ratio)
                self._episodes.append(self.episode)
            return
        self.episode.peak_ratio = max(self.episode.peak_ratio, ratio)
        if not test.above:
            self.episode.end_ns = test.stamp_ns
            self.episode = None


def episodes_dicts(record: ConsistencyRecord, origin_ns: int) -> list[Mapping[str, object]]:
    """Every episode of ``record`` for ``metrics.json`` (times from ``origin_ns``)."""
    return [e.as_dict(origin_ns) for e in record.episodes]

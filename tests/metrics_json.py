"""Test helper: a run's ``metrics.json`` less what measures wall-clock time."""

from __future__ import annotations

#: keys that hold wall-clock figures (the ``timing`` section and per-estimator runtimes)
TIMING_KEYS = frozenset({"timing", "runtime_s", "query_s"})


def without_runtimes(value: object) -> object:
    """``value`` (parsed ``metrics.json``) with every wall-clock figure left out."""
    if isinstance(value, dict):
        return {k: without_runtimes(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [without_runtimes(v) for v in value]
    return value

"""What every data source provides (the adapter protocol).

A source, a simulated world, a ROS bag, a dataset, turns its input into a :class:`Recording` and
recommends the parameters that suit it as an ordinary overlay of the run configuration (a mapping
in the configuration file's own layout).  The overlay lies beneath a run's own options and is
saved, resolved, with every run; nothing about a source is decided anywhere else.
"""

from __future__ import annotations

from typing import Any, Protocol

from twinslam.frontend.types import Recording


class SourceAdapter(Protocol):
    """``load()`` the recording; ``recommended()`` the configuration overlay (may be empty);
    ``run_name`` a short name for its result folder, ``description`` one for the report;
    ``compass_reference_rad`` the map-frame direction of the walls where the source knows it
    (else ``None``: the first wall seen sets it)."""

    @property
    def compass_reference_rad(self) -> float | None: ...

    @staticmethod
    def recommended() -> dict[str, Any]: ...

    def load(self) -> Recording: ...

    @property
    def run_name(self) -> str: ...

    @property
    def description(self) -> str:
        """What the report says the source is."""
        ...

"""The progress bar of a long pass: a rich bar on a terminal, quiet in CI.

:func:`want_progress` decides whether to show one (an explicit ``--progress`` /
``--no-progress`` wins; otherwise only on a terminal outside CI); :class:`ProgressBar` is the bar,
or nothing when it is off, so that the pass has no ``if`` for it.  rich is imported only when a
bar is shown.
"""

from __future__ import annotations

import os
import sys
from typing import Any


def want_progress(progress: bool | None) -> bool:
    """``progress`` where given; otherwise a bar when stderr is a terminal and not in CI."""
    if progress is not None:
        return progress
    return sys.stderr.isatty() and not os.environ.get("CI")


class ProgressBar:
    """A rich progress bar on a terminal; nothing otherwise."""

    def __init__(self, enabled: bool, total: int, label: str) -> None:
        self._bar: Any = None
        self._task: Any = None
        if enabled:
            from rich.progress import Progress

            self._bar = Progress(transient=True)
            self._bar.start()
            self._task = self._bar.add_task(label, total=total)

    def advance(self, n: int) -> None:
        if self._bar is not None:
            self._bar.update(self._task, advance=n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()

"""Hooks of the fuzzing suite: its tally is printed at the end of the session."""

from __future__ import annotations

import pytest

from tests.fuzz import tally


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if tally.TALLY:
        terminalreporter.section("fuzzing: generated bad inputs and their outcomes")
        terminalreporter.write_line(tally.summary())
        tally.save()

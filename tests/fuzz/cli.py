"""Running the CLI on one generated case and judging what came out."""

from __future__ import annotations

import io
import traceback
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass

from tests.fuzz import tally
from twinslam.compare.cli import main


@dataclass(frozen=True)
class Outcome:
    code: int
    out: str
    err: str

    @property
    def error_lines(self) -> list[str]:
        return [line for line in self.err.splitlines() if line.startswith("twinslam: error:")]


def run_cli(argv: list[str]) -> Outcome:
    """``twinslam ARGV`` in this process; an exception escaping ``main`` is a traceback."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage errors
            code = int(exc.code or 0)
        except Exception:
            code = -1
            err.write("Traceback (most recent call last):\n" + traceback.format_exc())
    return Outcome(code, out.getvalue(), err.getvalue())


def judge(
    kind: str,
    outcome: Outcome,
    *,
    must_refuse: bool,
    names: tuple[str, ...],
    warning: str | None = None,
) -> None:
    """Record and assert: a refusal is exit 2 with one error line naming one of ``names``; an
    acceptance (allowed only where ``must_refuse`` is false) exits 0 without a traceback; with
    ``warning``, exit 0 with that documented warning in the output counts as a refusal that
    still reports (``bag-info`` listing a damaged bag)."""
    if "Traceback" in outcome.err or outcome.code not in (0, 2):
        tally.record(kind, "traceback")
        raise AssertionError(f"traceback or exit {outcome.code}:\n{outcome.err}")
    if outcome.code == 0 and warning is not None and warning in outcome.out + outcome.err:
        tally.record(kind, "warning")
        return
    if outcome.code == 0:
        if must_refuse:
            tally.record(kind, "silent wrong result")
            raise AssertionError(f"accepted input that must be refused:\n{outcome.out}")
        warned = any(line.startswith("twinslam: warning") for line in outcome.err.splitlines())
        tally.record(kind, "warning" if warned else "accepted")
        return
    lines = outcome.error_lines
    if len(lines) != 1 or not any(name in lines[0] for name in names):
        tally.record(kind, "unclear error")
        raise AssertionError(f"not one error line naming {names}:\n{outcome.err}")
    tally.record(kind, "clear error")

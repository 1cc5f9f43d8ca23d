"""The fuzzing suite's count: every generated case is classified, and the session prints the
totals (cases tried, clear errors, warnings, accepted, unclear errors, tracebacks, silent wrong
results)."""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

OUTCOMES = (
    "clear error", "warning", "accepted", "unclear error", "traceback", "silent wrong result"
)

#: the outcomes of this session, by class of input and outcome
TALLY: Counter[tuple[str, str]] = Counter()


def record(kind: str, outcome: str) -> None:
    assert outcome in OUTCOMES, outcome
    TALLY[(kind, outcome)] += 1


def summary() -> str:
    kinds = sorted({k for k, _ in TALLY})
    lines = [f"{'input class':<14}" + "".join(f"{o:>21}" for o in OUTCOMES) + f"{'cases':>8}"]
    for kind in kinds:
        row = [TALLY[(kind, o)] for o in OUTCOMES]
        lines.append(f"{kind:<14}" + "".join(f"{n:>21}" for n in row) + f"{sum(row):>8}")
    total = [sum(TALLY[(k, o)] for k in kinds) for o in OUTCOMES]
    lines.append(f"{'all':<14}" + "".join(f"{n:>21}" for n in total) + f"{sum(total):>8}")
    return "\n".join(lines)


def save() -> None:
    """Write the tally where ``FUZZ_TALLY`` names (for a bench or CI log), if it is set."""
    target = os.environ.get("FUZZ_TALLY")
    if target:
        rows = [{"class": k, "outcome": o, "cases": n} for (k, o), n in sorted(TALLY.items())]
        Path(target).write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")

"""What the fuzzing suite puts where a value belongs, and the fields of a configuration tree."""

from __future__ import annotations

import math
from typing import Any

from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st

#: values a hostile user types into a field: signs, zero, non-finite, huge, wrong types
HOSTILE = st.one_of(
    st.sampled_from([-1, 0, -1e-9, math.nan, math.inf, -math.inf, 1e308, True, None]),
    st.sampled_from(["text", "", "1e-2x", [], [1], {}, {"x": 1}, [None, None]]),
    st.integers(min_value=-(10**9), max_value=10**9),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
)


def leaves(tree: Any, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every key path of a nested mapping, sections included."""
    if isinstance(tree, dict):
        out = [prefix] if prefix else []
        for key, value in tree.items():
            out += leaves(value, (*prefix, str(key)))
        return out
    return [prefix]


def cases(n: int) -> settings:
    """Hypothesis settings for ``n`` generated cases of a CLI-level test (no deadline: a case
    runs the program; ``tmp_path`` is shared by a test's cases, each of which rewrites it; no
    shrinking: a failing case is reported as generated, since shrinking reruns the program)."""
    return settings(
        max_examples=n,
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture],
        phases=[Phase.explicit, Phase.reuse, Phase.generate],
    )

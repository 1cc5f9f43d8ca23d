"""Errors of the graph back end.

:class:`GraphInputError` is raised *before* anything reaches GTSAM (non-finite values, a zero
range, a covariance that is not positive definite, a factor on a key that does not exist);
:class:`GraphSolveError` translates a ``RuntimeError`` raised by GTSAM itself (an indeterminant
linear system, e.g. an under-constrained landmark).  In both cases the graph is left exactly as
it was before the call; :func:`describe_gtsam_error` names the landmark or keyframe a GTSAM
message is about.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

from twinslam.frontend.errors import BrokenError, TwinslamError


class GraphError(TwinslamError):
    """Base of every error of the graph back end."""


class GraphInputError(GraphError):
    """Data handed to the graph is invalid; nothing was added."""


class GraphSolveError(GraphError):
    """GTSAM could not solve the graph with the new factors; they were dropped."""


class GraphBrokenError(GraphSolveError, BrokenError):
    """GTSAM could not solve the graph, nor rebuild it from the factors kept before: the
    graph cannot go on."""


_SYMBOL = re.compile(r"Symbol: ([a-zA-Z])(\d+)")


def describe_gtsam_error(exc: RuntimeError, landmark_ids: Mapping[int, int]) -> str:
    """GTSAM's message, naming our landmark id (``landmark_ids[j]`` of ``L(j)``) or keyframe
    instead of a raw symbol."""
    text = " ".join(str(exc).split())
    m = _SYMBOL.search(text)
    if m:
        chr_, idx = m.group(1), int(m.group(2))
        if chr_ == "l":
            lid = landmark_ids.get(idx, f"(index {idx})")
            return f"indeterminant system near landmark id {lid}: under-constrained"
        if chr_ == "x":
            return f"indeterminant system near keyframe {idx}: under-constrained pose"
    return text[:300]

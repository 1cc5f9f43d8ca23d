"""Two mapped landmarks that are one: the joint test of a duplicate, shared by both back ends.

A landmark is mapped twice when its re-sighting after a long drift lies beyond the new-landmark
gate of its own estimate: the observation creates a second landmark, correlated with the
drifted pose.  Once later sightings of other mapped landmarks pull the pose (and with it the
copy) back, the two estimates come together, and a joint test can say that they are one point
(the joint compatibility of Neira & Tardos, "Data association in stochastic mapping using the
joint compatibility test", IEEE T-RA 17(6), 2001, applied to a pair of map points instead of
an observation and a landmark).

**The test.**  For landmarks ``a`` and ``b`` with estimates ``m_a``, ``m_b`` and joint
covariance blocks ``P_aa``, ``P_bb``, ``P_ab``, the hypothesis "one point" says
``d = m_a - m_b`` is zero-mean with covariance ``S = P_aa + P_bb - P_ab - P_ab^T``, so
``d2 = d^T S^-1 d`` is chi-square with 2 degrees of freedom; the pair is a duplicate when
``d2 < gate_d2``, both are of one kind and **no frame ever observed both at once** (a sensor
that sees two points in one scan has seen two landmarks; :class:`CoObservations`).  The cross
term matters: two landmarks mapped from one uncertain pose are strongly correlated, and their
*relative* position is known far better than either absolute one, so two distinct neighbours
are not mistaken for one however uncertain the map is.

**A cheap pre-filter.**  The cross covariances cost a joint marginal in the graph, so pairs are
first screened with the marginals alone: ``[I, -I] P [I; -I] <= 2 (P_aa + P_bb)`` (the
difference ``2 diag(P_aa, P_bb) - P`` is ``[I, I] P [I; I] >= 0`` in that direction), hence
``d2 >= d^T (P_aa + P_bb)^-1 d / 2``, and a pair with ``d^T (P_aa + P_bb)^-1 d >= 2 gate_d2``
cannot pass (:func:`duplicate_pairs`).

**Unique partners.**  A pair is merged only when neither of its landmarks has another passing
partner that is not compatible with both (three copies of one landmark are one cluster; a copy
compatible with two distinct neighbours is ambiguous and stays until the data tell them apart).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from twinslam.frontend.types import FloatArray, IntArray


@dataclass(frozen=True, slots=True)
class Merge:
    """One merge a back end made: at ``stamp_ns`` the landmark ``removed_id`` was found to be
    ``kept_id`` (joint ``d2`` of their difference) and removed from the map."""

    stamp_ns: int
    kept_id: int
    removed_id: int
    d2: float


def merge_diagnostics(merges: Sequence[Merge]) -> dict[str, float]:
    """The merges as a back end's diagnostics (``metrics.json``, ``estimators.X.diagnostics``):
    ``merges`` (the count) and per merge ``k`` (from 1) ``merge_k_stamp_ns``,
    ``merge_k_kept_id``, ``merge_k_removed_id`` and ``merge_k_d2``."""
    out: dict[str, float] = {"merges": float(len(merges))}
    for k, m in enumerate(merges, start=1):
        out[f"merge_{k}_stamp_ns"] = float(m.stamp_ns)
        out[f"merge_{k}_kept_id"] = float(m.kept_id)
        out[f"merge_{k}_removed_id"] = float(m.removed_id)
        out[f"merge_{k}_d2"] = m.d2
    return out


class CoObservations:
    """Which landmarks some frame observed together (by id): two landmarks seen in one frame
    are two, whatever their estimates say."""

    def __init__(self) -> None:
        self._with: dict[int, set[int]] = {}

    def add(self, landmark_ids: Iterable[int]) -> None:
        """One frame's landmarks (those it matched or created)."""
        ids = {int(i) for i in landmark_ids}
        for i in ids:
            self._with.setdefault(i, set()).update(ids - {i})

    def together(self, a: int, b: int) -> bool:
        """Whether some frame observed landmarks ``a`` and ``b`` at once."""
        return b in self._with.get(a, ())

    def merge(self, kept: int, removed: int) -> None:
        """``removed`` is ``kept`` from now on: it inherits what ``removed`` was seen with."""
        others = self._with.pop(removed, set())
        for o in others:
            peers = self._with.get(o)
            if peers is not None:
                peers.discard(removed)
                if o != kept:
                    peers.add(kept)
        self._with.setdefault(kept, set()).update(others - {kept})


def may_pair(ids: Sequence[int], co: CoObservations, kinds: Sequence[int] | None = None) -> bool:
    """Whether two of the landmarks ``ids`` (kinds ``kinds``) could be one: of one kind and
    never observed together.  A back end asks this before it recovers any covariance for
    :func:`duplicate_pairs`: in most frames every landmark near the robot was seen with every
    other, and no covariance is needed."""
    n = len(ids)
    for a in range(n):
        for b in range(a + 1, n):
            if kinds is not None and kinds[a] != kinds[b]:
                continue
            if not co.together(int(ids[a]), int(ids[b])):
                return True
    return False


def pair_d2(diff: FloatArray, s: FloatArray) -> float:
    """``d^T S^-1 d`` for one 2-vector and a 2x2 ``S`` (``inf`` when ``S`` is not positive
    definite: the two are then the same variable, or the covariance is broken)."""
    a, b, c = float(s[0, 0]), 0.5 * float(s[0, 1] + s[1, 0]), float(s[1, 1])
    det = a * c - b * b
    if a <= 0.0 or det <= 0.0:
        return math.inf
    x, y = float(diff[0]), float(diff[1])
    return (c * x * x - 2.0 * b * x * y + a * y * y) / det


def duplicate_pairs(
    ids: IntArray,
    positions: FloatArray,
    covs: FloatArray,
    cross: Callable[[Sequence[tuple[int, int]]], Sequence[FloatArray]],
    *,
    gate_d2: float,
    co: CoObservations,
    kinds: IntArray | None = None,
) -> list[tuple[int, int, float]]:
    """The pairs to merge, ``(kept, removed, d2)`` as indices into ``ids`` (``kept < removed``:
    the earlier landmark stays), no index in two pairs, least ``d2`` first.

    ``positions (m, 2)`` and ``covs (m, 2, 2)`` are the landmarks' estimates and marginal
    covariances in map order; ``cross(pairs)`` returns ``P_ab`` (2x2) of each ``(a, b)`` asked
    for (only for the pairs the pre-filter keeps).  The test is the module docstring's."""
    m = len(ids)
    if m < 2:
        return []
    diff = positions[:, None, :] - positions[None, :, :]
    s_ind = covs[:, None, :, :] + covs[None, :, :, :]
    a, b, c = s_ind[..., 0, 0], s_ind[..., 0, 1], s_ind[..., 1, 1]
    det = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        d2_ind = (c * diff[..., 0] ** 2 - 2 * b * diff[..., 0] * diff[..., 1]
                  + a * diff[..., 1] ** 2) / det
    d2_ind = np.where(det > 0.0, d2_ind, np.inf)
    upper = np.triu(np.ones((m, m), dtype=bool), 1)
    screened = upper & (d2_ind < 2.0 * gate_d2)
    if kinds is not None:
        screened &= kinds[:, None] == kinds[None, :]
    pairs = [
        (int(i), int(j))
        for i, j in zip(*np.nonzero(screened), strict=True)
        if not co.together(int(ids[i]), int(ids[j]))
    ]
    if not pairs:
        return []
    passing: dict[tuple[int, int], float] = {}
    for (i, j), p_ij in zip(pairs, cross(pairs), strict=True):
        s = covs[i] + covs[j] - p_ij - p_ij.T
        d2 = pair_d2(positions[i] - positions[j], s)
        if d2 < gate_d2:
            passing[(i, j)] = d2
    partners: dict[int, set[int]] = {}
    for i, j in passing:
        partners.setdefault(i, set()).add(j)
        partners.setdefault(j, set()).add(i)
    out: list[tuple[int, int, float]] = []
    used: set[int] = set()
    for (i, j), d2 in sorted(passing.items(), key=lambda kv: kv[1]):
        if i in used or j in used:
            continue
        rivals = (partners[i] | partners[j]) - {i, j}
        if any(not (k in partners[i] and k in partners[j]) for k in rivals):
            continue
        out.append((i, j, d2))
        used.update((i, j))
    return out

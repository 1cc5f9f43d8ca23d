"""What an association policy sees: a back end's map at the current pose, and the innovations.

A back end describes its map as a :class:`LandmarkBelief`: predicted measurements and the
``H_j P H_j^T`` part of each innovation covariance.  A policy adds each observation's own
measurement covariance ``R_i`` to form ``S_ij = H_j P H_j^T + R_i`` (:func:`innovations`) and
returns, per observation, an :class:`~twinslam.frontend.types.Association`: matched to a
landmark, new, or rejected, with the distance it used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from twinslam.frontend.se2 import Pose2, wrap_angles
from twinslam.frontend.types import Association, FloatArray, IntArray, Observations


@dataclass(frozen=True)
class LandmarkBelief:
    """A back end's map as an association policy needs it, at the current pose estimate.

    - ``pose``: map-frame robot pose estimate.
    - ``landmark_ids``: ``(m,)`` ids of the mapped landmarks.
    - ``positions``: ``(m, 2)`` their map-frame estimates.
    - ``predicted``: ``(m, 2)`` predicted ``(range, bearing)`` from ``pose`` (bearing wrapped).
    - ``hph``: ``(m, 2, 2)`` ``H_j P H_j^T`` per landmark, without measurement noise.
    - ``joint_hph``: given landmark *indices* (into the arrays above) ``j_1..j_k``, the stacked
      ``(2k, 2k)`` ``H P H^T`` with the cross terms, for joint compatibility; ``None`` when the
      back end cannot form it (then ``jcbb`` refuses with a clear error).
    - ``kinds``: ``(m,)`` :class:`~twinslam.frontend.landmarks.LandmarkKind` codes (``None``: all
      cylinders); an observation is never paired with a landmark of another kind.
    """

    pose: Pose2
    landmark_ids: IntArray
    positions: FloatArray
    predicted: FloatArray
    hph: FloatArray
    joint_hph: Callable[[Sequence[int]], FloatArray] | None = None
    kinds: IntArray | None = None

    def __len__(self) -> int:
        return len(self.landmark_ids)


class LandmarkKinds:
    """A back end's record of the kind of each landmark it mapped, by landmark id: set from
    the observation that created the landmark, handed to its beliefs and estimates."""

    def __init__(self) -> None:
        self._kind: dict[int, int] = {}

    def add(self, landmark_id: int, observations: Observations, index: int) -> None:
        self._kind[int(landmark_id)] = int(observations.kind_array()[index])

    def of(self, landmark_ids: Sequence[int] | IntArray) -> IntArray | None:
        """The kinds of ``landmark_ids`` (``None`` while every landmark is a cylinder, so that
        a map of cylinders looks as it always did)."""
        if not any(self._kind.values()):
            return None
        return np.array([self._kind.get(int(i), 0) for i in landmark_ids], dtype=np.int64)

    def label(self, belief: LandmarkBelief) -> LandmarkBelief:
        """``belief`` with the kinds of its landmarks."""
        kinds = self.of(belief.landmark_ids)
        return belief if kinds is None else replace(belief, kinds=kinds)


class AssociationPolicy(Protocol):
    """``associate(observations, belief)`` gives one :class:`Association` per observation."""

    name: str

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        ...


@dataclass(frozen=True, slots=True)
class Innovations:
    """Every observation against every landmark: ``y (k, m, 2)`` with the bearing wrapped,
    ``S (k, m, 2, 2) = hph_j + R_i`` and ``d2 (k, m) = y^T S^-1 y``."""

    y: FloatArray
    s: FloatArray
    d2: FloatArray


#: the last call's arguments and result: a wrapped policy and its inner policy ask for the
#: same frame's innovations in turn (the references keep the objects, so identity is safe)
_last_innovations: tuple[Observations, LandmarkBelief, Innovations] | None = None


def innovations(observations: Observations, belief: LandmarkBelief) -> Innovations:
    """Innovations of all observation-landmark pairs (range-bearing, bearing wrapped with
    :func:`twinslam.frontend.se2.wrap_angles`); a singular ``S`` gives ``d2 = inf``, and so does
    a pair of different kinds (no gate of any policy passes it).

    The arrays are read-only: the next call for the same two objects returns them again."""
    global _last_innovations
    last = _last_innovations
    if last is not None and last[0] is observations and last[1] is belief:
        return last[2]
    out = _innovations(observations, belief)
    for arr in (out.y, out.s, out.d2):
        arr.flags.writeable = False
    _last_innovations = (observations, belief, out)
    return out


def _innovations(observations: Observations, belief: LandmarkBelief) -> Innovations:
    z = np.column_stack([observations.range_m, observations.bearing_rad])
    y = z[:, None, :] - belief.predicted[None, :, :]
    y[..., 1] = wrap_angles(y[..., 1])
    s = belief.hph[None, :, :, :] + observations.cov[:, None, :, :]
    a, b, d = s[..., 0, 0], 0.5 * (s[..., 0, 1] + s[..., 1, 0]), s[..., 1, 1]
    det = a * d - b * b
    ok = det > 0.0
    safe = np.where(ok, det, 1.0)
    d2 = (d * y[..., 0] ** 2 - 2.0 * b * y[..., 0] * y[..., 1] + a * y[..., 1] ** 2) / safe
    d2 = np.where(ok & (a > 0.0), d2, np.inf)
    same = same_kind(observations, belief)
    if same is not None:
        d2 = np.where(same, d2, np.inf)
    return Innovations(y, s, d2)


def same_kind(observations: Observations, belief: LandmarkBelief) -> NDArray[np.bool_] | None:
    """``(k, m)``: whether observation ``i`` and landmark ``j`` are of one kind (``None`` when
    neither carries kinds: all are cylinders)."""
    if observations.kinds is None and belief.kinds is None:
        return None
    lm_kind = np.zeros(len(belief), dtype=np.int64) if belief.kinds is None else belief.kinds
    out: NDArray[np.bool_] = observations.kind_array()[:, None] == lm_kind[None, :]
    return out

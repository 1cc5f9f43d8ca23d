"""What a point landmark is (:class:`LandmarkKind`) and the true map of landmarks.

Observations, mapped landmarks and true landmarks (:class:`TrueLandmarks`) carry their kinds as
``int64`` arrays of :class:`LandmarkKind` codes, ``None`` meaning all cylinders
(:func:`kind_codes`).
"""

from __future__ import annotations

import enum
from collections.abc import Collection
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the array aliases live in types, which imports this module
    from twinslam.frontend.types import FloatArray, IntArray


class LandmarkKind(enum.IntEnum):
    """What a point landmark is.  Observations, mapped landmarks and true landmarks carry it
    (as ``int64`` arrays of these codes); association never pairs landmarks of different
    kinds, and the judge scores each kind against the true landmarks of that kind.

    - ``CYLINDER``: the centre of a pole (lidar cylinder detector, or the simulator's fake
      landmark sensor, which measures the same centres);
    - ``CORNER``: where two walls meet;
    - ``DOOR_EDGE``: the end of a wall next to an opening (a door jamb);
    - ``SENSOR``: a landmark a dataset's own sensor reports (a camera's marker).
    """

    CYLINDER = 0
    CORNER = 1
    DOOR_EDGE = 2
    SENSOR = 3

    @property
    def label(self) -> str:
        return self.name.lower()


def kind_codes(kinds: IntArray | None, count: int) -> IntArray:
    """``kinds`` as an ``int64`` array of ``count`` codes; ``None`` means all cylinders."""
    if kinds is None:
        return np.zeros(count, dtype=np.int64)
    return np.asarray(kinds, dtype=np.int64)


@dataclass(frozen=True, slots=True)
class TrueLandmarks:
    """The true map, where a source knows it: ids, centres ``(m, 2)`` [m], radii [m] (0 for a
    corner or door edge) and :class:`LandmarkKind` codes (``None``: all cylinders)."""

    ids: IntArray
    positions: FloatArray
    radii_m: FloatArray
    kinds: IntArray | None = None

    def kind_array(self) -> IntArray:
        return kind_codes(self.kinds, len(self.ids))

    def of_kinds(self, kinds: Collection[int]) -> TrueLandmarks:
        """The true landmarks of the given kinds only."""
        keep = np.isin(self.kind_array(), np.asarray(list(kinds), dtype=np.int64))
        return TrueLandmarks(
            self.ids[keep], self.positions[keep], self.radii_m[keep], self.kind_array()[keep]
        )

    @staticmethod
    def join(*parts: TrueLandmarks | None) -> TrueLandmarks | None:
        """The union of several true maps (``None`` when every part is ``None``)."""
        given = [p for p in parts if p is not None]
        if not given:
            return None
        return TrueLandmarks(
            np.concatenate([p.ids for p in given]).astype(np.int64),
            np.vstack([np.asarray(p.positions).reshape(-1, 2) for p in given]),
            np.concatenate([p.radii_m for p in given]).astype(np.float64),
            np.concatenate([p.kind_array() for p in given]),
        )

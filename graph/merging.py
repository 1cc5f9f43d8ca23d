"""Merging a landmark the graph mapped twice: an equality factor between the two keys.

The duplicate test is the front end's (:mod:`twinslam.frontend.association.duplicates`): the
difference of two landmark estimates against its joint covariance, chi-square with 2 degrees
of freedom, for two landmarks of one kind that no frame observed together.  The marginals of
the landmarks and their cross terms come from one iSAM2 ``jointMarginalCovariance`` (Kaess &
Dellaert, "Covariance recovery from a square root information matrix for data association",
RAS 57(12), 2009) over the landmarks near the frame's observations: the candidates of its
association belief (within the pre-gate of an observation, :mod:`twinslam.graph.belief`) and
the landmarks it matched or created.  A copy is made where its original was not found, and the
two come together where the robot sees them again, so testing the landmarks in view finds the
pairs that a test of the whole map would, at a cost that does not grow with the map.

**The merge** of ``L(b)`` into ``L(a)`` is a ``BetweenFactorPoint2(L(a), L(b), 0)`` with a
standard deviation of ``MERGE_SIGMA_M`` (a tenth of a millimetre: an equality as far as any
landmark's own uncertainty goes, and still an ordinary Gaussian factor that iSAM2's QR
elimination takes without special handling).  ``L(b)`` stays a variable of the graph, tied to
``L(a)``; every factor that observed it now informs ``L(a)`` through the constraint, which is
what replacing the key would do, without removing factors from iSAM2.  ``L(b)`` leaves the map:
the belief, the estimate and the batch re-association see ``L(a)`` only
(:attr:`GraphMerger.active`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L

from twinslam.frontend.association.duplicates import (
    CoObservations,
    Merge,
    duplicate_pairs,
    may_pair,
)
from twinslam.frontend.types import FloatArray, IntArray

#: Standard deviation [m] of the equality factor between a landmark and its copy.
MERGE_SIGMA_M = 1e-4


class GraphMerger:
    """Finds the landmarks the graph mapped twice (``GraphConfig.merge_gate_d2``) and makes the
    equality factors that merge them.

    :meth:`observed` records the landmarks each frame matched or created; :meth:`pairs` runs
    the test over the active landmarks near a frame at iSAM2's current estimate and returns
    ``(kept, removed, d2)`` by landmark index ``j`` of ``L(j)``; :meth:`factor` is the merge's
    factor and :meth:`commit` records it once iSAM2 has taken it.
    """

    def __init__(self, gate_d2: float) -> None:
        self.gate_d2 = gate_d2
        self._co = CoObservations()
        #: removed landmark index -> the index it was merged into
        self.merged: dict[int, int] = {}
        self.merges: list[Merge] = []

    def active(self, count: int) -> list[int]:
        """The indices ``j < count`` of the landmarks still in the map."""
        return [j for j in range(count) if j not in self.merged]

    def observed(self, landmark_ids: Iterable[int]) -> None:
        self._co.add(landmark_ids)

    def pairs(
        self,
        isam: gtsam.ISAM2,
        landmark_ids: Sequence[int],
        kinds: IntArray | None,
        near: Iterable[int],
    ) -> list[tuple[int, int, float]]:
        """The duplicate pairs among the active landmarks of the indices ``near``, by landmark
        index (kept first)."""
        active = sorted(set(near) - set(self.merged))
        sub_kinds = None if kinds is None else kinds[active]
        ids = np.array([landmark_ids[j] for j in active], dtype=np.int64)
        if not may_pair(ids.tolist(), self._co, None if sub_kinds is None else sub_kinds.tolist()):
            return []
        positions = np.array([isam.calculateEstimatePoint2(L(j)) for j in active])
        joint = isam.jointMarginalCovariance([L(j) for j in active])
        covs = np.array([np.asarray(joint.at(L(j), L(j))) for j in active])

        def cross(pairs: Sequence[tuple[int, int]]) -> list[FloatArray]:
            return [np.asarray(joint.at(L(active[a]), L(active[b]))) for a, b in pairs]

        found = duplicate_pairs(
            ids, positions, covs, cross, gate_d2=self.gate_d2, co=self._co, kinds=sub_kinds
        )
        return [(active[a], active[b], d2) for a, b, d2 in found]

    @staticmethod
    def factor(kept: int, removed: int) -> gtsam.BetweenFactorPoint2:
        return gtsam.BetweenFactorPoint2(
            L(kept), L(removed), np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, MERGE_SIGMA_M)
        )

    def commit(
        self, stamp_ns: int, landmark_ids: Sequence[int], kept: int, removed: int, d2: float
    ) -> None:
        self.merged[removed] = kept
        self._co.merge(landmark_ids[kept], landmark_ids[removed])
        self.merges.append(Merge(stamp_ns, landmark_ids[kept], landmark_ids[removed], d2))

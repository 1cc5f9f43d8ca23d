"""Merging a landmark the EKF mapped twice: a constraint update, then the copy leaves the state.

The duplicate test is the front end's (:mod:`twinslam.frontend.association.duplicates`): the
difference of two landmark estimates against its joint covariance, chi-square with 2 degrees
of freedom, for two landmarks of one kind that no frame observed together.  The EKF holds the
joint covariance of its whole state, so every cross term is read off ``Sigma``.

**The merge** of ``b`` into ``a`` is a perfect measurement ``z = m_a - m_b = 0``
(``H = [0 ... I ... -I ...]`` over the two landmarks' entries, no noise): the constraint update
of a Kalman filter (Simon, "Kalman filtering with state constraints: a survey of linear and
nonlinear algorithms", IET Control Theory & Applications 4(8), 2010, section 2.3, the
perfect-measurement method), written as every update of :mod:`twinslam.ekf.slam` is:
``S = H Sigma H^T = Sigma_aa + Sigma_bb - Sigma_ab - Sigma_ba``, ``S = L L^T``,
``W = Sigma H^T L^-T``, ``mu <- mu - W L^-1 (m_a - m_b)``, ``Sigma <- Sigma - W W^T``.  The
constraint is linear, so the update is exact (no linearisation point).  After it ``m_a = m_b``
and the rows of ``a`` and ``b`` in ``Sigma`` are equal, so ``b`` carries nothing ``a`` does not:
it is taken out of the state (:meth:`~twinslam.ekf.covariance.StateGaussian.remove_landmark`,
the marginal of the rest), and the covariance that remains is positive definite.  Everything
correlated with the two moves with the constraint: the robot pose and the landmarks mapped
with the copy.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from twinslam.ekf.covariance import StateGaussian
from twinslam.frontend.association.duplicates import CoObservations, Merge, duplicate_pairs
from twinslam.frontend.types import FloatArray, IntArray


def constrain_equal(state: StateGaussian, a: int, b: int) -> float:
    """The perfect measurement ``m_a - m_b = 0`` of landmarks ``a`` and ``b`` (state order);
    returns the ``d2`` of the difference it removed (module docstring)."""
    ea, eb = state.offset(a), state.offset(b)
    x = state.mean
    cols = state.columns([ea, ea + 1, eb, eb + 1])
    pht = cols[:, :2] - cols[:, 2:]  # Sigma H^T, (n, 2)
    s = pht[[ea, ea + 1]] - pht[[eb, eb + 1]]  # H Sigma H^T
    s = 0.5 * (s + s.T)
    # the pseudo-measurement z = 0 of l_a - l_b: innovation 0 - (l_a - l_b)
    y = x[[eb, eb + 1]] - x[[ea, ea + 1]]
    return state.update_2d(
        pht, s, y, f"merge: the covariance of the difference of landmarks {a} and {b}"
    )


class DuplicateMerger:
    """Finds and merges the landmarks the filter mapped twice (``EkfConfig.merge_gate_d2``).

    :meth:`observed` records the landmarks each frame matched or created (two landmarks seen
    in one frame are never merged); :meth:`merge` runs the test over the whole map, applies
    :func:`constrain_equal` to every pair it passes and takes the later landmark of each pair
    out of the state, returning the state indices it removed (the filter drops their ids).
    """

    def __init__(self, state: StateGaussian, gate_d2: float) -> None:
        self._state = state
        self.gate_d2 = gate_d2
        self._co = CoObservations()
        self.merges: list[Merge] = []

    def observed(self, landmark_ids: Iterable[int]) -> None:
        self._co.add(landmark_ids)

    def merge(self, stamp_ns: int, ids: Sequence[int], kinds: IntArray | None) -> list[int]:
        """Merge every duplicate pair of the map ``ids`` (state order) at ``stamp_ns``; the
        removed state indices, largest first."""
        st = self._state
        m = st.landmarks
        if m < 2:
            return []
        positions = st.mean[st.robot_dim :].reshape(m, 2).copy()

        def cross(pairs: Sequence[tuple[int, int]]) -> list[FloatArray]:
            return [
                st.block([st.offset(i), st.offset(i) + 1, st.offset(j), st.offset(j) + 1])[:2, 2:]
                for i, j in pairs
            ]

        pairs = duplicate_pairs(
            np.asarray(ids, dtype=np.int64), positions, st.landmark_blocks(), cross,
            gate_d2=self.gate_d2, co=self._co, kinds=kinds,
        )
        for kept, removed, d2 in pairs:
            constrain_equal(st, kept, removed)
            self._co.merge(int(ids[kept]), int(ids[removed]))
            self.merges.append(Merge(stamp_ns, int(ids[kept]), int(ids[removed]), d2))
        gone = sorted((removed for _, removed, _ in pairs), reverse=True)
        for j in gone:
            st.remove_landmark(j)
        return gone

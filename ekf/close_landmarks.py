"""The sequential update of matched observations, iterating those whose linearisation is poor.

The EKF linearises ``h(x) = (range, bearing)`` of landmark ``m`` seen from pose ``p`` at the
prior mean.  The error of that linearisation grows with the spread of the relative position
``d = m - p`` against the range: seen from 0.4 m with 0.2 m of position uncertainty (a close
pass after a stretch without landmarks), the bearing's curvature over the prior is comparable to
the innovation covariance, and one linear update can move the robot the wrong way and shrink its
covariance as if the step were exact.

The rule (:class:`CloseLandmarkRule`): the second-order term of the measurement's expansion
over the prior (the second-order EKF, Bar-Shalom, Li & Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, 2001, section 10.3.3; Gelb, *Applied Optimal
Estimation*, 1974, section 6.1) adds to the innovation covariance::

    C2[a, b] = 1/2 tr(Hd_a Sigma_d Hd_b Sigma_d),   a, b in {range, bearing}

with ``Hd_a`` the Hessian of component ``a`` with respect to ``d`` (the heading enters the
bearing linearly and has none) and ``Sigma_d = P_mm + P_pp - P_mp - P_pm``.  In closed form,
with ``q = |d|^2``, ``r = sqrt(q)``::

    Hd_range   = [[dy^2, -dx dy], [-dx dy, dx^2]] / r^3
    Hd_bearing = [[2 dx dy, dy^2 - dx^2], [dy^2 - dx^2, -2 dx dy]] / q^2

An observation whose ``C2`` is a large part of its innovation covariance ``S = H P H^T + R``,
``lambda_max(S^-1 C2) > ratio``, is poorly linearised; it is corrected by the iterated EKF
update (:class:`~twinslam.ekf.iterated.IteratedUpdate`, Gauss-Newton on the posterior mode,
relinearised at each iterate) instead of one linear step.  Every other observation takes the
ordinary update of the core.  The iterated update evaluates its Jacobians at the current
iterate whatever ``EkfConfig.jacobians`` says: the few observations it takes are exactly those
where the current estimate is the better linearisation point.  The test itself is taken on the
pose and landmark entries alone: with the range scale carried (:mod:`twinslam.ekf.range_scale`)
its share of ``S`` is left out, which can only make ``S`` smaller and the rule iterate more.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from twinslam.ekf import models
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.iterated import IteratedUpdate
from twinslam.ekf.range_scale import RangeModel
from twinslam.frontend.types import (
    Association,
    Decision,
    FloatArray,
    ObservationOutcome,
    Observations,
)

#: ``correct(j, obs, i) -> (y, S, d2)``: the core's update of observation ``i`` of landmark ``j``
Correct = Callable[[int, Observations, int], tuple[FloatArray, FloatArray, float]]


def second_order_ratio(state: StateGaussian, j: int, cov_r: FloatArray) -> float:
    """``lambda_max(S^-1 C2)`` of an observation of the landmark at state index ``j`` with
    measurement covariance ``cov_r`` at the current state (module docstring)."""
    x = state.mean
    a = state.offset(j)
    cols = [0, 1, 2, a, a + 1]
    block = state.block(cols)
    dx, dy = float(x[a] - x[0]), float(x[a + 1] - x[1])
    q = max(dx * dx + dy * dy, models.MIN_SQUARED_RANGE_M2)
    r = math.sqrt(q)
    sigma_d = block[3:, 3:] + block[:2, :2] - block[3:, :2] - block[:2, 3:]
    hessians = (
        np.array([[dy * dy, -dx * dy], [-dx * dy, dx * dx]]) / (r * q),
        np.array([[2 * dx * dy, dy * dy - dx * dx], [dy * dy - dx * dx, -2 * dx * dy]]) / (q * q),
    )
    hs = [h @ sigma_d for h in hessians]
    c2 = np.array([[0.5 * float(np.trace(hs[u] @ hs[v])) for v in range(2)] for u in range(2)])
    _, h_r, h_m = models.observe_many(x[:3], x[a : a + 2].reshape(1, 2))
    h = np.hstack([h_r[0], h_m[0]])
    s = h @ block @ h.T + cov_r
    return float(np.max(np.linalg.eigvals(np.linalg.solve(s, c2)).real))


class CloseLandmarkRule:
    """The matched observations of a batch, one at a time in order: by the core's ``correct``,
    or, when :func:`second_order_ratio` exceeds ``ratio``, by the iterated update with
    ``iterations`` linearisations (``EkfConfig.close_ratio``, ``EkfConfig.close_iterations``)."""

    def __init__(
        self,
        state: StateGaussian,
        correct: Correct,
        *,
        ratio: float,
        iterations: int,
        tolerance: float,
        range_model: RangeModel | None = None,
    ) -> None:
        self._state = state
        self._correct = correct
        self.ratio = ratio
        self._iterated = IteratedUpdate(
            state, iterations=iterations, tolerance=tolerance, range_model=range_model
        )
        self.iterated_count = 0

    def __call__(
        self, obs: Observations, matched: Sequence[Association], landmarks: Sequence[int]
    ) -> list[ObservationOutcome]:
        out: list[ObservationOutcome] = []
        for a, j in zip(matched, landmarks, strict=True):
            if self.ratio < math.inf and (
                second_order_ratio(self._state, j, obs.cov[a.index]) > self.ratio
            ):
                self.iterated_count += 1
                out += self._iterated(obs, [a], [j])
                continue
            y, s, d2 = self._correct(j, obs, a.index)
            out.append(ObservationOutcome(a.index, Decision.MATCHED, a.landmark_id, y, s, d2))
        return out

    def diagnostics(self) -> Mapping[str, float]:
        """``{"close_iterated": n}``: observations the iterated update took so far (nothing
        when the rule is off)."""
        if self.ratio == math.inf:
            return {}
        return {"close_iterated": float(self.iterated_count)}

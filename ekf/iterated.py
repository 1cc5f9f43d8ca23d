"""The iterated EKF update of a batch of matched observations (``EkfConfig.iterations > 1``).

The ordinary EKF linearises the measurement model once, at the prior mean.  When an update
corrects a large error (a loop closed after a long stretch without landmarks) that point is far
from the posterior and one linearisation puts the mean in the wrong place and shrinks the
covariance too much.  The iterated EKF (Bell & Cathey, IEEE TAC 38(2), 1993; Bar-Shalom, Li &
Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001, section 10.3.2)
relinearises at each new estimate: it is Gauss-Newton on the posterior mode.

With ``x0, P`` the prior and ``h`` the stacked range-bearing model of the ``k`` matched
observations (``z``, block-diagonal ``R``), iterate from ``x_0 = x0``::

    H_i = dh/dx (x_i),  S_i = H_i P H_i^T + R,  K_i = P H_i^T S_i^-1
    x_{i+1} = x0 + K_i (z - h(x_i) - H_i (x0 - x_i))        (bearings wrapped)

until a step moves no entry more than ``tolerance`` or ``iterations`` linearisations are spent;
each step minimises ``|x - x0|_P^2 + |z - h(x)|_R^2`` to first order about ``x_i``.  Then
``P <- P - K S K^T`` with the last ``H``, the rank-``2k`` downdate ``P -= W W^T``,
``W = P H^T L^-T``, ``S = L L^T``.  ``H`` touches the robot and the ``k`` landmarks' columns
only, so a step costs O(n k) and the downdate O(n^2 k).  With one iteration this is the joint
(not sequential) EKF update; the Jacobians are always at the current iterate (the textbook
linearisation, :class:`twinslam.ekf.linearisation.CurrentEstimate`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from twinslam.ekf import models
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.errors import EkfError
from twinslam.ekf.range_scale import RangeModel, UnitRange
from twinslam.frontend.se2 import wrap_angle, wrap_angles
from twinslam.frontend.types import (
    Association,
    Decision,
    FloatArray,
    ObservationOutcome,
    Observations,
)


class IteratedUpdate:
    """The iterated EKF update of all matched observations of a batch at once."""

    def __init__(
        self,
        state: StateGaussian,
        *,
        iterations: int,
        tolerance: float,
        range_model: RangeModel | None = None,
    ) -> None:
        self._state = state
        self.iterations = iterations
        self.tolerance = tolerance
        self._range = range_model or UnitRange()

    def __call__(
        self, obs: Observations, matched: Sequence[Association], landmarks: Sequence[int]
    ) -> list[ObservationOutcome]:
        """Correct with ``matched`` (observation ``matched[t].index`` of the landmark at state
        index ``landmarks[t]``).  The reported innovation, ``S`` and ``d2`` of each observation
        are those at the prior (its 2x2 block: the NIS of the first linearisation, as in the
        sequential update)."""
        if not matched:
            return []
        state = self._state
        n = state.dim
        x = state.mean
        k = len(matched)
        cols = [0, 1, 2]
        for j in landmarks:
            cols += [state.offset(j), state.offset(j) + 1]
        cols += self._range.columns  # the range scale's entry, after the landmarks
        pc = state.columns(cols)  # (n, c)
        p_cc = pc[cols]
        rows = [a.index for a in matched]
        z = np.column_stack([obs.range_m[rows], obs.bearing_rad[rows]])
        r_blk = np.zeros((2 * k, 2 * k))
        for t, a in enumerate(matched):
            r_blk[2 * t : 2 * t + 2, 2 * t : 2 * t + 2] = obs.cov[a.index]
        x0 = x.copy()
        xc0 = x0[cols]
        xc = xc0.copy()
        first: tuple[FloatArray, FloatArray] | None = None
        w = np.zeros((n, 2 * k))
        full = x0
        for _ in range(self.iterations):
            lm = np.column_stack([xc[3 : 3 + 2 * k : 2], xc[4 : 3 + 2 * k : 2]])
            zh, h_r, h_m = models.observe_many(xc[:3], lm)
            zh, h_r, h_m, h_e = self._range.many(full, zh, h_r, h_m)
            h = np.zeros((2 * k, len(cols)))
            for t in range(k):
                h[2 * t : 2 * t + 2, :3] = h_r[t]
                h[2 * t : 2 * t + 2, 3 + 2 * t : 5 + 2 * t] = h_m[t]
                h[2 * t : 2 * t + 2, 3 + 2 * k :] = h_e[t]
            y = z - zh
            y[:, 1] = wrap_angles(y[:, 1])
            dxc = xc - xc0
            dxc[2] = wrap_angle(float(dxc[2]))
            nu = y.reshape(-1) + h @ dxc
            s = h @ p_cc @ h.T + r_blk
            s = 0.5 * (s + s.T)
            try:
                chol = np.linalg.cholesky(s)
            except np.linalg.LinAlgError:
                raise EkfError("joint innovation covariance is not positive definite") from None
            if first is None:
                first = (y.copy(), s.copy())
            w = np.linalg.solve(chol, (pc @ h.T).T).T  # W = P H^T L^-T
            step = w @ np.linalg.solve(chol, nu)  # K nu = W L^-1 nu
            new_c = xc0 + step[cols]
            new_c[2] = wrap_angle(float(new_c[2]))
            moved = np.abs(new_c - xc)
            moved[2] = abs(wrap_angle(float(new_c[2] - xc[2])))
            xc = new_c
            full = x0 + step
            if float(np.max(moved)) <= self.tolerance:
                break
        x[:] = full
        x[2] = wrap_angle(float(x[2]))
        state.downdate(np.ascontiguousarray(w))
        assert first is not None
        y0, s0 = first
        out = []
        for t, a in enumerate(matched):
            st = s0[2 * t : 2 * t + 2, 2 * t : 2 * t + 2]
            yt = y0[t]
            d2 = float(yt @ np.linalg.solve(st, yt))
            out.append(ObservationOutcome(a.index, Decision.MATCHED, a.landmark_id, yt, st, d2))
        return out

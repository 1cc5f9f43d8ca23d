"""What the EKF does when its consistency monitor says it is lost.

The monitor (:class:`twinslam.frontend.consistency.ConsistencyMonitor`) sums the NIS of the
filter's accepted updates over a sliding window and opens an inconsistency episode when the sum
is above its chi-square band: the innovations are larger than ``S`` admits, so the robot's
covariance is too small for its error (Bar-Shalom, Li & Kirubarajan, 2001, section 5.4.2).
During an episode :class:`LostFilter` acts, in this order, at every batch:

1. **Inflate the robot's covariance to what the innovations say.**  At the test that opened
   the episode (and at every later test of a fresh window still above the band) the robot's
   block of ``Sigma`` is multiplied by ``k = mean NIS / mean dof`` of the window (clipped to
   ``[1, max_inflation]``)::

       Sigma_rr <- k Sigma_rr        (the robot-landmark cross terms unchanged)

   which is process noise ``(k - 1) Sigma_rr`` on the robot alone, as an unmodelled motion (a
   slip, a shove) is: the robot is uncertain against a map that did not move, so its
   correlation with the map falls and ``Sigma`` stays positive semi-definite.  (Scaling the
   robot's rows and columns instead would keep the correlations, and the next updates would
   drag the map along with the robot.)  Were the innovation covariance the robot's alone,
   ``S = H_r Sigma_rr H_r^T``, the window's NIS would fall by ``k`` to its dof; with the
   landmarks' and the sensor's share in ``S`` it falls by less, and the next fresh window
   decides whether to inflate again.  The window is restarted after each inflation.
2. **Widen the gates' search.**  Every gate of the association policy is on ``d2`` against
   ``S``; with the inflated ``Sigma_rr`` the same ``d2`` threshold reaches farther in metres, in
   proportion to ``sqrt(k)`` along the robot's share of ``S``.  No gate threshold is changed.
3. **Stop creating landmarks.**  An observation the policy decides ``NEW`` is ``REJECTED``
   instead (counted ``landmarks_withheld``): a landmark placed from a pose the filter cannot
   trust would enter the map with the pose's error and a covariance too small for it.
4. **Re-localise against the map with a joint test.**  The batch's matched observations are
   tested together, ``D2(k) = y^T (H Sigma_k H^T + R)^-1 y`` over the stacked innovations
   (``Sigma_k``: the robot block times ``k``), the joint compatibility of Neira & Tardos
   (IEEE T-RA 17(6), 2001), against ``g = chi2.ppf(joint_confidence, 2 n)``.  A batch with
   ``D2(1) <= g`` is applied as it is (``joint_passed``).  One that fails inflates the robot's
   covariance by the smallest ``k`` of ``2, 4, ...`` up to ``max_inflation`` that brings
   ``D2(k)`` to its expectation ``2 n`` (``max_inflation`` if none does but that one passes
   the gate) and is then applied: the map, jointly, says how far off the robot's belief is
   (``relocalisations``).  A batch that fails even at ``max_inflation`` is not applied (its
   matches are ``REJECTED``, ``batches_refused``): individually gated matches may be jointly
   wrong when the pose is off.  The test's Jacobians are the textbook ones at the current
   mean (the update then takes the filter's own, :mod:`twinslam.ekf.linearisation`).

The episode closes when a fresh window is back inside the band; the filter then runs as
before.  With ``actions`` off the monitor only reports.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from twinslam.ekf import models
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.range_scale import RangeModel, UnitRange
from twinslam.frontend.checks import require_positive
from twinslam.frontend.consistency import (
    ConsistencyConfig,
    ConsistencyMonitor,
    ConsistencyRecord,
    WindowTest,
)
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.se2 import wrap_angle
from twinslam.frontend.types import Association, Decision, ObservationOutcome, Observations

__all__ = ["LostConfig", "LostFilter"]


@dataclass(frozen=True)
class LostConfig:
    """What the EKF does during an inconsistency episode (:mod:`twinslam.ekf.lost`).

    - ``actions``: act during an episode (inflate, withhold new landmarks, test jointly);
      ``false``: the monitor only reports.
    - ``max_inflation``: the largest factor by which one inflation multiplies the robot's
      covariance block.
    - ``joint_confidence``: the joint test's confidence: a batch's matches are applied during
      an episode when their joint ``D2`` is below ``chi2.ppf(joint_confidence, 2 n)``.
    """

    actions: bool = True
    max_inflation: float = 100.0
    joint_confidence: float = 0.999

    def __post_init__(self) -> None:
        require_positive("ekf.lost", max_inflation=self.max_inflation)
        if self.max_inflation < 1.0:
            raise ConfigError(f"ekf.lost.max_inflation must be >= 1, got {self.max_inflation}")
        if not 0.0 < self.joint_confidence < 1.0:
            raise ConfigError(
                f"ekf.lost.joint_confidence must be in (0, 1), got {self.joint_confidence}"
            )


class LostFilter:
    """The monitor of one EKF and its actions on the filter's state (module docstring).

    :meth:`screen` goes between the association and the update (it may turn decisions into
    rejections); :meth:`observe` after the update (it feeds the monitor and inflates).
    """

    def __init__(
        self,
        monitor: ConsistencyConfig,
        config: LostConfig,
        state: StateGaussian,
        range_model: RangeModel | None = None,
    ) -> None:
        self.config = config
        self.enabled = monitor.enabled
        self._monitor = ConsistencyMonitor(monitor, "nis")
        self._state = state
        self._range = range_model or UnitRange()

    @property
    def lost(self) -> bool:
        """An episode is open and the filter acts on it."""
        return self.config.actions and self._monitor.episode is not None

    def screen(
        self, obs: Observations, plan: Sequence[Association], index_of: Mapping[int, int]
    ) -> list[Association]:
        """During an episode: ``NEW`` becomes ``REJECTED``, and the matches are applied only
        if they pass the joint test, the robot's covariance inflated as far as that takes
        (``index_of``: landmark id -> state index)."""
        if not self.lost:
            return list(plan)
        out = []
        withheld = 0
        for a in plan:
            if a.decision is Decision.NEW:
                out.append(Association(a.index, Decision.REJECTED, None, a.distance))
                withheld += 1
            else:
                out.append(a)
        self._monitor.note("landmarks_withheld", withheld)
        matched = [a for a in out if a.decision is Decision.MATCHED]
        if not matched:
            return out
        k = self._relocalise(obs, matched, index_of)
        if k is not None:
            if k > 1.0:
                self._state.inflate_robot(k)
                self._monitor.note("relocalisations")
            else:
                self._monitor.note("joint_passed")
            return out
        self._monitor.note("batches_refused")
        return [
            Association(a.index, Decision.REJECTED, a.landmark_id, a.distance)
            if a.decision is Decision.MATCHED
            else a
            for a in out
        ]

    def observe(self, stamp_ns: int, outcomes: Sequence[ObservationOutcome]) -> None:
        """Feed the NIS of the batch's accepted updates to the monitor; inflate when a test
        opens an episode or finds a fresh window of one still above the band."""
        if not self.enabled:
            return
        errors = [
            (float(o.mahalanobis_sq), 2)
            for o in outcomes
            if o.decision is not Decision.REJECTED and o.mahalanobis_sq is not None
        ]
        if not errors:
            return
        was_open = self._monitor.episode is not None
        test = self._monitor.add(stamp_ns, errors)
        if test is None or not test.above or not self.config.actions:
            return
        if was_open or self._monitor.episode is not None:
            self._inflate(test)

    def record(self) -> ConsistencyRecord:
        return self._monitor.record()

    def _inflate(self, test: WindowTest) -> None:
        k = min(max(test.ratio, 1.0), self.config.max_inflation)
        self._state.inflate_robot(k)
        self._monitor.note("inflations")
        self._monitor.restart()

    def _relocalise(
        self, obs: Observations, matched: Sequence[Association], index_of: Mapping[int, int]
    ) -> float | None:
        """The inflation of the robot's covariance block (:meth:`StateGaussian.inflate_robot`)
        the batch's matches ask for, with ``D2(k) = y^T (H Sigma_k H^T + R)^-1 y`` (``Sigma_k``:
        the robot block times ``k``) and the
        joint gate ``g = chi2.ppf(joint_confidence, 2 n)``: ``1`` when ``D2(1) <= g``; else the
        smallest ``k`` of ``2, 4, ..., max_inflation`` with ``D2(k)`` at most its expectation
        ``2 n``; else ``max_inflation`` if ``D2`` passes the gate there; ``None`` (not jointly
        compatible) otherwise."""
        st = self._state
        x = st.mean
        landmarks = [index_of[int(a.landmark_id)] for a in matched if a.landmark_id is not None]
        n = len(landmarks)
        positions = np.array([x[st.offset(j) : st.offset(j) + 2] for j in landmarks])
        z, h_r, h_m = models.observe_many(x[:3], positions)
        z, h_r, h_m, h_e = self._range.many(x, z, h_r, h_m)
        cols = [0, 1, 2]
        h = np.zeros((2 * n, 3 + 2 * n + len(self._range.columns)))
        y = np.empty(2 * n)
        r = np.zeros((2 * n, 2 * n))
        for row, (a, j) in enumerate(zip(matched, landmarks, strict=True)):
            cols += [st.offset(j), st.offset(j) + 1]
            rows = slice(2 * row, 2 * row + 2)
            h[rows, :3] = h_r[row]
            h[rows, 3 + 2 * row : 5 + 2 * row] = h_m[row]
            h[rows, 3 + 2 * n :] = h_e[row]
            i = a.index
            y[2 * row] = float(obs.range_m[i]) - float(z[row, 0])
            y[2 * row + 1] = wrap_angle(float(obs.bearing_rad[i]) - float(z[row, 1]))
            r[rows, rows] = obs.cov[i]
        p = st.block(cols + list(self._range.columns))
        gate = float(chi2.ppf(self.config.joint_confidence, 2 * n))

        base = h @ p @ h.T + r
        robot = h[:, :3] @ p[:3, :3] @ h[:, :3].T  # the robot block's share of H Sigma H^T

        def joint_d2(k: float) -> float:
            s = base + (k - 1.0) * robot
            try:
                return float(y @ np.linalg.solve(0.5 * (s + s.T), y))
            except np.linalg.LinAlgError:
                return math.inf

        if joint_d2(1.0) <= gate:
            return 1.0
        k = 1.0
        while k < self.config.max_inflation:
            k = min(2.0 * k, self.config.max_inflation)
            d2 = joint_d2(k)
            if d2 <= 2 * n:  # at its expectation: the inflation the batch asks for
                return k
        return k if d2 <= gate else None

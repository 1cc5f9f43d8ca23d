"""Where the EKF evaluates its Jacobians: the textbook choice, first estimates, or
observability-constrained ones (``EkfConfig.jacobians``).

Planar SLAM with range-bearing measurements cannot observe a translation of the whole map and
robot nor a rotation of everything about the origin: three directions of the state space.  The
textbook EKF (Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005, sections 10.2-10.3)
evaluates every Jacobian at the latest estimate, so the same landmark is linearised at different
points over time; the linearised system then appears to observe a rotation of the map, and the
heading variance shrinks below what the data support (the classic inconsistency of EKF SLAM).
Two remedies keep the three directions unobservable in the linearised system:

- **First-estimates Jacobians** (FEJ-EKF; Huang, Mourikis & Roumeliotis, "Analysis and
  improvement of the consistency of extended Kalman filter based SLAM", ICRA 2008, and "A
  first-estimates Jacobian EKF for improving SLAM consistency", ISER 2008, Springer 2009):
  the measurement Jacobian of a landmark is taken at its first estimate and at the robot's
  propagated (pre-update) position; the propagation Jacobian uses the difference of propagated
  positions, ``F_x[:2, 2] = J (p_{k+1|k} - p_{k|k-1})`` with ``J`` the 90-degree rotation; a new
  landmark's initialisation Jacobian takes its heading column at the propagated position too.
- **Observability-constrained Jacobians** (OC-EKF; Huang, Mourikis & Roumeliotis,
  "Observability-based rules for designing consistent EKF SLAM estimators", IJRR 29(5), 2010;
  the projection as in Hesch, Kottas, Bowman & Roumeliotis, IEEE T-RO 30(1), 2014): propagate as
  FEJ does, take each measurement Jacobian at the current estimate and move it, by the least
  change in Frobenius norm, onto the Jacobians that are blind to the unobservable directions as
  FEJ's linearisation sees them (:func:`twinslam.ekf.models.constrain_observability`).  Where a
  landmark's first estimate was poor, FEJ linearises far from where the landmark is now
  believed to be; the OC-EKF stays as close to it as the constraint allows.

The innovation is ``z - h(mu)`` at the current estimate under all three.  FEJ and OC linearise
once per update (no iterated update with them).  Each strategy is a small object the filter
asks at four points: propagation, augmentation, the update of one observation and the belief it
hands to the association policy.
"""

from __future__ import annotations

import math
from typing import Literal, Protocol

import numpy as np

from twinslam.ekf import models
from twinslam.frontend.types import FloatArray

JacobianChoice = Literal["current", "first_estimates", "observability_constrained"]


def range_bearing_jacobian(dx: float, dy: float, q: float, r: float) -> FloatArray:
    """``H = [H_r, H_m]`` (2x5) of ``h = (r, atan2(dy, dx) - theta)`` for the landmark-robot
    difference ``(dx, dy)``, ``q = |d|^2``, ``r = sqrt(q)`` (see :mod:`twinslam.ekf.models`)."""
    return np.array(
        [
            [-dx / r, -dy / r, 0.0, dx / r, dy / r],
            [dy / q, -dx / q, -1.0, -dy / q, dx / q],
        ]
    )


class Linearisation(Protocol):
    """The linearisation points of the filter's Jacobians."""

    name: JacobianChoice

    def propagation(self, new_pose: FloatArray, f_x: FloatArray) -> FloatArray:
        """The motion Jacobian ``F_x`` to propagate with, given the textbook one at the prior
        and the propagated pose ``new_pose``."""
        ...

    def augmentation(self, mean: FloatArray, g_r: FloatArray) -> FloatArray:
        """The inverse-model Jacobian ``G_r`` of a new landmark at ``mean``, given the textbook
        one; records the landmark (the next one in state order)."""
        ...

    def measurement(self, j: int, dx: float, dy: float, q: float, r: float) -> FloatArray:
        """``H = [H_r, H_m]`` (2x5) of landmark ``j`` for one update, given the current
        landmark-robot difference ``(dx, dy)``, ``q = |d|^2`` (floored) and ``r = sqrt(q)``."""
        ...

    def measurements(
        self, pose: FloatArray, h_r: FloatArray, h_m: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """``(H_r, H_m)`` of every landmark (``(m, 2, 3)``, ``(m, 2, 2)``) for the belief, given
        the textbook ones at ``pose``: the same Jacobians the update will use."""
        ...

    def remove(self, j: int) -> None:
        """Forget landmark ``j`` (taken out of the state); the later ones move up one place."""
        ...


class CurrentEstimate:
    """The textbook EKF: every Jacobian at the latest estimate."""

    name: JacobianChoice = "current"

    def propagation(self, new_pose: FloatArray, f_x: FloatArray) -> FloatArray:
        return f_x

    def augmentation(self, mean: FloatArray, g_r: FloatArray) -> FloatArray:
        return g_r

    def measurement(self, j: int, dx: float, dy: float, q: float, r: float) -> FloatArray:
        return range_bearing_jacobian(dx, dy, q, r)

    def measurements(
        self, pose: FloatArray, h_r: FloatArray, h_m: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        return h_r, h_m

    def remove(self, j: int) -> None:
        return None


class FirstEstimates:
    """The FEJ-EKF: landmarks linearised at their first estimate, the robot at its propagated
    position, the propagation Jacobian from the difference of propagated positions."""

    name: JacobianChoice = "first_estimates"

    def __init__(self, initial_xy: FloatArray) -> None:
        #: the robot position as last propagated (before the updates at that stamp)
        self._lin_xy: FloatArray = np.array(initial_xy[:2], dtype=np.float64)
        #: every landmark's first estimate, in state order (rows ``:self._m`` are in use)
        self._first: FloatArray = np.zeros((16, 2))
        self._m = 0

    def propagation(self, new_pose: FloatArray, f_x: FloatArray) -> FloatArray:
        f_x[0, 2] = -(float(new_pose[1]) - float(self._lin_xy[1]))
        f_x[1, 2] = float(new_pose[0]) - float(self._lin_xy[0])
        self._lin_xy = new_pose[:2].copy()
        return f_x

    def augmentation(self, mean: FloatArray, g_r: FloatArray) -> FloatArray:
        # G_r's heading column at FEJ's linearisation point, J (m - p_{k|k-1}), not at the
        # updated position p_{k|k}: a rotation of everything about the origin moves the robot
        # by J p_{k|k-1} (as the FEJ Jacobians see it) and must move the new landmark by J m,
        # which needs G_r [J p_{k|k-1}; 1] = J m.  The two points differ when a match of the
        # same frame moved the robot (matches are applied first); at p_{k|k} the new landmark's
        # cross-covariance would claim knowledge of the map's global heading, which its next
        # observation then turns into a jump.
        g_r[0, 2] = -(float(mean[1]) - float(self._lin_xy[1]))
        g_r[1, 2] = float(mean[0]) - float(self._lin_xy[0])
        self._record(mean)
        return g_r

    def measurement(self, j: int, dx: float, dy: float, q: float, r: float) -> FloatArray:
        hx = float(self._first[j, 0]) - float(self._lin_xy[0])
        hy = float(self._first[j, 1]) - float(self._lin_xy[1])
        hq = max(hx * hx + hy * hy, models.MIN_SQUARED_RANGE_M2)
        return range_bearing_jacobian(hx, hy, hq, math.sqrt(hq))

    def measurements(
        self, pose: FloatArray, h_r: FloatArray, h_m: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        lin = np.array([self._lin_xy[0], self._lin_xy[1], pose[2]])
        _, h_r, h_m = models.observe_many(lin, self._first[: self._m])
        return h_r, h_m

    def remove(self, j: int) -> None:
        self._first[j : self._m - 1] = self._first[j + 1 : self._m].copy()
        self._m -= 1

    def _record(self, mean: FloatArray) -> None:
        if self._m == len(self._first):
            grown = np.zeros((2 * len(self._first), 2))
            grown[: self._m] = self._first
            self._first = grown
        self._first[self._m] = mean
        self._m += 1


class ObservabilityConstrained(FirstEstimates):
    """The OC-EKF: FEJ's propagation and augmentation; measurement Jacobians at the current
    estimate, projected onto those blind to the unobservable directions of FEJ's linearisation
    (robot at its propagated position, landmark at its first estimate)."""

    name: JacobianChoice = "observability_constrained"

    def measurement(self, j: int, dx: float, dy: float, q: float, r: float) -> FloatArray:
        # models.constrain_observability for one landmark, in closed form: 3 us a call against
        # the array function's 16 us, once per matched observation
        h = range_bearing_jacobian(dx, dy, q, r)
        ex = float(self._first[j, 0]) - float(self._lin_xy[0])
        ey = float(self._first[j, 1]) - float(self._lin_xy[1])
        norm = 1.0 + 0.5 * (ex * ex + ey * ey)
        w = np.array([0.5 * ey, -0.5 * ex, 1.0, -0.5 * ey, 0.5 * ex])
        h -= np.outer([(dy * ex - dx * ey) / r, (dx * ex + dy * ey) / q - 1.0], w / norm)
        return h

    def measurements(
        self, pose: FloatArray, h_r: FloatArray, h_m: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        return models.constrain_observability(h_r, h_m, self._lin_xy, self._first[: self._m])


def make_linearisation(choice: JacobianChoice, initial_pose: FloatArray) -> Linearisation:
    """The strategy for ``EkfConfig.jacobians``, starting from the robot at ``initial_pose``."""
    if choice == "first_estimates":
        return FirstEstimates(initial_pose)
    if choice == "observability_constrained":
        return ObservabilityConstrained(initial_pose)
    return CurrentEstimate()

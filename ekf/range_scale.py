"""The range scale as an EKF state: every range the sensor reports is ``(1 + s)`` times the true
one, with ``s`` one unknown of the run (``EkfConfig.range_scale_std``).

A camera that measures range from the apparent size of a target reads every range off by one
factor when its focal length or the target's size is off; the graph's batch smoother estimates
the same ``s`` (:mod:`twinslam.graph.calibration`, ``graph.batch_range_scale_std``), and here
the filter carries it online, as the last entry of its robot block
(:mod:`twinslam.ekf.robot_block`) with the prior ``s ~ N(0, range_scale_std^2)`` and no motion.

Measurement of a landmark ``m`` from the pose ``(x, y, theta)``, ``d = m - (x, y)``,
``r = |d|`` (the model of :mod:`twinslam.ekf.models` with the range scaled)::

    h = ((1 + s) r, wrap(atan2(d_y, d_x) - theta))
    H = [[(1 + s) dr/d(x_r, m), r], [dbearing/d(x_r, m), 0]]          (last column: d/ds)

The range row of the pose and landmark Jacobians, whichever linearisation strategy chose it, is
scaled by ``1 + s``; the projection of the observability-constrained EKF acts on columns and
commutes with that row scaling, and ``s`` is not moved by a rigid motion of everything (the
null-space vectors have a zero there), so its column needs no projection.  New landmarks come
from the inverse model at the range ``z_r / (1 + s)``::

    m = (x, y) + rho (cos phi, sin phi),  rho = z_r / (1 + s),  phi = theta + z_b
    dm/ds = -rho / (1 + s) (cos phi, sin phi),  dm/dz_r = (cos phi, sin phi) / (1 + s)

``s`` is observable because odometry fixes the metric scale of the trajectory: a landmark seen
from several places fixes the scale of its ranges.  It is ``s`` of the scaling, not a bias in
metres; a range bias the camera model corrects (``conditioning``) stays as it is.

:class:`UnitRange` is the model without the state (no extra column, the ranges as they are);
:class:`ScaledRange` the model with it at state entry ``index``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from twinslam.ekf import models
from twinslam.frontend.types import FloatArray


class RangeModel(Protocol):
    """The range scale's part of the measurement model: none, or the state entry ``index``."""

    #: the state entries beyond the pose and the landmark that a measurement depends on
    columns: tuple[int, ...]

    def one(self, x: FloatArray, h: FloatArray, r: float) -> tuple[FloatArray, float]:
        """``H`` of one observation over ``(pose, landmark, *columns)`` from the pose and
        landmark Jacobian ``h`` (2x5) at the unscaled range ``r``, and the predicted range."""
        ...

    def many(
        self, x: FloatArray, z: FloatArray, h_r: FloatArray, h_m: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Vectorised :meth:`one` for ``m`` landmarks: the predicted ``z (m, 2)``, ``H_r (m, 2,
        3)``, ``H_m (m, 2, 2)`` and ``H_e (m, 2, len(columns))`` from the unscaled ones."""
        ...

    def inverse(
        self, x: FloatArray, range_m: float, bearing_rad: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The new landmark's mean and ``(G_r, G_z, G_e)`` (``G_e``: ``(2, len(columns))``)."""
        ...


class UnitRange:
    """No range scale: the ranges as they are."""

    columns: tuple[int, ...] = ()

    def one(self, x: FloatArray, h: FloatArray, r: float) -> tuple[FloatArray, float]:
        return h, r

    def many(
        self, x: FloatArray, z: FloatArray, h_r: FloatArray, h_m: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        return z, h_r, h_m, np.zeros((len(z), 2, 0))

    def inverse(
        self, x: FloatArray, range_m: float, bearing_rad: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        mean, g_r, g_z = models.inverse_observe(x[:3], range_m, bearing_rad)
        return mean, g_r, g_z, np.zeros((2, 0))


class ScaledRange:
    """The range scale ``s = x[index]`` (module docstring)."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.columns: tuple[int, ...] = (index,)

    def one(self, x: FloatArray, h: FloatArray, r: float) -> tuple[FloatArray, float]:
        g = 1.0 + float(x[self.index])
        out = np.zeros((2, h.shape[1] + 1))
        out[:, :-1] = h
        out[0, :-1] *= g
        out[0, -1] = r
        return out, g * r

    def many(
        self, x: FloatArray, z: FloatArray, h_r: FloatArray, h_m: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        g = 1.0 + float(x[self.index])
        h_e = np.zeros((len(z), 2, 1))
        h_e[:, 0, 0] = z[:, 0]
        z = z.copy()
        z[:, 0] *= g
        h_r = h_r.copy()
        h_m = h_m.copy()
        h_r[:, 0, :] *= g
        h_m[:, 0, :] *= g
        return z, h_r, h_m, h_e

    def inverse(
        self, x: FloatArray, range_m: float, bearing_rad: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        g = 1.0 + float(x[self.index])
        rho = range_m / g
        mean, g_r, g_z = models.inverse_observe(x[:3], rho, bearing_rad)
        direction = g_z[:, 0].copy()  # (cos phi, sin phi)
        g_z[:, 0] /= g
        return mean, g_r, g_z, (-rho / g * direction).reshape(2, 1)


def make_range_model(index: int | None) -> RangeModel:
    """The range model for the robot block's range-scale entry (``None``: not carried)."""
    return UnitRange() if index is None else ScaledRange(index)

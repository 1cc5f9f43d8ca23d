"""Odometry calibration as unknowns of the run: a scale of the distances and a turn-rate bias.

Odometry integrated with the wrong wheel radius, or velocity commands that the robot executes
faster or slower than logged, read every distance off by one factor; a gyro or a commanded turn
rate with an offset turns the robot's heading by a constant rate it did not turn.  Both differ
between robots and runs, so they are estimated from the run itself, as two unknowns
``c = (k, b)`` the back ends carry beside the pose (an augmented state in the EKF, one GTSAM
variable per run in the graph), with the prior ``c ~ N(0, diag(scale_std^2,
turn_rate_bias_std^2))`` and no motion of their own (constant over the run).

The odometry step ``u = (dx, dy, dtheta)`` over ``dt`` seconds (a body-frame increment,
:class:`~twinslam.frontend.types.OdometryStep`) becomes, under ``c``::

    u(c) = ((1 + k) dx, (1 + k) dy, dtheta - b dt)

- ``k``: the odometry's distances are ``1 / (1 + k)`` of the true ones (``k = 0.02``: the
  robot drove 2 % farther than its odometry says);
- ``b`` [rad/s]: the odometry's turn rate reads ``b`` above the true one.

The form is first order in the increment: the heading change ``b dt`` also turns the
direction of the increment's translation by ``b dt / 2``, which is neglected (5e-4 rad for
``b = 0.01`` rad/s over the 0.1 s increments the back ends compose).  Jacobians::

    du/du_meas = diag(1 + k, 1 + k, 1),     du/dc = [[dx, 0], [dy, 0], [0, -dt]]

Range and bearing do not see ``c`` directly: it is observable because odometry steps between
sightings of the same landmarks must agree with where the landmarks put the robot (Kelly,
"General solution for linearized systematic error propagation in vehicle odometry", IROS
2001, for the systematic-error model; Martinelli, Tomatis & Siegwart, "Simultaneous
localization and odometry self calibration for mobile robot", Autonomous Robots 22, 2007, for
carrying it as state in SLAM).  Written by hand: neither GTSAM nor the EKF literature ships
this augmented odometry model as a library function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from twinslam.frontend.checks import require_nonnegative
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.types import FloatArray

#: Names of the two unknowns, in state order.
NAMES = ("odometry_scale", "turn_rate_bias_rad_s")


@dataclass(frozen=True)
class OdometryCalibrationConfig:
    """Whether a back end estimates the odometry's scale and turn-rate bias, and their priors.

    - ``scale_std``: prior standard deviation of the scale error ``k`` (``0.05``: the
      odometry's distances are believed right to about 5 %).
    - ``turn_rate_bias_std``: prior standard deviation of the turn-rate bias ``b`` [rad/s].

    Both ``0`` (default): not estimated; the odometry is taken as it is.  Both positive: the
    back end carries ``(k, b)`` and reports its estimate and standard deviations.  Set them
    to the spread you expect between robots, not to a value fitted on one of them.
    """

    scale_std: float = 0.0
    turn_rate_bias_std: float = 0.0

    def __post_init__(self) -> None:
        owner = "odometry_calibration"
        require_nonnegative(
            owner, scale_std=self.scale_std, turn_rate_bias_std=self.turn_rate_bias_std
        )
        if (self.scale_std > 0) != (self.turn_rate_bias_std > 0):
            raise ConfigError(
                f"{owner}: scale_std ({self.scale_std!r}) and turn_rate_bias_std "
                f"({self.turn_rate_bias_std!r}) must be both 0 (off) or both positive"
            )

    @property
    def enabled(self) -> bool:
        return self.scale_std > 0

    def prior_cov(self) -> FloatArray:
        """``diag(scale_std^2, turn_rate_bias_std^2)``."""
        return np.diag([self.scale_std**2, self.turn_rate_bias_std**2])


def calibrated_delta(
    delta: FloatArray, dt_s: float, c: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(u(c), du/du_meas, du/dc)`` for the measured increment ``delta`` over ``dt_s``
    (module docstring)."""
    k, b = float(c[0]), float(c[1])
    dx, dy, dth = float(delta[0]), float(delta[1]), float(delta[2])
    u = np.array([(1.0 + k) * dx, (1.0 + k) * dy, dth - b * dt_s])
    du_dmeas = np.diag([1.0 + k, 1.0 + k, 1.0])
    du_dc = np.array([[dx, 0.0], [dy, 0.0], [0.0, -dt_s]])
    return u, du_dmeas, du_dc


@dataclass(frozen=True)
class CalibrationEstimate:
    """A back end's estimate of ``(k, b)`` and its marginal standard deviations, with the
    priors it started from; :meth:`as_dict` is its ``metrics.json`` form."""

    scale: float
    scale_std: float
    turn_rate_bias_rad_s: float
    turn_rate_bias_std_rad_s: float
    prior: OdometryCalibrationConfig

    @staticmethod
    def from_gaussian(
        mean: FloatArray, cov: FloatArray, prior: OdometryCalibrationConfig
    ) -> CalibrationEstimate:
        var = np.diag(np.asarray(cov, dtype=np.float64))
        return CalibrationEstimate(
            scale=float(mean[0]),
            scale_std=math.sqrt(max(float(var[0]), 0.0)),
            turn_rate_bias_rad_s=float(mean[1]),
            turn_rate_bias_std_rad_s=math.sqrt(max(float(var[1]), 0.0)),
            prior=prior,
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "odometry_scale": self.scale,
            "odometry_scale_std": self.scale_std,
            "turn_rate_bias_rad_s": self.turn_rate_bias_rad_s,
            "turn_rate_bias_std_rad_s": self.turn_rate_bias_std_rad_s,
            "prior_scale_std": self.prior.scale_std,
            "prior_turn_rate_bias_std_rad_s": self.prior.turn_rate_bias_std,
        }

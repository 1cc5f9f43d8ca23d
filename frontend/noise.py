"""The noise models, each defined once, physically.

The simulator draws its errors from these numbers and every back end derives its own form
(EKF process noise, GTSAM noise models) from the same objects, so that all solve one problem.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from twinslam.frontend.checks import require_fraction, require_nonnegative
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.types import FloatArray


def _check_nonnegative(owner: str, **values: float) -> None:
    checked: dict[str, Any] = dict(values)
    require_nonnegative(owner, **checked)


@dataclass(frozen=True, slots=True)
class WheelNoise:
    """Errors of the encoder-measured wheel rotation against the wheel's motion over the floor.

    Over one odometry increment a wheel whose encoder reports ``dphi`` [rad] truly rolls
    ``dphi (1 + e)``, ``e ~ N(0, slip_fraction_std^2)`` (slip the encoder does not see), plus an
    independent ``increment_floor_rad`` that covers encoder quantisation.  Left and right errors
    are independent.  Two wheels only move the base along a 2-D family of increments, so their
    errors alone give a rank-2 covariance of ``[dx, dy, dtheta]``; ``lateral_slip_std_m`` is the
    sideways skid of the base per increment (along body y at the start of the increment) that
    makes it positive definite, as a factor graph's noise model needs.
    """

    slip_fraction_std: float = 0.02
    increment_floor_rad: float = 1e-4
    lateral_slip_std_m: float = 1e-5

    def __post_init__(self) -> None:
        _check_nonnegative(
            "WheelNoise",
            slip_fraction_std=self.slip_fraction_std,
            increment_floor_rad=self.increment_floor_rad,
            lateral_slip_std_m=self.lateral_slip_std_m,
        )

    def increment_cov(self, d_left_rad: float, d_right_rad: float) -> FloatArray:
        """2x2 covariance of the true ``(dphi_left, dphi_right)`` given the encoder increments."""
        k, f = self.slip_fraction_std, self.increment_floor_rad
        return np.diag([(k * d_left_rad) ** 2 + f * f, (k * d_right_rad) ** 2 + f * f])


@dataclass(frozen=True, slots=True)
class VelocityNoise:
    """Errors of a commanded/measured body velocity ``(v, w)`` held over an interval ``dt``.

    Standard deviations of the true velocity (Thrun, Burgard & Fox, *Probabilistic Robotics*,
    table 5.3, the ``alpha`` parameters): ``sigma_v = a1 |v| + a2 |w| + v_floor`` and
    ``sigma_w = a3 |v| + a4 |w| + w_floor``; the error holds over the interval, so the increment
    covariance is ``dt^2 diag(sigma_v^2, sigma_w^2)`` mapped through the motion Jacobian.
    ``lateral_std_m_s`` is a sideways skid velocity (body y at the start of the interval), adding
    ``(dt lateral_std_m_s)^2`` to the ``dy`` variance: with it the 3x3 increment covariance is
    positive definite (``(v, w)`` alone give rank 2), as a factor graph's noise model needs.
    """

    a1: float = 0.1
    a2: float = 0.01
    a3: float = 0.05
    a4: float = 0.1
    v_floor_m_s: float = 0.005
    w_floor_rad_s: float = 0.01
    lateral_std_m_s: float = 0.005

    def __post_init__(self) -> None:
        _check_nonnegative(
            "VelocityNoise",
            a1=self.a1,
            a2=self.a2,
            a3=self.a3,
            a4=self.a4,
            v_floor_m_s=self.v_floor_m_s,
            w_floor_rad_s=self.w_floor_rad_s,
            lateral_std_m_s=self.lateral_std_m_s,
        )

    def sigmas(self, v_m_s: float, w_rad_s: float) -> tuple[float, float]:
        """``(sigma_v, sigma_w)`` of the true ``(v, w)``."""
        sv = self.a1 * abs(v_m_s) + self.a2 * abs(w_rad_s) + self.v_floor_m_s
        sw = self.a3 * abs(v_m_s) + self.a4 * abs(w_rad_s) + self.w_floor_rad_s
        return sv, sw

    def velocity_cov(self, v_m_s: float, w_rad_s: float) -> FloatArray:
        """2x2 covariance of the true ``(v, w)``."""
        sv, sw = self.sigmas(v_m_s, w_rad_s)
        return np.diag([sv * sv, sw * sw])


@dataclass(frozen=True, slots=True)
class RangeBearingNoise:
    """Noise of a range-bearing landmark measurement.

    ``sigma_range = range_std_m + range_std_per_m * range``; ``sigma_bearing = bearing_std_rad``.
    Covariance order is ``(range, bearing)``.

    **One measurement's spread.**  Where successive sightings of a landmark carry nearly the same
    error (a camera at several frames a second), the covariance above is inflated so that the
    back ends do not fuse correlated sightings as independent ones: for an AR(1) error with lag-one
    correlation ``rho`` the variance of a run's mean grows by ``(1 + rho) / (1 - rho)`` (Bar-Shalom,
    Li & Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 2001, section
    1.4.22).  ``single_range_variance_fraction`` and ``single_bearing_variance_fraction`` give
    one measurement's own variance as a fraction of the inflated one, ``(1 - rho) / (1 + rho)``:
    what a test of *which* landmark a measurement came from needs (the EKF's mixture weights,
    the smoother's placement of held observations).  Updates and factors keep the inflated
    covariance.  1 (the default) means the errors are independent.
    """

    range_std_m: float = 0.02
    bearing_std_rad: float = 0.02
    range_std_per_m: float = 0.0
    single_range_variance_fraction: float = 1.0
    single_bearing_variance_fraction: float = 1.0

    def __post_init__(self) -> None:
        _check_nonnegative(
            "RangeBearingNoise",
            range_std_m=self.range_std_m,
            bearing_std_rad=self.bearing_std_rad,
            range_std_per_m=self.range_std_per_m,
        )
        if self.range_std_m == 0 and self.range_std_per_m == 0:
            raise ConfigError("RangeBearingNoise: range noise must be positive somewhere")
        if self.bearing_std_rad == 0:
            raise ConfigError("RangeBearingNoise.bearing_std_rad must be positive")
        require_fraction(
            "RangeBearingNoise",
            single_range_variance_fraction=self.single_range_variance_fraction,
            single_bearing_variance_fraction=self.single_bearing_variance_fraction,
        )

    @property
    def independent(self) -> bool:
        """Whether one measurement's spread is the covariance itself (both fractions 1)."""
        return self.single_range_variance_fraction == self.single_bearing_variance_fraction == 1.0

    def single_covs(self, covs: FloatArray) -> FloatArray:
        """One measurement's ``(range, bearing)`` covariance from the (inflated) ``covs``."""
        return scale_variances(
            covs, self.single_range_variance_fraction, self.single_bearing_variance_fraction
        )

    def sigmas(self, range_m: float) -> tuple[float, float]:
        """``(sigma_range_m, sigma_bearing_rad)`` at ``range_m``."""
        return (self.range_std_m + self.range_std_per_m * abs(range_m), self.bearing_std_rad)

    def cov(self, range_m: float) -> FloatArray:
        """The 2x2 ``(range, bearing)`` covariance at ``range_m``."""
        sr, sb = self.sigmas(range_m)
        return np.diag([sr * sr, sb * sb])

    def covs(self, ranges_m: FloatArray) -> FloatArray:
        """``(k, 2, 2)`` covariances for an array of ranges."""
        r = np.asarray(ranges_m, dtype=np.float64)
        out = np.zeros((len(r), 2, 2))
        out[:, 0, 0] = (self.range_std_m + self.range_std_per_m * np.abs(r)) ** 2
        out[:, 1, 1] = self.bearing_std_rad**2
        return out


def scale_variances(cov: FloatArray, range_fraction: float, bearing_fraction: float) -> FloatArray:
    """A ``(range, bearing)`` covariance (or ``(..., 2, 2)`` stack) with its variances times the
    fractions and its correlation kept: ``D cov D`` with ``D = diag(sqrt(fractions))``.

    With the fractions of :class:`RangeBearingNoise` it gives one measurement's own spread.
    """
    root = np.sqrt([range_fraction, bearing_fraction])
    out: FloatArray = np.outer(root, root) * cov
    return out

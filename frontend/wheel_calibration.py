"""Wheel calibration from scan matching: the wheels' scales and the track by least squares.

Over each interval ``k`` between two scans the wheels report increments ``u_l, u_r`` in their
own unit (integrated speeds, whatever the unit and sign), and scan matching measures the base's
forward distance ``s_k`` and rotation ``a_k`` (with standard deviations from its covariance).
The differential-drive model (Siegwart, Nourbakhsh & Scaramuzza, *Introduction to Autonomous
Mobile Robots*, 2011, section 5.2.4) with per-wheel scales ``c_l, c_r`` [m per unit] and track
``b`` [m]::

    s_k = (c_l u_l + c_r u_r) / 2,        a_k = (c_r u_r - c_l u_l) / b

is fitted by weighted nonlinear least squares (scipy's ``least_squares``, started from the
linear fit of the scales to the distances and of ``b`` to the rotations).  The parameters'
covariance is ``s^2 (J^T J)^-1`` at the solution, ``s^2`` the reduced chi-square (so that an
error model that is too optimistic or too pessimistic does not shrink or inflate them).  A
negative scale is a wheel whose sign is flipped.  Intervals in which the scan match failed are
left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from twinslam.frontend.errors import InputError
from twinslam.frontend.types import FloatArray

#: Fewer intervals with motion than this cannot fit three parameters with any confidence.
MIN_INTERVALS = 20


@dataclass(frozen=True, slots=True)
class WheelCalibration:
    """The fit: scales ``c_l, c_r`` [m per wheel unit], track [m], their standard deviations,
    the intervals used and the RMS residuals of distance [m] and rotation [rad]."""

    left_scale: float
    right_scale: float
    track_m: float
    left_std: float
    right_std: float
    track_std_m: float
    intervals: int
    rms_distance_m: float
    rms_rotation_rad: float

    @property
    def signs(self) -> tuple[int, int]:
        return (1 if self.left_scale > 0 else -1, 1 if self.right_scale > 0 else -1)

    def radius_m(self, rad_per_unit: float) -> tuple[float, float]:
        """The mean wheel radius [m] and its standard deviation, given the unit's factor to
        radians (``2 pi`` for rev/s, 1 for rad/s)."""
        mean = 0.5 * (abs(self.left_scale) + abs(self.right_scale)) / rad_per_unit
        std = 0.5 * math.hypot(self.left_std, self.right_std) / rad_per_unit
        return mean, std


def fit_wheels(
    u_left: FloatArray,
    u_right: FloatArray,
    distance_m: FloatArray,
    rotation_rad: FloatArray,
    distance_std_m: FloatArray,
    rotation_std_rad: FloatArray,
) -> WheelCalibration:
    """Fit ``c_l, c_r, b`` to the intervals (module docstring)."""
    arrays = [
        np.asarray(a, dtype=np.float64)
        for a in (u_left, u_right, distance_m, rotation_rad, distance_std_m, rotation_std_rad)
    ]
    ul, ur, s, a, ss, sa = arrays
    ok = np.all([np.isfinite(x) for x in arrays], axis=0) & (np.abs(ul) + np.abs(ur) > 0)
    ul, ur, s, a, ss, sa = (x[ok] for x in (ul, ur, s, a, ss, sa))
    if len(ul) < MIN_INTERVALS:
        raise InputError(
            f"wheel calibration: {len(ul)} intervals with wheel motion, at least "
            f"{MIN_INTERVALS} are needed"
        )
    scales, *_ = np.linalg.lstsq(np.column_stack((ul / 2, ur / 2)), s, rcond=None)
    turn = scales[1] * ur - scales[0] * ul
    moving = np.abs(a) > 1e-9
    if not np.any(moving):
        raise InputError("wheel calibration: the robot never turned; the track cannot be fitted")
    track0 = float(np.dot(turn[moving], a[moving]) / np.dot(a[moving], a[moving]))
    if not track0 > 0:
        raise InputError(
            f"wheel calibration: the rotations give a track of {track0:.3g} m; the wheels' "
            "left and right are probably swapped"
        )

    def residuals(p: FloatArray) -> FloatArray:
        cl, cr, b = p
        rs = ((cl * ul + cr * ur) / 2 - s) / ss
        ra = ((cr * ur - cl * ul) / b - a) / sa
        out: FloatArray = np.concatenate((rs, ra))
        return out

    sol = least_squares(residuals, np.array([scales[0], scales[1], track0]), method="lm")
    jac = sol.jac
    dof = max(2 * len(ul) - 3, 1)
    chi2 = float(np.sum(sol.fun**2)) / dof
    cov = chi2 * np.linalg.inv(jac.T @ jac)
    cl, cr, b = (float(v) for v in sol.x)
    n = len(ul)
    return WheelCalibration(
        left_scale=cl,
        right_scale=cr,
        track_m=b,
        left_std=float(math.sqrt(cov[0, 0])),
        right_std=float(math.sqrt(cov[1, 1])),
        track_std_m=float(math.sqrt(cov[2, 2])),
        intervals=n,
        rms_distance_m=float(np.sqrt(np.mean(((cl * ul + cr * ur) / 2 - s) ** 2))),
        rms_rotation_rad=float(np.sqrt(np.mean(((cr * ur - cl * ul) / b - a) ** 2))),
    )


__all__ = ["MIN_INTERVALS", "WheelCalibration", "fit_wheels"]

"""Total-least-squares line fits with their first-order covariance, one or many at once.

A wall segment is the line in normal form ``x cos(phi) + y sin(phi) = rho`` (``rho >= 0``,
``phi`` the direction from the origin to the line) that minimises the squared perpendicular
distances of its points: its normal is the eigenvector of the smaller eigenvalue of the points'
2x2 scatter about their centroid.  For the scatter ``[[s_xx, s_xy], [s_xy, s_yy]]`` the major
axis is at ``0.5 atan2(2 s_xy, s_xx - s_yy)`` and the normal perpendicular to it, in closed form.

Variance of the line (Arras & Siegwart, "Feature extraction and scene interpretation for
map-based navigation and map building", SPIE 3210, 1997; first order): with residual variance
``s^2 = sum r_i^2 / (n - 2)`` (at least the scanner's range variance) over ``n`` points spread
``S_tt = sum (t_i - t_mean)^2`` along the line, ``var(phi) = s^2 / S_tt`` and ``var(rho at the
centroid) = s^2 / n``.  ``rho = n(phi) . centroid``, so ``d rho = t_c d phi + n . d centroid``
with ``t_c`` the centroid's position along the line: ``var(rho) = s^2 / n + t_c^2 var(phi)`` and
``cov(rho, phi) = t_c var(phi)``.

:func:`fit_lines` fits many point sets in one pass of array operations (a scan's pieces are
a few dozen points each, where the cost of a fit is the calls, not the arithmetic);
:func:`fit_line` is the same fit of one set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinslam.frontend.errors import InputError
from twinslam.frontend.types import FloatArray, IntArray


@dataclass(frozen=True, slots=True)
class LineSegment:
    """A fitted wall segment in the base frame.

    ``rho_m``/``phi_rad``: normal form; ``phi_var`` and ``rho_var``: their variances and
    ``rho_phi_cov`` their covariance; ``endpoints``: ``(2, 2)`` projections of the extreme
    points onto the line.
    """

    rho_m: float
    phi_rad: float
    rho_var: float
    phi_var: float
    endpoints: FloatArray
    n_points: int
    rms_m: float
    rho_phi_cov: float = 0.0

    def cov(self) -> FloatArray:
        """The 2x2 covariance of ``(rho, phi)``."""
        return np.array([[self.rho_var, self.rho_phi_cov], [self.rho_phi_cov, self.phi_var]])

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.endpoints[1] - self.endpoints[0]))


@dataclass(frozen=True, slots=True)
class LineFits:
    """Many total-least-squares fits as arrays, one entry per point set (module docstring);
    ``endpoints`` is ``(k, 2, 2)``, ``length_m`` the distance between them."""

    rho_m: FloatArray
    phi_rad: FloatArray
    rho_var: FloatArray
    phi_var: FloatArray
    rho_phi_cov: FloatArray
    endpoints: FloatArray
    n_points: IntArray
    rms_m: FloatArray
    length_m: FloatArray

    def segment(self, i: int) -> LineSegment:
        """Fit ``i`` as a :class:`LineSegment`."""
        return LineSegment(
            rho_m=float(self.rho_m[i]),
            phi_rad=float(self.phi_rad[i]),
            rho_var=float(self.rho_var[i]),
            phi_var=float(self.phi_var[i]),
            endpoints=self.endpoints[i],
            n_points=int(self.n_points[i]),
            rms_m=float(self.rms_m[i]),
            rho_phi_cov=float(self.rho_phi_cov[i]),
        )


def fit_lines(
    points: FloatArray, index: IntArray, sizes: IntArray, range_std_m: float = 0.0
) -> LineFits:
    """Total-least-squares lines through point sets of ``(m, 2)`` ``points``: set ``j`` is the
    points ``points[index[o_j : o_j + sizes[j]]]`` (``o_j`` the sum of the sizes before it; an
    index may repeat, and a repeated point counts that many times).  Each set needs at least
    2 points; ``range_std_m`` is the floor of the residual standard deviation."""
    sizes = np.asarray(sizes, dtype=np.int64)
    if len(sizes) == 0:
        empty = np.zeros(0)
        return LineFits(empty, empty, empty, empty, empty, np.zeros((0, 2, 2)),
                        np.zeros(0, dtype=np.int64), empty, empty)
    if int(sizes.min()) < 2:
        raise InputError(f"fit_lines needs at least 2 points a line, got {int(sizes.min())}")
    starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    owner = np.repeat(np.arange(len(sizes)), sizes)
    pts = points[index]
    n = sizes.astype(np.float64)
    centroid = np.add.reduceat(pts, starts, axis=0) / n[:, None]
    cx = pts[:, 0] - centroid[owner, 0]
    cy = pts[:, 1] - centroid[owner, 1]
    sxx = np.add.reduceat(cx * cx, starts)
    syy = np.add.reduceat(cy * cy, starts)
    sxy = np.add.reduceat(cx * cy, starts)
    major = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    nx, ny = -np.sin(major), np.cos(major)
    rho = nx * centroid[:, 0] + ny * centroid[:, 1]
    sign = np.where(rho < 0, -1.0, 1.0)
    nx, ny, rho = sign * nx, sign * ny, sign * rho
    dx, dy = -ny, nx  # the direction along the line
    t = cx * dx[owner] + cy * dy[owner]
    r = cx * nx[owner] + cy * ny[owner]
    ssr = np.add.reduceat(r * r, starts)
    s2 = np.maximum(ssr / np.maximum(n - 2.0, 1.0), range_std_m**2)
    s_tt = np.add.reduceat(t * t, starts)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi_var = np.where(s_tt > 0, s2 / s_tt, math.inf)
        t_foot = centroid[:, 0] * dx + centroid[:, 1] * dy
        rho_var = s2 / n + t_foot * t_foot * phi_var
        rho_phi = np.where(np.isfinite(phi_var), t_foot * phi_var, 0.0)
    t_ends = np.column_stack([np.minimum.reduceat(t, starts), np.maximum.reduceat(t, starts)])
    direction = np.column_stack([dx, dy])
    ends = centroid[:, None, :] + t_ends[:, :, None] * direction[:, None, :]
    return LineFits(
        rho_m=rho,
        phi_rad=np.arctan2(ny, nx),
        rho_var=rho_var,
        phi_var=phi_var,
        rho_phi_cov=rho_phi,
        endpoints=ends,
        n_points=sizes,
        rms_m=np.sqrt(ssr / n),
        length_m=np.hypot(*(ends[:, 1] - ends[:, 0]).T),
    )


def fit_line(points: FloatArray, range_std_m: float = 0.0) -> LineSegment:
    """Total-least-squares line through ``(n, 2)`` points (:func:`fit_lines` of one set)."""
    if len(points) < 2:
        raise InputError(f"fit_line needs at least 2 points, got {len(points)}")
    n = len(points)
    fits = fit_lines(np.asarray(points, dtype=np.float64), np.arange(n), np.array([n]),
                     range_std_m)
    return fits.segment(0)


def tls_rms(points: FloatArray) -> float:
    """The residual RMS of the total-least-squares line through ``(n, 2)`` points, from the
    smaller eigenvalue of their 2x2 scatter in closed form (``rms = sqrt(lambda_min / n)``):
    :func:`fit_line`'s ``rms_m`` without the rest of the fit."""
    centred = points - points.mean(axis=0)
    sxx = float(centred[:, 0] @ centred[:, 0])
    syy = float(centred[:, 1] @ centred[:, 1])
    sxy = float(centred[:, 0] @ centred[:, 1])
    half_trace = 0.5 * (sxx + syy)
    lam = half_trace - math.sqrt(max(0.25 * (sxx - syy) ** 2 + sxy * sxy, 0.0))
    return math.sqrt(max(lam, 0.0) / len(points))

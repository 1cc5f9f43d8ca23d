"""Total-least-squares line fits with their first-order covariance, many at once.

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

:func:`fit_lines` fits all the pieces of a scan together: the sums over points are array
operations over every piece at once, the few numbers of each piece plain arithmetic (a scan has
a handful of pieces of a few dozen points, where the cost of a fit is the calls, not the sums).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import accumulate

import numpy as np

from twinslam.frontend.errors import InputError
from twinslam.frontend.types import FloatArray, IntArray

#: A piece of a scan: ``(start, end)`` spans of its point arrays, taken one after another.
Piece = Sequence[tuple[int, int]]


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


def gather(pieces: Sequence[Piece]) -> tuple[IntArray, list[int]]:
    """The point indices of all pieces, one piece after another, and each piece's size (a
    point in two of a piece's spans counts twice)."""
    spans = [span for piece in pieces for span in piece]
    lengths = [b - a for a, b in spans]
    # span k (from a_k) fills index[o_k : o_k + length_k] with arange(o_k, ...) + a_k - o_k
    shift = [a - o for (a, _), o in zip(spans, accumulate([0, *lengths[:-1]]), strict=True)]
    index = np.arange(sum(lengths), dtype=np.int64) + np.repeat(shift, lengths)
    return index, [sum(b - a for a, b in piece) for piece in pieces]


def fit_lines(
    x: FloatArray,
    y: FloatArray,
    pieces: Sequence[Piece],
    range_std_m: float = 0.0,
    *,
    min_length_m: float = 0.0,
    max_rms_m: float = math.inf,
) -> list[LineSegment]:
    """Total-least-squares lines (module docstring) through the pieces of the points
    ``(x, y)``, each of at least 2 points; ``range_std_m`` is the floor of the residual
    standard deviation.  Lines shorter than ``min_length_m`` or with a residual RMS above
    ``max_rms_m`` are left out; the others come in the order of ``pieces``."""
    if not pieces:
        return []
    index, sizes = gather(pieces)
    if min(sizes) < 2:
        raise InputError(f"fit_lines needs at least 2 points a line, got {min(sizes)}")
    starts = list(accumulate([0, *sizes[:-1]]))
    n = np.array(sizes, dtype=np.float64)
    xs, ys = x[index], y[index]
    mx = np.add.reduceat(xs, starts) / n
    my = np.add.reduceat(ys, starts) / n
    cx = xs - np.repeat(mx, sizes)
    cy = ys - np.repeat(my, sizes)
    sxx = np.add.reduceat(cx * cx, starts).tolist()
    syy = np.add.reduceat(cy * cy, starts).tolist()
    sxy = np.add.reduceat(cx * cy, starts).tolist()
    centroids = list(zip(mx.tolist(), my.tolist(), strict=True))
    normals: list[tuple[float, float]] = []
    for (ox, oy), a, b, c in zip(centroids, sxx, sxy, syy, strict=True):
        major = 0.5 * math.atan2(2.0 * b, a - c)
        nx, ny = -math.sin(major), math.cos(major)
        normals.append((-nx, -ny) if nx * ox + ny * oy < 0 else (nx, ny))
    normal = np.array(normals)
    rnx, rny = np.repeat(normal[:, 0], sizes), np.repeat(normal[:, 1], sizes)
    t = cy * rnx - cx * rny  # along the line, direction (-n_y, n_x)
    r = cx * rnx + cy * rny  # across it
    ssr = np.add.reduceat(r * r, starts).tolist()
    s_tt = np.add.reduceat(t * t, starts).tolist()
    t_lo = np.minimum.reduceat(t, starts).tolist()
    t_hi = np.maximum.reduceat(t, starts).tolist()
    out: list[LineSegment] = []
    for k, ((ox, oy), (nx, ny), size) in enumerate(zip(centroids, normals, sizes, strict=True)):
        dx, dy = -ny, nx
        ends = ((ox + t_lo[k] * dx, oy + t_lo[k] * dy), (ox + t_hi[k] * dx, oy + t_hi[k] * dy))
        rms = math.sqrt(ssr[k] / size)
        length = math.hypot(ends[1][0] - ends[0][0], ends[1][1] - ends[0][1])
        if not (length >= min_length_m and rms <= max_rms_m):
            continue
        s2 = max(ssr[k] / max(size - 2, 1), range_std_m**2)
        phi_var = s2 / s_tt[k] if s_tt[k] > 0 else math.inf
        t_foot = ox * dx + oy * dy
        out.append(LineSegment(
            rho_m=nx * ox + ny * oy,
            phi_rad=math.atan2(ny, nx),
            rho_var=s2 / size + t_foot * t_foot * phi_var,
            phi_var=phi_var,
            endpoints=np.array(ends),
            n_points=size,
            rms_m=rms,
            rho_phi_cov=t_foot * phi_var if math.isfinite(phi_var) else 0.0,
        ))
    return out


def fit_line(points: FloatArray, range_std_m: float = 0.0) -> LineSegment:
    """Total-least-squares line through ``(n, 2)`` points (:func:`fit_lines` of one piece)."""
    if len(points) < 2:
        raise InputError(f"fit_line needs at least 2 points, got {len(points)}")
    p = np.asarray(points, dtype=np.float64)
    return fit_lines(p[:, 0], p[:, 1], [[(0, len(p))]], range_std_m)[0]


def tls_rms(x: FloatArray, y: FloatArray) -> float:
    """The residual RMS of the total-least-squares line through the points ``(x, y)``, from
    the smaller eigenvalue of their 2x2 scatter in closed form (``rms = sqrt(lambda_min /
    n)``): :func:`fit_lines`' ``rms_m`` without the rest of the fit."""
    n = len(x)
    cx, cy = x - x.sum() / n, y - y.sum() / n
    sxx, syy, sxy = float(cx @ cx), float(cy @ cy), float(cx @ cy)
    half_trace = 0.5 * (sxx + syy)
    lam = half_trace - math.sqrt(max(0.25 * (sxx - syy) ** 2 + sxy * sxy, 0.0))
    return math.sqrt(max(lam, 0.0) / n)

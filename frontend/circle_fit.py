"""Circle fitting of lidar clusters, batched over the clusters of one scan.

:func:`fit_circles` is the "hyperaccurate" algebraic fit of Al-Sharadqah & Chernov, "Error
analysis for circle fitting algorithms", Electronic Journal of Statistics 3 (2009) 886-911,
section 7, solved by SVD as the authors recommend; :func:`refine_fixed_radius` the geometric
least-squares centre of a circle of given radius (Gauss-Newton); :func:`center_covariances` the
first-order covariance of that centre under the beam noise model.  Clusters are contiguous runs
of ``points`` with lengths ``sizes``.  Hand-written: scipy and the robotics libraries fit one
circle at a time; the detector needs every cluster of a scan in one vectorised pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinslam.frontend.types import FloatArray, IntArray

#: Relative size of the smallest singular value of ``[Z X Y 1]`` below which the points lie on a
#: circle to machine precision and the Hyper eigenproblem is skipped (Al-Sharadqah & Chernov).
_EXACT_FIT_RATIO = 1e-12
#: Gauss-Newton iterations of the fixed-radius refinement (it converges in 3-4 from the start).
_REFINE_ITERATIONS = 6


def empty_float(*shape: int) -> FloatArray:
    return np.zeros((0, *shape), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class CircleFits:
    """Batched circle fits: ``centers (K, 2)``, ``radii (K,)`` (NaN where degenerate)."""

    centers: FloatArray
    radii: FloatArray


def offsets_of(sizes: IntArray) -> IntArray:
    out: IntArray = np.concatenate(([0], np.cumsum(sizes)[:-1])).astype(np.int64)
    return out


def sums(values: FloatArray, offsets: IntArray) -> FloatArray:
    """Per-cluster sums over axis 0 of contiguous clusters starting at ``offsets``."""
    out: FloatArray = np.add.reduceat(values, offsets, axis=0)
    return out


def fit_circles(points: FloatArray, sizes: IntArray) -> CircleFits:
    """Hyper circle fits (Al-Sharadqah & Chernov 2009, solved by SVD; see the module docstring)
    of consecutive clusters: cluster ``k`` is the next ``sizes[k]`` rows of ``points (P, 2)``.

    All clusters are solved in one batched SVD.  A cluster with no finite circle (collinear
    points) gets a NaN centre and radius.
    """
    k_count = len(sizes)
    if k_count == 0:
        return CircleFits(empty_float(2), empty_float())
    sizes = np.asarray(sizes, dtype=np.int64)
    offsets = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    owner = np.repeat(np.arange(k_count), sizes)
    pos = np.arange(len(owner)) - offsets[owner]
    counts = sizes.astype(np.float64)
    means = (
        np.stack(
            [np.bincount(owner, points[:, 0], k_count), np.bincount(owner, points[:, 1], k_count)],
            axis=1,
        )
        / counts[:, None]
    )
    xy = points - means[owner]
    z = xy[:, 0] ** 2 + xy[:, 1] ** 2
    design = np.zeros((k_count, max(int(sizes.max()), 4), 4))  # zero rows: S, V unchanged
    design[owner, pos, 0] = z
    design[owner, pos, 1] = xy[:, 0]
    design[owner, pos, 2] = xy[:, 1]
    design[owner, pos, 3] = 1.0
    _, s, vt = np.linalg.svd(design, full_matrices=False)  # s (K, 4) descending, vt (K, 4, 4)
    coeffs = vt[:, 3, :].copy()  # exact data: the null vector of [Z X Y 1]
    general = s[:, 3] > _EXACT_FIT_RATIO * s[:, 0]
    if general.any():
        v = np.swapaxes(vt[general], 1, 2)  # columns are right-singular vectors
        sg = s[general]
        vt_g = vt[general]
        w = (v * sg[:, None, :]) @ vt_g
        w_inv = (v / sg[:, None, :]) @ vt_g
        z_mean = np.bincount(owner, z, k_count)[general] / counts[general]
        # Hyper constraint N; mean(X) = mean(Y) = 0 after centring.  N^-1 in closed form:
        # N = [[8 zm, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0], [2, 0, 0, 0]].
        n_inv = np.zeros((len(sg), 4, 4))
        n_inv[:, 0, 3] = n_inv[:, 3, 0] = 0.5
        n_inv[:, 1, 1] = n_inv[:, 2, 2] = 1.0
        n_inv[:, 3, 3] = -2.0 * z_mean
        sym = w @ n_inv @ w
        sym = 0.5 * (sym + np.swapaxes(sym, 1, 2))
        evals, evecs = np.linalg.eigh(sym)
        # N is indefinite, so one eigenvalue is negative: take the smallest positive one.
        pick = np.argmin(np.where(evals > 0, evals, np.inf), axis=1)
        b = np.take_along_axis(evecs, pick[:, None, None], axis=2)[:, :, 0]
        coeffs[general] = np.einsum("kij,kj->ki", w_inv, b)
    a0, a1, a2, a3 = coeffs[:, 0], coeffs[:, 1], coeffs[:, 2], coeffs[:, 3]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        centers = np.stack([-a1 / (2.0 * a0), -a2 / (2.0 * a0)], axis=1) + means
        radius = np.sqrt(a1 * a1 + a2 * a2 - 4.0 * a0 * a3) / (2.0 * np.abs(a0))
    bad = ~(np.isfinite(radius) & np.all(np.isfinite(centers), axis=1))
    centers[bad] = np.nan
    radius = np.where(bad, np.nan, radius)
    return CircleFits(centers, radius)


def refine_fixed_radius(
    points: FloatArray,
    sizes: IntArray,
    radius_m: float | FloatArray,
    start: FloatArray,
    *,
    half_angle_rad: FloatArray | None = None,
    iterations: int = _REFINE_ITERATIONS,
) -> tuple[FloatArray, FloatArray]:
    """Centres ``(K, 2)`` and radii ``(K,)`` of least-squares circles of a given radius.

    Minimises ``sum_i (|p_i - c| - R)^2`` per cluster by Gauss-Newton from ``start``: with unit
    normals ``u_i = (p_i - c) / |p_i - c|`` the Jacobian rows are ``-u_i^T`` and the step is
    ``c += (sum u u^T)^-1 sum u_i d_i``.  ``R`` is ``radius_m`` (one for all clusters or one per
    cluster), or, with ``half_angle_rad`` given, ``R = |c| sin(half_angle)`` re-evaluated before
    every step (the radius of a cylinder that subtends ``2 half_angle`` from the origin), so
    the centre and the width radius converge together.  Written here rather than with
    ``scipy.optimize.least_squares`` so that all clusters of a scan iterate together: one scipy
    call per cluster costs about a millisecond, the whole scan's budget.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    k_count = len(sizes)
    if k_count == 0:
        return empty_float(2), empty_float()
    offsets = offsets_of(sizes)
    owner = np.repeat(np.arange(k_count), sizes)
    c = np.array(start, dtype=np.float64, copy=True)
    radius = np.array(np.broadcast_to(np.asarray(radius_m, dtype=np.float64), (k_count,)))
    sin_half = None if half_angle_rad is None else np.sin(half_angle_rad)
    x, y = points[:, 0], points[:, 1]
    for _ in range(iterations):
        if sin_half is not None:
            radius = np.hypot(c[:, 0], c[:, 1]) * sin_half
        dx = x - c[owner, 0]
        dy = y - c[owner, 1]
        dist = np.maximum(np.hypot(dx, dy), 1e-12)
        ux, uy = dx / dist, dy / dist
        res = dist - radius[owner]
        sums = np.add.reduceat(
            np.stack([ux * ux, ux * uy, uy * uy, ux * res, uy * res], axis=1), offsets, axis=0
        )
        a, b, d, gx, gy = sums.T
        det = a * d - b * b
        ok = np.abs(det) > 1e-18
        safe = np.where(ok, det, 1.0)
        c[:, 0] += np.where(ok, (d * gx - b * gy) / safe, 0.0)
        c[:, 1] += np.where(ok, (a * gy - b * gx) / safe, 0.0)
    if sin_half is not None:
        radius = np.hypot(c[:, 0], c[:, 1]) * sin_half
    return c, radius


def center_covariances(
    points: FloatArray,
    sizes: IntArray,
    centers: FloatArray,
    radii: FloatArray,
    ray_dirs: FloatArray,
    ranges_m: FloatArray,
    *,
    range_std_m: float,
    beam_angle_std_rad: float,
    fixed_radius: bool,
) -> FloatArray:
    """First-order covariances ``(K, 2, 2)`` [m^2] of fitted circle centres, in the points' frame.

    Model: point ``i`` is the true surface point moved by ``e_i`` along its beam direction
    ``b_i`` (range noise, std ``range_std_m``) and by ``r_i f_i`` across it (beam direction
    jitter, std ``beam_angle_std_rad``).  Only the component of that error along the circle's
    unit normal ``u_i`` moves the fit, so the geometric residual ``d_i = |p_i - c| - R`` has
    variance ``v_i = range_std^2 (u_i . b_i)^2 + (r_i beam_angle_std)^2 (u_i . t_i)^2`` with
    ``t_i`` perpendicular to ``b_i``.  To first order in the noise the Hyper fit has the
    covariance of the unweighted geometric fit (Al-Sharadqah & Chernov 2009, section 4: the
    algebraic fits share the leading term), which with Jacobian rows ``J_i = -[u_i^T, 1]`` of
    ``theta = (c_x, c_y, R)`` (``J_i = -u_i^T`` when the radius is fixed) is the sandwich
    ``Cov = (J^T J)^-1 J^T diag(v) J (J^T J)^-1``; it equals the KCR lower bound when all ``v_i``
    are equal.  The centre block is returned.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    if len(sizes) == 0:
        return empty_float(2, 2)
    offsets = offsets_of(sizes)
    owner = np.repeat(np.arange(len(sizes)), sizes)
    diff = points - centers[owner]
    u = diff / np.maximum(np.hypot(diff[:, 0], diff[:, 1]), 1e-12)[:, None]
    tang = np.column_stack([-ray_dirs[:, 1], ray_dirs[:, 0]])
    var = (range_std_m * np.sum(u * ray_dirs, axis=1)) ** 2 + (
        ranges_m * beam_angle_std_rad * np.sum(u * tang, axis=1)
    ) ** 2
    jac = -u if fixed_radius else -np.column_stack([u, np.ones(len(u))])
    outer = jac[:, :, None] * jac[:, None, :]
    jtj = sums(outer, offsets)
    meat = sums(outer * var[:, None, None], offsets)
    inv = np.linalg.pinv(jtj, hermitian=True)
    cov = (inv @ meat @ inv)[:, :2, :2]
    out: FloatArray = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return out

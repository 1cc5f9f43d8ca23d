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
#: Added to the diagonal of a Gauss-Newton system [1/m^2] so that a degenerate cluster gives
#: no singular solve (negligible beside the information of any real cluster, >= 1e4).
_RIDGE = 1e-9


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
    tangential_var: FloatArray | None = None,
    iterations: int = _REFINE_ITERATIONS,
) -> tuple[FloatArray, FloatArray]:
    """Centres ``(K, 2)`` and radii ``(K,)`` of least-squares circles of a given radius.

    Minimises ``sum_i (|p_i - c| - R)^2`` per cluster by Gauss-Newton from ``start``: with unit
    normals ``u_i = (p_i - c) / |p_i - c|`` the Jacobian rows are ``-u_i^T`` and the step is
    ``c += (sum u u^T)^-1 sum u_i d_i``.  ``R`` is ``radius_m`` (one for all clusters or one per
    cluster), or, with ``half_angle_rad`` given, ``R = |c| sin(half_angle)`` re-evaluated before
    every step (the radius of a cylinder that subtends ``2 half_angle`` from the origin), so
    the centre and the width radius converge together.  With ``tangential_var`` (per point, the
    variance of its noise across the circle's normal, :func:`tangential_variances`) each
    residual is taken less its second-order mean ``tangential_var / (2 R)``
    (:func:`second_order_offsets`), so that the centre is unbiased to second order in the noise.
    Written here rather than with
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
        if tangential_var is not None:
            res = res - second_order_offsets(tangential_var, radius[owner])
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


def normal_variances(
    normals: FloatArray,
    ray_dirs: FloatArray,
    ranges_m: FloatArray,
    *,
    range_std_m: float,
    beam_angle_std_rad: float,
) -> FloatArray:
    """Variance [m^2] of each point's geometric residual under the beam noise model of
    :func:`center_covariances`: ``range_std^2 (u . b)^2 + (r beam_angle_std)^2 (u . t)^2``."""
    tang = np.column_stack([-ray_dirs[:, 1], ray_dirs[:, 0]])
    out: FloatArray = (range_std_m * np.sum(normals * ray_dirs, axis=1)) ** 2 + (
        ranges_m * beam_angle_std_rad * np.sum(normals * tang, axis=1)
    ) ** 2
    return out


def tangential_variances(
    normals: FloatArray,
    ray_dirs: FloatArray,
    ranges_m: FloatArray,
    *,
    range_std_m: float,
    beam_angle_std_rad: float,
) -> FloatArray:
    """Variance [m^2] of each point's noise across the circle's normal ``u``, under the beam
    model of :func:`center_covariances`: ``range_std^2 (1 - (u . b)^2) + (r beam_angle_std)^2
    (u . b)^2``."""
    along = np.sum(normals * ray_dirs, axis=1) ** 2
    out: FloatArray = range_std_m**2 * (1.0 - along) + (ranges_m * beam_angle_std_rad) ** 2 * along
    return out


def second_order_offsets(tangential_var: FloatArray, radius_m: FloatArray) -> FloatArray:
    """Mean [m] of the geometric residual ``|p - c| - R`` of a noisy point of the true circle.

    A point moved by ``e_n`` along the normal and ``e_t`` across it lies at
    ``sqrt((R + e_n)^2 + e_t^2) ~ R + e_n + e_t^2 / (2 R)`` from the centre, so its residual has
    the mean ``var(e_t) / (2 R)``: noisy points look outside the circle, and a fit that ignores
    this moves the centre towards the sensor (or, with a free radius, overestimates ``R`` by
    ``sigma^2 / (2 R)``: Chernov, *Circular and Linear Regression*, 2010, sec. 6.10).
    """
    out: FloatArray = tangential_var / (2.0 * np.maximum(radius_m, 1e-6))
    return out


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
    var = normal_variances(
        u, ray_dirs, ranges_m, range_std_m=range_std_m, beam_angle_std_rad=beam_angle_std_rad
    )
    jac = -u if fixed_radius else -np.column_stack([u, np.ones(len(u))])
    outer = jac[:, :, None] * jac[:, None, :]
    jtj = sums(outer, offsets)
    meat = sums(outer * var[:, None, None], offsets)
    inv = np.linalg.pinv(jtj, hermitian=True)
    cov = (inv @ meat @ inv)[:, :2, :2]
    out: FloatArray = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return out


def refine_with_radius_prior(
    points: FloatArray,
    sizes: IntArray,
    start: FloatArray,
    start_radius: FloatArray,
    point_var: FloatArray,
    sin_half: FloatArray,
    prior_var: FloatArray,
    *,
    tangential_var: FloatArray | None = None,
    iterations: int = _REFINE_ITERATIONS,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres ``(K, 2)``, radii ``(K,)`` and covariances ``(K, 3, 3)`` of ``(c_x, c_y, R)``
    fitted to the points with a prior on the radius from the angle the cluster subtends.

    Minimises, per cluster, ``sum_i d_i^2 / v_i + (R - |c| sin(h))^2 / s^2`` by Gauss-Newton
    from ``(start, start_radius)``: ``d_i = |p_i - c| - R`` are the geometric residuals with
    variances ``v_i = point_var`` (the beam noise along the circle's normal, as in
    :func:`center_covariances`), and ``R = |c| sin(h)`` with variance ``s^2 = prior_var`` is the
    radius of a cylinder that subtends ``2 h`` from the origin.  Rows of the Jacobian are
    ``-[u_i^T, 1] / sqrt(v_i)`` for the points (``u_i`` the unit normal) and
    ``[-sin(h) c^T / |c|, 1] / s`` for the prior.  The width alone fixes the radius to within a
    beam whatever the points say; the points' depth profile (the edge beams graze the cylinder,
    and how far behind the front they hit depends on ``R``) refines it where it is informative,
    so that the radius is not the quantised width's.  ``tangential_var`` corrects the residuals'
    second-order mean as in :func:`refine_fixed_radius`.  The covariance is the inverse of the
    Gauss-Newton information ``J^T J`` at the solution (weighted least squares: Bjorck,
    *Numerical Methods for Least Squares Problems*, 1996, sec. 1.1).
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    k_count = len(sizes)
    if k_count == 0:
        return empty_float(2), empty_float(), empty_float(3, 3)
    offsets = offsets_of(sizes)
    owner = np.repeat(np.arange(k_count), sizes)
    theta = np.column_stack([start, start_radius]).astype(np.float64)
    w_pts = 1.0 / np.maximum(point_var, 1e-18)
    w_prior = 1.0 / np.maximum(prior_var, 1e-18)
    x, y = points[:, 0], points[:, 1]
    info = np.zeros((k_count, 3, 3))
    for it in range(iterations + 1):
        dx = x - theta[owner, 0]
        dy = y - theta[owner, 1]
        dist = np.maximum(np.hypot(dx, dy), 1e-12)
        jac = -np.column_stack([dx / dist, dy / dist, np.ones(len(dx))])
        res = dist - theta[owner, 2]
        if tangential_var is not None:
            res = res - second_order_offsets(tangential_var, theta[owner, 2])
        norm_c = np.maximum(np.hypot(theta[:, 0], theta[:, 1]), 1e-12)
        jp = np.column_stack(
            [-sin_half * theta[:, 0] / norm_c, -sin_half * theta[:, 1] / norm_c, np.ones(k_count)]
        )
        rp = theta[:, 2] - norm_c * sin_half
        info = sums(jac[:, :, None] * jac[:, None, :] * w_pts[:, None, None], offsets)
        info += jp[:, :, None] * jp[:, None, :] * w_prior[:, None, None]
        if it == iterations:
            break
        grad = sums(jac * (res * w_pts)[:, None], offsets) + jp * (rp * w_prior)[:, None]
        step = np.linalg.solve(info + _RIDGE * np.eye(3), -grad[:, :, None])[:, :, 0]
        theta += step
    cov = np.asarray(np.linalg.inv(info), dtype=np.float64)
    sym: FloatArray = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return theta[:, :2].copy(), theta[:, 2].copy(), sym

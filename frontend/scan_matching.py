"""Scan-matching odometry: the lidar's motion from its own scans (point-to-line ICP).

Each scan's points ``p_i`` (lidar frame) are registered to a *keyframe* scan by Gauss-Newton on
the point-to-line error (Censi, "An ICP variant using a point-to-line metric", ICRA 2008)::

    r_i = n_j . (R(theta) p_i + t - q_j)

with ``q_j`` the keyframe point nearest to the moved ``p_i`` (scipy's ``cKDTree``) and ``n_j``
the normal of the keyframe's local line through ``q_j`` (the eigenvector of the smallest
eigenvalue of its neighbours' 2x2 covariance; points whose neighbourhood is not line-like are
not used as targets).  Residuals are Huber-weighted.  The Jacobian row is
``[n_x, n_y, n . R'(theta) p_i]``; ``H = J^T W J``.  The match's covariance is
``sigma^2 H^-1`` (``sigma^2`` the weighted residual variance, at least the range noise), floored
per component (:class:`ScanMatchConfig`), in the keyframe's frame: the frame of ``[dx, dy,
dtheta]`` of the increment, as :class:`~twinslam.frontend.types.OdometryStep` states it.

Matching against a keyframe until the lidar has moved ``keyframe_distance_m`` or turned
``keyframe_rotation_rad`` keeps the scan-to-scan errors from adding up at every scan; drift
comes only from keyframe changes.

A failed or degenerate match is never a silent jump: fewer than ``min_points`` points, fewer
than ``min_inlier_fraction`` of them matched, no convergence, or a Hessian whose translation
block is ill-conditioned (a corridor, a featureless room: ``lambda_min / lambda_max <
min_conditioning``) marks the increment as failed; it then keeps the constant-velocity
prediction and gets ``failed_std`` as its standard deviation, and the keyframe restarts at the
scan.  :attr:`ScanOdometry.failures` counts them.

Why this ICP and not a library: ``bench/bench_scan_libraries.py`` ran it, small_gicp's GICP
(the planar points lifted to three layers so that walls are surfaces, matched to the same
keyframes) and kiss-icp (its own local map) on the simulator's 360-beam scans with 1 cm noise,
``landmark_field`` for 80 s, seeds 0, 1 and 3: final position error 0.11, 0.04, 0.24 % of the
distance at 3.1-3.8 ms per scan here; 0.15, 0.09, 0.04 % at 5.8-6.2 ms for small_gicp;
0.18, 0.31, 0.33 % at 3.3-3.9 ms for kiss-icp (two cores shared with other work).  The
accuracy is alike; this one is the fastest, needs no dependency beyond scipy, and its 3x3
planar Hessian is the covariance both back ends weigh, where the libraries estimate a 6-DoF
pose whose roll, pitch and height a planar scan does not constrain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from twinslam.frontend.checks import require_fraction, require_positive
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import FloatArray, ScanSample


@dataclass(frozen=True, slots=True)
class ScanMatchConfig:
    """Parameters of scan-matching odometry (module docstring); distances [m], angles [rad].

    ``range_std_m`` is the lidar's range noise (the floor of the residual standard deviation);
    ``position_floor_m`` and ``heading_floor_rad`` floor each match's standard deviations.
    """

    max_iterations: int = 50
    tolerance: float = 1e-5
    max_correspondence_m: float = 0.3
    huber_m: float = 0.03
    neighbours: int = 5
    line_ratio: float = 0.1
    keyframe_distance_m: float = 0.3
    keyframe_rotation_rad: float = 0.3
    min_points: int = 30
    min_inlier_fraction: float = 0.3
    min_conditioning: float = 0.01
    range_std_m: float = 0.01
    position_floor_m: float = 0.002
    heading_floor_rad: float = 0.002
    failed_std: tuple[float, float, float] = (0.1, 0.1, 0.1)

    def __post_init__(self) -> None:
        require_positive(
            "scan_matching",
            max_correspondence_m=self.max_correspondence_m,
            huber_m=self.huber_m,
            keyframe_distance_m=self.keyframe_distance_m,
            keyframe_rotation_rad=self.keyframe_rotation_rad,
            range_std_m=self.range_std_m,
            position_floor_m=self.position_floor_m,
            heading_floor_rad=self.heading_floor_rad,
            max_iterations=self.max_iterations,
            tolerance=self.tolerance,
            min_points=self.min_points,
            neighbours=self.neighbours - 2,
        )
        require_fraction(
            "scan_matching",
            min_inlier_fraction=self.min_inlier_fraction,
            min_conditioning=self.min_conditioning,
            line_ratio=self.line_ratio,
        )
        x, y, theta = self.failed_std
        require_positive("scan_matching.failed_std", x=x, y=y, theta=theta)


def scan_points(scan: ScanSample) -> FloatArray:
    """The valid returns of a scan as ``(n, 2)`` points in the lidar frame."""
    r = scan.ranges
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max) & (r > 0)
    a = scan.angles()[ok]
    pts: FloatArray = np.column_stack((r[ok] * np.cos(a), r[ok] * np.sin(a)))
    return pts


@dataclass(frozen=True, slots=True)
class Reference:
    """A keyframe: its line-like points, their normals, and the KD tree over them."""

    points: FloatArray
    normals: FloatArray
    tree: cKDTree

    @staticmethod
    def of(points: FloatArray, config: ScanMatchConfig) -> Reference:
        k = min(config.neighbours, len(points))
        tree = cKDTree(points)
        _, idx = tree.query(points, k=k)
        nb = points[np.atleast_2d(idx)]  # (n, k, 2)
        d = nb - nb.mean(axis=1, keepdims=True)
        cxx, cyy = (d[..., 0] ** 2).mean(axis=1), (d[..., 1] ** 2).mean(axis=1)
        cxy = (d[..., 0] * d[..., 1]).mean(axis=1)
        phi = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)  # direction of the line
        half_tr, det = 0.5 * (cxx + cyy), cxx * cyy - cxy * cxy
        root = np.sqrt(np.maximum(half_tr**2 - det, 0.0))
        small, large = half_tr - root, half_tr + root
        line = small <= config.line_ratio * np.maximum(large, 1e-12)
        normals = np.column_stack((-np.sin(phi), np.cos(phi)))
        keep = points[line]
        return Reference(keep, normals[line], cKDTree(keep) if len(keep) else tree)


@dataclass(frozen=True, slots=True)
class Match:
    """One registration: ``pose`` = ``T_ref_scan``, its covariance, and whether it holds."""

    pose: Pose2
    cov: FloatArray
    ok: bool
    reason: str
    inlier_fraction: float
    iterations: int


def register(points: FloatArray, ref: Reference, init: Pose2, config: ScanMatchConfig) -> Match:
    """Point-to-line Gauss-Newton of ``points`` onto ``ref`` from ``init`` (module docstring)."""
    x, y, th = init.x, init.y, init.theta
    n = len(points)
    fail_cov = np.diag(np.square(config.failed_std))
    if n < config.min_points or len(ref.points) < config.min_points:
        return Match(init, fail_cov, False, "too few points", 0.0, 0)
    h = np.zeros((3, 3))
    r = w = np.zeros(0)
    used = 0
    converged = False
    it = 0
    previous: FloatArray | None = None
    recent: list[float] = []
    for it in range(1, config.max_iterations + 1):  # noqa: B007 (iterations reported)
        c, s = math.cos(th), math.sin(th)
        px, py = points[:, 0], points[:, 1]
        mx, my = c * px - s * py + x, s * px + c * py + y
        dist, idx = ref.tree.query(
            np.column_stack((mx, my)), distance_upper_bound=config.max_correspondence_m
        )
        hit = np.isfinite(dist)
        used = int(np.count_nonzero(hit))
        if used < config.min_points:
            break
        j = idx[hit]
        nx, ny = ref.normals[j, 0], ref.normals[j, 1]
        q = ref.points[j]
        r = nx * (mx[hit] - q[:, 0]) + ny * (my[hit] - q[:, 1])
        dpx, dpy = -s * px[hit] - c * py[hit], c * px[hit] - s * py[hit]
        jac = np.column_stack((nx, ny, nx * dpx + ny * dpy))
        a = np.abs(r)
        w = np.where(a <= config.huber_m, 1.0, config.huber_m / np.maximum(a, 1e-12))
        h = (jac * w[:, None]).T @ jac
        g = (jac * w[:, None]).T @ r
        try:
            delta = -np.linalg.solve(h, g)
        except np.linalg.LinAlgError:
            break
        x, y, th = x + delta[0], y + delta[1], th + delta[2]
        step = max(math.hypot(delta[0], delta[1]), abs(delta[2]))
        if step < config.tolerance:
            converged = True
            break
        # a two-cycle: the nearest neighbours of a few points switch back and forth between two
        # sets, and the steps alternate in sign; the solution is between the two poses
        if (
            previous is not None
            and step < 100 * config.tolerance
            and float(np.abs(delta + previous).max()) < 0.1 * step
        ):
            x, y, th = x - delta[0] / 2, y - delta[1] / 2, th - delta[2] / 2
            converged = True
            break
        previous = delta
        recent = [*recent[-4:], step]
        # a longer cycle whose steps all stay below a millimetre: converged to that amplitude
        if len(recent) == 5 and max(recent) < 100 * config.tolerance:
            converged = True
            break
    pose = Pose2(x, y, th)
    fraction = used / n
    if not converged:
        return Match(init, fail_cov, False, "no convergence", fraction, it)
    if fraction < config.min_inlier_fraction:
        return Match(init, fail_cov, False, "too few matched points", fraction, it)
    ev = np.linalg.eigvalsh(h[:2, :2])
    if ev[0] < config.min_conditioning * ev[-1]:
        return Match(init, fail_cov, False, "degenerate geometry", fraction, it)
    dof = max(len(r) - 3, 1)
    sigma2 = max(float(np.sum(w * r * r)) / dof, config.range_std_m**2)
    cov = sigma2 * np.linalg.inv(h)
    floor = np.array([config.position_floor_m, config.position_floor_m, config.heading_floor_rad])
    cov = cov + np.diag(floor**2)
    return Match(pose, 0.5 * (cov + cov.T), True, "", fraction, it)


@dataclass(slots=True)
class ScanOdometry:
    """Streams scans into lidar increments ``T_L(k-1)_L(k)`` with covariances (keyframed)."""

    config: ScanMatchConfig = field(default_factory=ScanMatchConfig)
    failures: dict[str, int] = field(default_factory=dict)
    _ref: Reference | None = None
    _key_to_last: Pose2 = field(default_factory=Pose2.identity)
    _last_increment: Pose2 = field(default_factory=Pose2.identity)

    def step(self, scan: ScanSample) -> tuple[Pose2, FloatArray, bool] | None:
        """The increment from the previous scan to ``scan`` (``None`` for the first), its
        covariance in the previous scan's frame, and whether the match held."""
        points = scan_points(scan)
        if self._ref is None:
            self._restart(points)
            return None
        guess = self._key_to_last @ self._last_increment
        match = register(points, self._ref, guess, self.config)
        if match.ok:
            increment = self._key_to_last.inverse() @ match.pose
            c, s = math.cos(self._key_to_last.theta), math.sin(self._key_to_last.theta)
            rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
            cov = rot @ match.cov @ rot.T
            self._key_to_last = match.pose
            self._last_increment = increment
            moved = match.pose
            if (
                math.hypot(moved.x, moved.y) > self.config.keyframe_distance_m
                or abs(moved.theta) > self.config.keyframe_rotation_rad
            ):
                self._restart(points)
            return increment, cov, True
        self.failures[match.reason] = self.failures.get(match.reason, 0) + 1
        increment = self._last_increment
        self._restart(points)
        return increment, match.cov, False

    def _restart(self, points: FloatArray) -> None:
        self._ref = Reference.of(points, self.config) if len(points) >= 3 else None
        self._key_to_last = Pose2.identity()
        if self._ref is None:
            self._ref = Reference(np.zeros((0, 2)), np.zeros((0, 2)), cKDTree(np.zeros((1, 2))))


__all__ = ["Match", "Reference", "ScanMatchConfig", "ScanOdometry", "register", "scan_points"]

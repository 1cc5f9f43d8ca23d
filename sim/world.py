"""Geometry of the world: ray casting against cylinders and walls, and collision resolution.

Hand-written on purpose: the world is circles and a few segments, for which the closed-form
intersections below are exact and, vectorised with numpy over every beam of every scan, far
faster than a general geometry library.

Ray ``p(t) = o + t u`` (``|u| = 1``, ``t >= 0``):

- circle ``|p - c| = r``: ``t = b - sqrt(b^2 - (|o - c|^2 - r^2))`` with ``b = u . (c - o)``,
  the nearer root, valid when the discriminant is non-negative and ``t >= 0`` (an origin inside
  a circle sees its far side, ``t = b + sqrt(.)``);
- segment ``a + s (q - a)``, ``s in [0, 1]``: Cramer's rule on ``o + t u = a + s (q - a)``.

The nearest hit over all circles and segments is the range; ``inf`` where nothing is hit.
"""

from __future__ import annotations

import math

import numpy as np

from twinslam.frontend.types import FloatArray
from twinslam.sim.world_config import World

#: Numerical slack when testing "inside an obstacle" [m].
CONTACT_EPS_M = 1e-9


class WorldGeometry:
    """Arrays of one :class:`World` prepared for fast queries."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.centers: FloatArray = world.cylinders.centers()
        self.radii: FloatArray = world.cylinders.radii()
        self.segments: FloatArray = world.wall_segments()
        #: walls a disc is pushed out of, beyond the arena's rectangle (the wall rings)
        self._walls: FloatArray = world.walls.segments()
        self.bounds = world.arena.bounds
        self._cyl = [
            (float(c[0]), float(c[1]), float(r))
            for c, r in zip(self.centers, self.radii, strict=True)
        ]

    # ray casting ---------------------------------------------------------------------------
    def cast_circles(
        self, origins: FloatArray, directions: FloatArray, *, exclude: FloatArray | None = None
    ) -> FloatArray:
        """``(n, m)`` distances along each ray to each cylinder (``inf`` where missed).

        ``exclude`` is an optional ``(n, m)`` boolean mask of pairs to ignore.
        """
        n, m = len(origins), len(self.radii)
        if m == 0:
            return np.full((n, 0), np.inf)
        rel = self.centers[None, :, :] - origins[:, None, :]  # (n, m, 2)
        b = np.einsum("nmk,nk->nm", rel, directions)
        c = np.einsum("nmk,nmk->nm", rel, rel) - self.radii[None, :] ** 2
        disc = b * b - c
        hit = disc >= 0.0
        root = np.sqrt(np.where(hit, disc, 0.0))
        t = np.where(c > 0.0, b - root, b + root)  # outside: near root; inside: far root
        t = np.where(hit & (t >= 0.0), t, np.inf)
        if exclude is not None:
            t = np.where(exclude, np.inf, t)
        return t

    def cast_segments(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        """``(n, s)`` distances along each ray to each wall segment (``inf`` where missed)."""
        a = self.segments[:, 0, :]  # (s, 2)
        e = self.segments[:, 1, :] - a  # (s, 2)
        ux, uy = directions[:, 0:1], directions[:, 1:2]  # (n, 1)
        ex, ey = e[None, :, 0], e[None, :, 1]  # (1, s)
        wx = a[None, :, 0] - origins[:, 0:1]
        wy = a[None, :, 1] - origins[:, 1:2]
        # o + t u = a + s e  ->  t u - s e = w ;  det = -ux ey + uy ex
        det = uy * ex - ux * ey
        ok = np.abs(det) > 1e-15
        safe = np.where(ok, det, 1.0)
        t = (wy * ex - wx * ey) / safe
        s = (ux * wy - uy * wx) / safe
        valid = ok & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
        out: FloatArray = np.where(valid, t, np.inf)
        return out

    def cast_rays(self, origins: FloatArray, angles_rad: FloatArray) -> FloatArray:
        """Range [m] of the nearest hit of each ray ``(origins[i], angles_rad[i])`` (world
        frame); ``inf`` where a ray hits nothing."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
        ang = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
        o = np.broadcast_to(o, (len(ang), 2)) if len(o) == 1 else o
        u = np.column_stack([np.cos(ang), np.sin(ang)])
        best = self.cast_segments(o, u).min(axis=1, initial=np.inf)
        if len(self.radii):
            best = np.minimum(best, self.cast_circles(o, u).min(axis=1))
        out: FloatArray = np.asarray(best, dtype=np.float64)
        return out

    # collisions ----------------------------------------------------------------------------
    def penetration(self, x: float, y: float, radius_m: float) -> float:
        """How deep [m] a disc of ``radius_m`` at ``(x, y)`` is inside an obstacle (0: free)."""
        x0, x1, y0, y1 = self.bounds
        depth = max(0.0, x0 + radius_m - x, x - (x1 - radius_m), y0 + radius_m - y,
                    y - (y1 - radius_m))
        for cx, cy, r in self._cyl:
            d = math.hypot(x - cx, y - cy)
            depth = max(depth, radius_m + r - d)
        if len(self._walls):
            depth = max(depth, radius_m - float(np.min(self._wall_distances(x, y)[0])))
        return depth

    def _wall_distances(self, x: float, y: float) -> tuple[FloatArray, FloatArray]:
        """Distance from ``(x, y)`` to each ring wall and the nearest point on it ``(s, 2)``."""
        a = self._walls[:, 0, :]
        e = self._walls[:, 1, :] - a
        s = np.clip(((x - a[:, 0]) * e[:, 0] + (y - a[:, 1]) * e[:, 1])
                    / np.maximum((e * e).sum(axis=1), 1e-18), 0.0, 1.0)
        near = a + s[:, None] * e
        return np.hypot(x - near[:, 0], y - near[:, 1]), near

    def resolve(self, x: float, y: float, radius_m: float) -> tuple[float, float, bool]:
        """Push a disc out of the cylinders and walls; the heading is not touched.

        A disc overlapping a cylinder is moved along the line from the cylinder's centre until
        the two touch; one overlapping a wall is moved perpendicular to it.  A few passes settle
        contacts with several obstacles.  Returns ``(x, y, collided)``; the caller reverts to
        its last free pose if the result is still not free (a disc wedged into a gap narrower
        than itself).
        """
        x0, x1, y0, y1 = self.bounds
        collided = False
        for _ in range(4):
            moved = False
            for cx, cy, r in self._cyl:
                dx, dy = x - cx, y - cy
                d = math.hypot(dx, dy)
                reach = radius_m + r
                if d < reach:
                    if d < 1e-12:  # dead centre: push along +x
                        dx, dy, d = 1.0, 0.0, 1.0
                    x, y = cx + dx * reach / d, cy + dy * reach / d
                    moved = True
            nx = min(max(x, x0 + radius_m), x1 - radius_m)
            ny = min(max(y, y0 + radius_m), y1 - radius_m)
            if nx != x or ny != y:
                x, y, moved = nx, ny, True
            if len(self._walls):
                dist, near = self._wall_distances(x, y)
                for k in np.flatnonzero(dist < radius_m):  # away from the wall's nearest point
                    d = float(np.hypot(x - near[k, 0], y - near[k, 1]))
                    if d > 1e-12:
                        x = float(near[k, 0] + (x - near[k, 0]) * radius_m / d)
                        y = float(near[k, 1] + (y - near[k, 1]) * radius_m / d)
                        moved = True
            collided = collided or moved
            if not moved:
                break
        return x, y, collided

    def is_free(self, x: float, y: float, radius_m: float) -> bool:
        return self.penetration(x, y, radius_m) <= CONTACT_EPS_M

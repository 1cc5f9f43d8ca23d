"""The true corners and door edges of a world, derived from its walls.

A wall vertex is a landmark of the kind the front end reads off a scan
(:mod:`twinslam.frontend.corners`): a **corner** where the free space inside it is narrower than
a half plane (a concave vertex, interior angle below 180 degrees as seen from free space) and a
**door edge** where it is wider (a convex vertex: a door jamb, an alcove's mouth, the outside of
a corner).  For a ring traversed with signed area ``A`` and consecutive vertices ``a, b, c``,
the turn ``z = (b - a) x (c - b)`` has the sign of ``A`` at a vertex convex towards the ring's
inside; the outer ring has free space inside (that vertex is a corner), a block outside (that
vertex is a door edge).  Vertices where the walls go straight on are no landmarks.  Without
rings, the arena's four inside corners are the corners.
"""

from __future__ import annotations

import numpy as np

from twinslam.frontend.landmarks import LandmarkKind, TrueLandmarks
from twinslam.frontend.types import FloatArray
from twinslam.sim.world_config import World

#: Ids of wall features start here, apart from the cylinders' ids.
FIRST_FEATURE_ID = 10_000

#: A turn smaller than this (in the cross product of unit directions) is going straight on.
_STRAIGHT = 1e-9


def _ring_features(vertices: FloatArray, free_inside: bool) -> list[tuple[FloatArray, int]]:
    x, y = vertices[:, 0], vertices[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    out: list[tuple[FloatArray, int]] = []
    k = len(vertices)
    for i in range(k):
        a, b, c = vertices[i - 1], vertices[i], vertices[(i + 1) % k]
        u, v = b - a, c - b
        nu, nv = float(np.hypot(*u)), float(np.hypot(*v))
        if nu == 0.0 or nv == 0.0:
            continue
        z = float(u[0] * v[1] - u[1] * v[0]) / (nu * nv)
        if abs(z) < _STRAIGHT:
            continue
        convex_inward = (z > 0) == (area > 0)
        corner = convex_inward == free_inside
        out.append((b, int(LandmarkKind.CORNER if corner else LandmarkKind.DOOR_EDGE)))
    return out


def wall_features(world: World) -> TrueLandmarks:
    """The world's true corners and door edges (module docstring), ids from
    :data:`FIRST_FEATURE_ID`, radius 0."""
    found: list[tuple[FloatArray, int]] = []
    if world.walls:
        for r, ring in enumerate(world.walls.polygons()):
            found.extend(_ring_features(ring, free_inside=r == 0))
    else:
        x0, x1, y0, y1 = world.arena.bounds
        for p in ([x0, y0], [x1, y0], [x1, y1], [x0, y1]):
            found.append((np.array(p, dtype=np.float64), int(LandmarkKind.CORNER)))
    n = len(found)
    return TrueLandmarks(
        ids=np.arange(FIRST_FEATURE_ID, FIRST_FEATURE_ID + n, dtype=np.int64),
        positions=np.array([p for p, _ in found], dtype=np.float64).reshape(-1, 2),
        radii_m=np.zeros(n),
        kinds=np.array([k for _, k in found], dtype=np.int64),
    )

"""The world of a scenario: the arena, the cylinders in it and, where given, its wall rings.

The world frame is the map frame of REP 105; the arena is the axis-aligned rectangle of inner
size ``x_length_m`` by ``y_length_m`` centred at ``(center_x_m, center_y_m)``.  Cylinders and
wall vertices are parallel arrays, as ROS 2 parameters hold arrays of scalars
(:mod:`twinslam.sim.scenario`).  The ray casting and collisions against this world are
:mod:`twinslam.sim.world`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twinslam.frontend.checks import require_finite, require_nonnegative, require_positive
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.types import FloatArray, IntArray


@dataclass(frozen=True, slots=True)
class Arena:
    """Rectangular walls: inner size ``x_length_m`` x ``y_length_m`` around the centre.

    The inner faces of the walls are what the lidar sees and the robot bumps into;
    ``wall_thickness_m`` only matters for drawing.
    """

    x_length_m: float = 5.0
    y_length_m: float = 5.0
    center_x_m: float = 0.0
    center_y_m: float = 0.0
    wall_thickness_m: float = 0.1

    def __post_init__(self) -> None:
        require_positive("", x_length_m=self.x_length_m, y_length_m=self.y_length_m)
        require_nonnegative("", wall_thickness_m=self.wall_thickness_m)
        require_finite("", center_x_m=self.center_x_m, center_y_m=self.center_y_m)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Inner faces ``(x_min, x_max, y_min, y_max)`` [m]."""
        hx, hy = 0.5 * self.x_length_m, 0.5 * self.y_length_m
        cx, cy = self.center_x_m, self.center_y_m
        return (cx - hx, cx + hx, cy - hy, cy + hy)

    def wall_segments(self) -> FloatArray:
        """The four inner wall faces as segments ``(4, 2, 2)``: ``[i] = [[x0, y0], [x1, y1]]``."""
        x0, x1, y0, y1 = self.bounds
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)


@dataclass(frozen=True, slots=True)
class Cylinders:
    """Cylindrical obstacles (the landmarks) as parallel arrays.

    ``ids`` default to ``0..n-1``; ``radius_m`` of length 1 applies to every cylinder.
    """

    x_m: tuple[float, ...] = ()
    y_m: tuple[float, ...] = ()
    radius_m: tuple[float, ...] = ()
    ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.x_m)
        if len(self.y_m) != n:
            raise ConfigError(f"y_m has {len(self.y_m)} entries but x_m has {n}")
        radii = self.radius_m
        if len(radii) == 1 and n != 1:
            radii = radii * n
            object.__setattr__(self, "radius_m", radii)
        if len(radii) != n:
            raise ConfigError(f"radius_m has {len(radii)} entries but x_m has {n} (give 1 or {n})")
        ids = self.ids or tuple(range(n))
        object.__setattr__(self, "ids", ids)
        if len(ids) != n:
            raise ConfigError(f"ids has {len(ids)} entries but x_m has {n}")
        if len(set(ids)) != n:
            raise ConfigError(f"ids must be unique, got {list(ids)}")
        for i, (x, y, r) in enumerate(zip(self.x_m, self.y_m, radii, strict=True)):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ConfigError(f"cylinder {i} (id {ids[i]}) has a non-finite centre")
            radius: dict[str, Any] = {f"radius_m[{i}]": r}
            require_positive("", **radius)
        if n > 1:
            centres, sizes = self.centers(), np.array(radii, dtype=np.float64)
            gap = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
            gap -= sizes[:, None] + sizes[None, :]
            gap[np.tril_indices(n)] = np.inf
            if np.any(gap < 0):
                i, j = (int(k) for k in np.unravel_index(int(np.argmin(gap)), gap.shape))
                raise ConfigError(
                    f"cylinder {j} (id {ids[j]}) at ({self.x_m[j]}, {self.y_m[j]}) overlaps "
                    f"cylinder {i} (id {ids[i]}) at ({self.x_m[i]}, {self.y_m[i]})"
                )

    def __len__(self) -> int:
        return len(self.x_m)

    def centers(self) -> FloatArray:
        """Centres ``(n, 2)`` [m] in the world frame."""
        return np.column_stack([np.array(self.x_m, dtype=np.float64),
                                np.array(self.y_m, dtype=np.float64)]).reshape(-1, 2)

    def radii(self) -> FloatArray:
        return np.array(self.radius_m, dtype=np.float64)

    def id_array(self) -> IntArray:
        return np.array(self.ids, dtype=np.int64)


@dataclass(frozen=True, slots=True)
class WallRings:
    """Walls as closed polygons ("rings"), vertices as parallel arrays: vertex ``i`` at
    ``(x_m[i], y_m[i])`` belongs to ring ``ring[i]``; a ring's vertices are consecutive and it
    closes from its last vertex back to its first.  Ring 0 is the outer boundary (free space
    inside it), every other ring a solid block (free space outside it), as the rooms and
    pillars of a building.  With rings given they, not the arena's rectangle, are the walls
    the lidar sees and the robot bumps into; the arena must then enclose them.
    """

    x_m: tuple[float, ...] = ()
    y_m: tuple[float, ...] = ()
    ring: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.x_m)
        if len(self.y_m) != n or len(self.ring) != n:
            raise ConfigError(
                f"x_m, y_m and ring must have equal lengths, got {n}, {len(self.y_m)}, "
                f"{len(self.ring)}"
            )
        if not all(math.isfinite(v) for v in (*self.x_m, *self.y_m)):
            raise ConfigError("x_m and y_m must be finite")
        steps = np.diff(np.array(self.ring, dtype=np.int64))
        if n and (self.ring[0] != 0 or not np.isin(steps, (0, 1)).all()):
            raise ConfigError("ring: vertices must be grouped by ring, numbered 0, 1, 2, ...")
        for r in sorted(set(self.ring)):
            if self.ring.count(r) < 3:
                raise ConfigError(f"ring {r} has {self.ring.count(r)} vertices (at least 3)")

    def __bool__(self) -> bool:
        return len(self.x_m) > 0

    def polygons(self) -> list[FloatArray]:
        """Each ring's ``(k, 2)`` vertices, ring 0 first."""
        xy = np.column_stack([np.array(self.x_m, dtype=np.float64),
                              np.array(self.y_m, dtype=np.float64)]).reshape(-1, 2)
        ring = np.array(self.ring, dtype=np.int64)
        return [xy[ring == r] for r in range(int(ring.max()) + 1)] if len(ring) else []

    def segments(self) -> FloatArray:
        """Every wall of every ring as ``(s, 2, 2)`` segments."""
        out = [np.stack([p, np.roll(p, -1, axis=0)], axis=1) for p in self.polygons()]
        return np.concatenate(out) if out else np.zeros((0, 2, 2))


@dataclass(frozen=True, slots=True)
class World:
    """The arena's walls (or, when given, the wall rings inside it) and the cylinders inside
    (all wholly inside the arena)."""

    arena: Arena = field(default_factory=Arena)
    cylinders: Cylinders = field(default_factory=Cylinders)
    walls: WallRings = field(default_factory=WallRings)

    def wall_segments(self) -> FloatArray:
        """The walls the lidar sees: the rings' where given, else the arena's four."""
        return self.walls.segments() if self.walls else self.arena.wall_segments()

    def __post_init__(self) -> None:
        x0, x1, y0, y1 = self.arena.bounds
        c = self.cylinders
        for i, (x, y, r) in enumerate(zip(c.x_m, c.y_m, c.radius_m, strict=True)):
            if not (x - r > x0 and x + r < x1 and y - r > y0 and y + r < y1):
                raise ConfigError(
                    f"cylinders: cylinder {i} (id {c.ids[i]}) at ({x}, {y}) with radius {r} m "
                    f"is not inside the arena x in [{x0}, {x1}], y in [{y0}, {y1}]"
                )

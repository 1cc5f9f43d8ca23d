"""Where wall segments meet: which pairs meet, their intersection with the covariance
propagated from both lines, and a base-frame point as range and bearing.

Two segments *meet* when their nearest ends are within ``gap_m`` and their lines cross at least
``min_angle_rad`` steeply.  Their lines ``x cos(phi) + y sin(phi) = rho`` intersect at the ``p``
that solves ``N p = (rho_a, rho_b)`` with ``N``'s rows ``[cos phi, sin phi]``; by implicit
differentiation ``dp / d(rho_a, phi_a, rho_b, phi_b) = N^-1 [[1, -t_a.p, 0, 0],
[0, 0, 1, -t_b.p]]`` (``t`` the lines' directions), so ``cov p = J blockdiag(C_a, C_b) J^T``
with each line's ``(rho, phi)`` covariance (Arras & Siegwart, SPIE 3210, 1997; first order), the
two lines independent.  A point ``p`` with covariance ``C`` is ``(range, bearing)`` with
covariance ``G C G^T``, ``G = d(r, b)/d(x, y) = [[x/r, y/r], [-y/r^2, x/r^2]]``.

A scan has a handful of segments and fewer vertices, so this is plain arithmetic on floats
(an array operation costs more to call than these few products): a point is ``(x, y)``, a 2x2
symmetric covariance ``(c_xx, c_xy, c_yy)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from twinslam.frontend.linefit import LineSegment
from twinslam.frontend.se2 import wrap_angle

Point = tuple[float, float]
#: A symmetric 2x2 covariance ``(c_00, c_01, c_11)``.
Cov2 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Wall:
    """A segment's numbers as floats: its line ``(rho, phi)``, the unit normal ``(nx, ny)``
    (``cos phi, sin phi``), the ``(rho, phi)`` covariance and its two end points."""

    rho: float
    phi: float
    nx: float
    ny: float
    cov: Cov2
    ends: tuple[Point, Point]

    @staticmethod
    def of(segment: LineSegment) -> Wall:
        (x0, y0), (x1, y1) = segment.endpoints.tolist()
        return Wall(
            rho=segment.rho_m,
            phi=segment.phi_rad,
            nx=math.cos(segment.phi_rad),
            ny=math.sin(segment.phi_rad),
            cov=(segment.rho_var, segment.rho_phi_cov, segment.phi_var),
            ends=((x0, y0), (x1, y1)),
        )


def end_gaps(walls: Sequence[Wall]) -> list[list[float]]:
    """``gaps[2 s + e][2 u + f]``: the distance between end ``e`` of wall ``s`` and end ``f``
    of wall ``u``."""
    ends = [end for wall in walls for end in wall.ends]
    gaps = [[0.0] * len(ends) for _ in ends]
    for i, (px, py) in enumerate(ends):
        row = gaps[i]
        for j in range(i + 1, len(ends)):
            row[j] = gaps[j][i] = math.hypot(px - ends[j][0], py - ends[j][1])
    return gaps


def meeting_pairs(
    walls: Sequence[Wall], gaps: list[list[float]], gap_m: float, min_angle_rad: float
) -> list[tuple[int, int]]:
    """The pairs ``(i, j)``, ``i < j`` in row order, of walls that meet (module docstring),
    ``gaps`` their :func:`end_gaps`."""
    out: list[tuple[int, int]] = []
    for i in range(len(walls)):
        for j in range(i + 1, len(walls)):
            crossing = abs(wrap_angle(walls[i].phi - walls[j].phi))
            if min(crossing, math.pi - crossing) < min_angle_rad:
                continue
            g = gaps[2 * i]
            h = gaps[2 * i + 1]
            if min(g[2 * j], g[2 * j + 1], h[2 * j], h[2 * j + 1]) <= gap_m:
                out.append((i, j))
    return out


def intersection(a: Wall, b: Wall) -> tuple[Point, Cov2]:
    """The point on both walls' lines and its covariance (module docstring)."""
    det = a.nx * b.ny - a.ny * b.nx
    # the columns of N^-1 = [[b.ny, -a.ny], [-b.nx, a.nx]] / det map rho_a and rho_b to p
    ua = (b.ny / det, -b.nx / det)
    ub = (-a.ny / det, a.nx / det)
    px = ua[0] * a.rho + ub[0] * b.rho
    py = ua[1] * a.rho + ub[1] * b.rho
    cov = (0.0, 0.0, 0.0)
    for u, wall in ((ua, a), (ub, b)):
        # d p / d(rho, phi) = [u, -(t . p) u], t = (-ny, nx) the line's direction
        tp = -wall.ny * px + wall.nx * py
        vx, vy = -tp * u[0], -tp * u[1]
        c_rr, c_rp, c_pp = wall.cov
        # J C J^T with J = [[u_x, v_x], [u_y, v_y]]
        cov = (
            cov[0] + u[0] * u[0] * c_rr + 2.0 * u[0] * vx * c_rp + vx * vx * c_pp,
            cov[1] + u[0] * u[1] * c_rr + (u[0] * vy + vx * u[1]) * c_rp + vx * vy * c_pp,
            cov[2] + u[1] * u[1] * c_rr + 2.0 * u[1] * vy * c_rp + vy * vy * c_pp,
        )
    return (px, py), cov


def concave(a: Wall, b: Wall, p: Point) -> bool:
    """Whether the vertex ``p`` of walls ``a`` and ``b`` is concave: each segment lies on the
    robot's side of the other's line, ``(far end - p) . n < 0`` with ``n`` the other line's
    normal, which points from the robot (the origin) towards its line."""
    def far(wall: Wall) -> Point:
        (x0, y0), (x1, y1) = wall.ends
        first = math.hypot(x0 - p[0], y0 - p[1]) >= math.hypot(x1 - p[0], y1 - p[1])
        return wall.ends[0] if first else wall.ends[1]

    fb, fa = far(b), far(a)
    return ((fb[0] - p[0]) * a.nx + (fb[1] - p[1]) * a.ny < 0.0
            and (fa[0] - p[0]) * b.nx + (fa[1] - p[1]) * b.ny < 0.0)


def to_range_bearing(p: Point, cov: Cov2) -> tuple[float, float, Cov2]:
    """A base-frame point with its covariance as ``(range, bearing)`` and their covariance
    ``G C G^T`` (module docstring)."""
    x, y = p
    r = math.hypot(x, y)
    g00, g01, g10, g11 = x / r, y / r, -y / (r * r), x / (r * r)
    c00, c01, c11 = cov
    # rows of G C
    a0, a1 = g00 * c00 + g01 * c01, g00 * c01 + g01 * c11
    b0, b1 = g10 * c00 + g11 * c01, g10 * c01 + g11 * c11
    return r, math.atan2(y, x), (a0 * g00 + a1 * g01, a0 * g10 + a1 * g11, b0 * g10 + b1 * g11)

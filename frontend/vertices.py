"""Where wall segments meet: the pairs that meet, their intersections with the covariance
propagated from both lines, and a base-frame point as range and bearing; each for all of a
scan's segments at once (arrays over the pairs, since a scan has a handful of segments and the
cost is the calls, not the arithmetic).

Two segments *meet* when their nearest ends are within ``gap_m`` and their lines cross at least
``min_angle_rad`` steeply.  Their lines ``x cos(phi) + y sin(phi) = rho`` intersect at the ``p``
that solves ``N p = (rho_a, rho_b)`` with ``N``'s rows ``[cos phi, sin phi]``; by implicit
differentiation ``dp / d(rho_a, phi_a, rho_b, phi_b) = N^-1 [[1, -t_a.p, 0, 0],
[0, 0, 1, -t_b.p]]`` (``t`` the lines' directions), so ``cov p = J blockdiag(C_a, C_b) J^T``
with each line's ``(rho, phi)`` covariance (Arras & Siegwart, SPIE 3210, 1997; first order), the
two lines independent.  A point ``p`` with covariance ``C`` is ``(range, bearing)`` with
covariance ``G C G^T``, ``G = d(r, b)/d(x, y) = [[x/r, y/r], [-y/r^2, x/r^2]]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twinslam.frontend.linefit import LineSegment
from twinslam.frontend.types import FloatArray, IntArray

BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class Walls:
    """A scan's segments as arrays: ``rho``, ``phi`` ``(k,)``, ``cov`` ``(k, 2, 2)`` of
    ``(rho, phi)``, ``ends`` ``(k, 2, 2)``; ``end_gaps`` ``(2k, 2k)`` holds the distance
    between end ``e`` of segment ``s`` (row ``2 s + e``) and every other end."""

    rho: FloatArray
    phi: FloatArray
    cov: FloatArray
    ends: FloatArray
    end_gaps: FloatArray

    @staticmethod
    def of(segments: Sequence[LineSegment]) -> Walls:
        k = len(segments)
        ends = np.array([s.endpoints for s in segments], dtype=np.float64).reshape(k, 2, 2)
        flat = ends.reshape(-1, 2)
        diff = flat[:, None, :] - flat[None, :, :]
        return Walls(
            rho=np.array([s.rho_m for s in segments], dtype=np.float64),
            phi=np.array([s.phi_rad for s in segments], dtype=np.float64),
            cov=np.array(
                [[[s.rho_var, s.rho_phi_cov], [s.rho_phi_cov, s.phi_var]] for s in segments],
                dtype=np.float64,
            ).reshape(k, 2, 2),
            ends=ends,
            end_gaps=np.hypot(diff[..., 0], diff[..., 1]),
        )

    def __len__(self) -> int:
        return len(self.rho)

    def ends_meeting(self, gap_m: float) -> BoolArray:
        """``(2k,)``: whether end ``2 s + e`` lies within ``gap_m`` of another segment's end."""
        owner = np.repeat(np.arange(len(self)), 2)
        near = (self.end_gaps <= gap_m) & (owner[:, None] != owner[None, :])
        out: BoolArray = near.any(axis=1)
        return out


def meeting_pairs(walls: Walls, gap_m: float, min_angle_rad: float) -> tuple[IntArray, IntArray]:
    """The pairs ``(i, j)``, ``i < j`` in row order, of segments that meet (module
    docstring)."""
    k = len(walls)
    if k < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    i, j = np.triu_indices(k, 1)
    # the acute angle between the lines: |phi_i - phi_j| modulo pi, folded into [0, pi/2]
    crossing = np.remainder(walls.phi[i] - walls.phi[j], math.pi)
    crossing = np.minimum(crossing, math.pi - crossing)
    gap = walls.end_gaps.reshape(k, 2, k, 2).min(axis=(1, 3))[i, j]
    keep = (crossing >= min_angle_rad) & (gap <= gap_m)
    return i[keep], j[keep]


def intersections(walls: Walls, i: IntArray, j: IntArray) -> tuple[FloatArray, FloatArray]:
    """The points ``(m, 2)`` where the lines of segments ``i`` and ``j`` cross and their
    covariances ``(m, 2, 2)`` (module docstring)."""
    ca, sa = np.cos(walls.phi[i]), np.sin(walls.phi[i])
    cb, sb = np.cos(walls.phi[j]), np.sin(walls.phi[j])
    det = ca * sb - sa * cb
    # N^-1 = [[sb, -sa], [-cb, ca]] / det; its columns map rho_a and rho_b to p
    col_a = np.column_stack([sb, -cb]) / det[:, None]
    col_b = np.column_stack([-sa, ca]) / det[:, None]
    p = col_a * walls.rho[i][:, None] + col_b * walls.rho[j][:, None]
    ta_p = -sa * p[:, 0] + ca * p[:, 1]
    tb_p = -sb * p[:, 0] + cb * p[:, 1]
    jac_a = np.stack([col_a, -ta_p[:, None] * col_a], axis=2)  # d p / d(rho_a, phi_a)
    jac_b = np.stack([col_b, -tb_p[:, None] * col_b], axis=2)
    cov = (jac_a @ walls.cov[i] @ jac_a.transpose(0, 2, 1)
           + jac_b @ walls.cov[j] @ jac_b.transpose(0, 2, 1))
    return p, cov


def concave(walls: Walls, i: IntArray, j: IntArray, p: FloatArray) -> BoolArray:
    """Whether each vertex ``p`` of segments ``i`` and ``j`` is concave: each segment lies on
    the robot's side of the other's line, ``(far end - p) . n < 0`` with ``n`` the other line's
    normal, which points from the robot (the origin) towards its line."""
    def far(s: IntArray) -> FloatArray:
        ends = walls.ends[s]
        d = np.hypot(*(ends - p[:, None, :]).transpose(2, 0, 1))
        out: FloatArray = ends[np.arange(len(s)), np.argmax(d, axis=1)]
        return out

    n_i = np.column_stack([np.cos(walls.phi[i]), np.sin(walls.phi[i])])
    n_j = np.column_stack([np.cos(walls.phi[j]), np.sin(walls.phi[j])])
    side_j = np.einsum("mk,mk->m", far(j) - p, n_i)
    side_i = np.einsum("mk,mk->m", far(i) - p, n_j)
    out: BoolArray = (side_j < 0.0) & (side_i < 0.0)
    return out


def to_range_bearing(
    p: FloatArray, cov_p: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Base-frame points ``(m, 2)`` with covariances ``(m, 2, 2)`` as ranges, bearings and
    their ``(range, bearing)`` covariances ``G C G^T`` (module docstring), symmetrised."""
    x, y = p[:, 0], p[:, 1]
    r = np.hypot(x, y)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.stack([np.column_stack([x / r, y / r]),
                      np.column_stack([-y / r**2, x / r**2])], axis=1)
    cov = g @ cov_p @ g.transpose(0, 2, 1)
    return r, np.arctan2(y, x), 0.5 * (cov + cov.transpose(0, 2, 1))

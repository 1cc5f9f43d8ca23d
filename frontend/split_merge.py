"""Split-and-merge: a scan's consecutive points cut into pieces that each lie on one line.

The points (in scan order) are cut into *runs* where two neighbours lie farther apart than
``max_gap_m``; the last run joins the first across the scan's seam when their ends are that
close, and a run without any gap closes on itself.  Each run is split recursively at its point
farthest from the chord between its ends while that point lies more than ``split_distance_m``
from it (Douglas & Peucker, "Algorithms for the reduction of the number of points required to
represent a digitized line or its caricature", Cartographica 10(2), 1973); neighbouring pieces
share the point they were cut at.  Neighbouring pieces are then merged back while the
total-least-squares line of their union has a residual RMS within ``max_rms_m``
(:func:`~twinslam.frontend.linefit.tls_rms`), and in a closed run the last piece with the first.
Nguyen et al., "A comparison of line extraction algorithms using 2D laser rangefinder for
indoor mobile robotics", IROS 2005, describe the method and compare it with the others.

A piece is a list of ``(start, end)`` spans of the point arrays; a point two merged pieces
shared is in both spans and counts twice in the piece's size and its fit, as in the union of the
two pieces' points.  The recursion works on index ranges of the run's arrays, one array
operation per cut, and a run too short to give a piece of ``min_points`` is not split at all:
a run of ``m`` points gives pieces of at most ``2 m - 2`` points.
"""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np

from twinslam.frontend.linefit import tls_rms
from twinslam.frontend.types import FloatArray

Spans = list[tuple[int, int]]


def split_and_merge(
    x: FloatArray,
    y: FloatArray,
    *,
    max_gap_m: float,
    split_distance_m: float,
    max_rms_m: float,
    min_points: int,
) -> tuple[FloatArray, FloatArray, list[Spans]]:
    """The pieces of the points ``(x, y)`` in scan order with at least ``min_points`` points
    (module docstring), as spans of the returned arrays: the points again, rotated so that a
    run across the seam is contiguous."""
    x, y, runs = _runs(x, y, max_gap_m, min_points)
    pieces: list[Spans] = []
    for start, end, closed in runs:
        cuts: Spans = []
        _split(x, y, start, end, split_distance_m, cuts)
        merged = _merge(x, y, [[cut] for cut in cuts], max_gap_m, max_rms_m)
        if closed and len(merged) > 1:  # a closed loop: its last piece may continue its first
            seam = _merge(x, y, [merged[-1], merged[0]], max_gap_m, max_rms_m)
            if len(seam) == 1:
                merged = [seam[0], *merged[1:-1]]
        pieces.extend(p for p in merged if sum(b - a for a, b in p) >= min_points)
    return x, y, pieces


def _runs(
    x: FloatArray, y: FloatArray, max_gap_m: float, min_points: int
) -> tuple[FloatArray, FloatArray, list[tuple[int, int, bool]]]:
    """The runs that can give a piece of ``min_points``, as ``(start, end, closed)`` in the
    points rotated so that the run across the seam (if any) comes first and is contiguous."""
    n = len(x)
    if n == 0:
        return x, y, []
    cuts = np.flatnonzero(np.hypot(x[1:] - x[:-1], y[1:] - y[:-1]) > max_gap_m) + 1
    bounds = [0, *cuts.tolist(), n]
    touching = math.hypot(float(x[0] - x[-1]), float(y[0] - y[-1])) <= max_gap_m
    if len(bounds) > 2 and touching:  # the last run continues the first across the seam
        last = bounds[-2]
        x, y = np.concatenate((x[last:], x[:last])), np.concatenate((y[last:], y[:last]))
        bounds = [0, *(b + n - last for b in bounds[1:-1])]
    closed = touching and len(bounds) == 2
    return x, y, [
        (a, b, closed) for a, b in pairwise(bounds)
        if 2 * (b - a) - 2 >= min_points
    ]


def _split(x: FloatArray, y: FloatArray, a: int, b: int, tolerance: float, out: Spans) -> None:
    """Cut the points ``a:b`` at the one farthest from their chord while it lies farther than
    ``tolerance`` (Douglas-Peucker); the pieces go to ``out`` in order."""
    if b - a < 3:
        out.append((a, b))
        return
    x0, y0 = float(x[a]), float(y[a])
    cx, cy = float(x[b - 1]) - x0, float(y[b - 1]) - y0
    length = math.hypot(cx, cy)
    rx, ry = x[a:b] - x0, y[a:b] - y0
    if length == 0.0:
        dist = np.hypot(rx, ry)
        k = int(dist.argmax())
        far = float(dist[k])
    else:
        cross = np.abs(cx * ry - cy * rx)
        k = int(cross.argmax())
        far = float(cross[k]) / length
    if far <= tolerance or k in (0, b - a - 1):
        out.append((a, b))
        return
    _split(x, y, a, a + k + 1, tolerance, out)
    _split(x, y, a + k, b, tolerance, out)


def _merge(
    x: FloatArray, y: FloatArray, pieces: list[Spans], max_gap_m: float, max_rms_m: float
) -> list[Spans]:
    """Join consecutive pieces whose ends are within ``max_gap_m`` (the split's pieces share
    one) and whose union's total-least-squares residual RMS stays within ``max_rms_m``."""
    merged: list[Spans] = []
    for piece in pieces:
        if merged:
            last = merged[-1]
            i, j = piece[0][0], last[-1][1] - 1
            if math.hypot(float(x[i] - x[j]), float(y[i] - y[j])) <= max_gap_m:
                union = [*last, *piece]
                ux = np.concatenate([x[a:b] for a, b in union])
                uy = np.concatenate([y[a:b] for a, b in union])
                if (tls_rms(ux, uy) if len(ux) > 2 else 0.0) <= max_rms_m:
                    merged[-1] = union
                    continue
        merged.append(list(piece))
    return merged

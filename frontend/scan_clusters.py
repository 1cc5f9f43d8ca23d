"""A planar scan's valid beams, its points and their clusters, and the clusters that may be arcs.

Steps 1-3 of the cylinder detector (:mod:`twinslam.frontend.cylinders`, whose docstring states
the model): :func:`check_scan` and :func:`valid_beams` turn a scan into the beams to use,
:func:`cluster_points` groups their points into :class:`Clusters` (with the wrap-around of a
full-circle scan), and :func:`inscribed_arcs` is the inscribed-angle test of Xavier, Pacheco,
Castro, Ruano & Nunes, "Fast line, arc/circle and leg detection from laser scan data in a Player
driver", ICRA 2005, section III-C.  Everything is vectorised over the beams and the clusters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twinslam.frontend.circle_fit import offsets_of, sums
from twinslam.frontend.cylinder_config import DetectorConfig
from twinslam.frontend.errors import InputError
from twinslam.frontend.types import FloatArray, IntArray, ScanSample

#: A scan covers the full circle when ``n |angle_increment|`` is within this fraction of one
#: increment of ``2 pi`` (then the last beam neighbours the first).
_FULL_CIRCLE_SLACK = 0.5


def check_scan(scan: ScanSample) -> FloatArray:
    """The ranges as a 1-D float array, or an InputError naming the bad field."""
    where = f"scan at {scan.stamp_ns} ns"
    for name in ("angle_min", "angle_increment", "range_min", "range_max"):
        value = getattr(scan, name)
        if isinstance(value, bool) or not isinstance(
            value, (int, float, np.floating, np.integer)
        ):
            raise InputError(f"{where}: {name} must be a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise InputError(f"{where}: {name} is not finite ({value!r})")
    if scan.range_min < 0 or scan.range_max <= scan.range_min:
        raise InputError(
            f"{where}: range limits must satisfy 0 <= range_min < range_max, got "
            f"range_min={scan.range_min!r}, range_max={scan.range_max!r}"
        )
    try:
        ranges = np.asarray(scan.ranges, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"{where}: ranges are not numbers") from exc
    if ranges.ndim != 1:
        raise InputError(f"{where}: ranges must be one-dimensional, got shape {ranges.shape}")
    n = len(ranges)
    inc = abs(float(scan.angle_increment))
    if n > 1:
        if inc == 0:
            raise InputError(f"{where}: angle_increment is 0 with {n} beams")
        if (n - 1) * inc > 2.0 * math.pi * (1.0 + 1e-9):
            raise InputError(
                f"{where}: {n} ranges at angle_increment {scan.angle_increment!r} rad span "
                f"{(n - 1) * inc:.6g} rad, more than a full turn: the ranges do not match "
                f"the angles"
            )
    return ranges


def valid_beams(
    scan: ScanSample, ranges: FloatArray, config: DetectorConfig
) -> tuple[NDArray[np.bool_], dict[str, int]]:
    """The beams with a return within ``[max(min_range_m, range_min), min(max_range_m,
    range_max)]``, and the counts of those dropped: ``nan``, ``inf``, ``zero`` (no return) and
    ``out_of_limits``."""
    nan = np.isnan(ranges)
    inf = np.isinf(ranges)
    zero = ranges == 0.0
    lo = max(config.min_range_m, float(scan.range_min))
    hi = min(config.max_range_m, float(scan.range_max))
    finite = ~(nan | inf | zero)
    in_limits = (
        finite & (np.where(finite, ranges, lo) >= lo) & (np.where(finite, ranges, hi) <= hi)
    )
    counts = {
        "nan": int(nan.sum()),
        "inf": int(inf.sum()),
        "zero": int(zero.sum()),
        "out_of_limits": int(finite.sum() - in_limits.sum()),
    }
    return in_limits, counts


@dataclass(frozen=True, slots=True)
class Clusters:
    """Clusters of scan points in the ``base_scan`` frame: cluster ``k`` is the next
    ``sizes[k]`` rows of every per-point array.

    Per point: ``points (P, 2)`` [m], ``dirs (P, 2)`` the unit beam directions, ``ranges_m``,
    ``angles_rad`` and ``beams`` (the beam's index in the scan).
    """

    points: FloatArray
    dirs: FloatArray
    ranges_m: FloatArray
    angles_rad: FloatArray
    beams: IntArray
    sizes: IntArray

    def __len__(self) -> int:
        return len(self.sizes)

    @property
    def offsets(self) -> IntArray:
        """Each cluster's first row."""
        return offsets_of(self.sizes)

    @property
    def owner(self) -> IntArray:
        """Each point's cluster."""
        out: IntArray = np.repeat(np.arange(len(self.sizes)), self.sizes)
        return out

    def select(self, mask: NDArray[np.bool_]) -> Clusters:
        """The clusters where ``mask`` (one flag per cluster) holds, in order."""
        per_point = np.repeat(mask, self.sizes)
        return Clusters(
            self.points[per_point],
            self.dirs[per_point],
            self.ranges_m[per_point],
            self.angles_rad[per_point],
            self.beams[per_point],
            self.sizes[mask],
        )

    def chords(self) -> FloatArray:
        """Each cluster's end-to-end distance [m]."""
        offsets = self.offsets
        first, last = self.points[offsets], self.points[offsets + self.sizes - 1]
        out: FloatArray = np.hypot(last[:, 0] - first[:, 0], last[:, 1] - first[:, 1])
        return out


def is_full_circle(n: int, angle_increment: float) -> bool:
    """Whether ``n`` beams ``angle_increment`` apart cover the full circle (the last beam then
    neighbours the first)."""
    inc = abs(angle_increment)
    return n * inc >= 2.0 * math.pi - _FULL_CIRCLE_SLACK * inc


def cluster_points(
    scan: ScanSample, ranges: FloatArray, in_limits: NDArray[np.bool_], config: DetectorConfig
) -> Clusters:
    """The valid beams' points, split where the Euclidean gap to the next point exceeds
    ``cluster_gap_m`` or more than ``max_missing_beams`` beams between them gave no valid
    return.  On a full-circle scan the last and first points are neighbours too: the sequence
    is rotated to start at a cluster boundary (one ring of points is a single cluster)."""
    n = len(ranges)
    idx = np.flatnonzero(in_limits)
    m = len(idx)
    inc = float(scan.angle_increment)
    angles = float(scan.angle_min) + inc * idx.astype(np.float64)
    r = ranges[idx]
    beam = idx
    dirs = np.column_stack([np.cos(angles), np.sin(angles)])
    pts = dirs * r[:, None]
    nxt = np.roll(pts, -1, axis=0)
    beam_step = (np.roll(idx, -1) - idx) % n  # beams from each point to the next
    breaks = (np.hypot(nxt[:, 0] - pts[:, 0], nxt[:, 1] - pts[:, 1]) > config.cluster_gap_m) | (
        beam_step > 1 + config.max_missing_beams
    )
    if not is_full_circle(n, inc):
        breaks[-1] = True  # no neighbour after the last beam
    if breaks.any() and not breaks[-1]:
        # the last cluster continues into the first: start the sequence at a boundary
        order = np.roll(np.arange(m), -(int(np.argmax(breaks)) + 1))
        pts, dirs, r, angles = pts[order], dirs[order], r[order], angles[order]
        beam = beam[order]
        breaks = breaks[order]
    if not breaks.any():
        breaks[-1] = True  # one closed ring of points: a single cluster
    ends = np.flatnonzero(breaks) + 1
    sizes = ends - np.concatenate(([0], ends[:-1]))
    return Clusters(pts, dirs, r, angles, beam, sizes)


def inscribed_arcs(
    clusters: Clusters, chord_m: FloatArray, config: DetectorConfig
) -> NDArray[np.bool_]:
    """The clusters that pass the inscribed-angle test (Xavier et al. 2005, section III-C):
    the mean angle ``angle(A P B)`` of the interior points ``P`` within the configured bounds
    and their spread at most the configured one, both widened by the angle noise that
    ``range_std_m`` causes; clusters with a chord below ``inscribed_min_chord_m`` pass."""
    cfg = config
    pts, sizes = clusters.points, clusters.sizes
    offsets = clusters.offsets
    owner = clusters.owner
    to_a = pts[offsets][owner] - pts
    to_b = pts[offsets + sizes - 1][owner] - pts
    cross = np.abs(to_a[:, 0] * to_b[:, 1] - to_a[:, 1] * to_b[:, 0])
    angle = np.arctan2(cross, np.sum(to_a * to_b, axis=1))
    near = (cfg.inscribed_end_fraction * chord_m)[owner]
    interior = (np.hypot(to_a[:, 0], to_a[:, 1]) > near) & (
        np.hypot(to_b[:, 0], to_b[:, 1]) > near
    )
    weight = interior.astype(np.float64)
    n_int = sums(weight, offsets)
    safe_n = np.maximum(n_int, 1.0)
    mean = sums(weight * angle, offsets) / safe_n
    spread = np.sqrt(sums(weight * (angle - mean[owner]) ** 2, offsets) / safe_n)
    # what range noise alone spreads the angles by: d(angle) ~ sigma (1/|PA| + 1/|PB|)
    inv_a = 1.0 / np.maximum(np.hypot(to_a[:, 0], to_a[:, 1]), 1e-9)
    inv_b = 1.0 / np.maximum(np.hypot(to_b[:, 0], to_b[:, 1]), 1e-9)
    noise_var = sums(weight * (inv_a**2 + inv_b**2), offsets) / safe_n * cfg.range_std_m**2
    # (the end points' noise is common to every angle of a cluster: no 1/n for the mean)
    slack = cfg.inscribed_noise_sigmas * np.sqrt(noise_var)
    allowed = np.sqrt(
        cfg.inscribed_angle_std_max_rad**2 + cfg.inscribed_noise_sigmas**2 * noise_var
    )
    arc_like = (
        (n_int > 0)
        & (mean >= cfg.inscribed_angle_min_rad - slack)
        & (mean <= cfg.inscribed_angle_max_rad + slack)
        & (spread <= allowed)
    )
    out: NDArray[np.bool_] = arc_like | (chord_m < cfg.inscribed_min_chord_m)
    return out

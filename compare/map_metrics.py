"""Map error: an estimated landmark map against the true one.

Estimated landmarks are matched to true ones by the Hungarian method
(:func:`scipy.optimize.linear_sum_assignment`) on Euclidean distance, pairs farther than a gate
dropped; with landmark kinds an estimate is paired only with a true landmark of its own kind.
Given pairs known to match, a map built in its own frame is first laid on the true one by their
rigid 2-D fit (Umeyama, *Least-squares estimation of transformation parameters between two
point patterns*, PAMI 1991, without scale).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from twinslam.frontend.landmarks import LandmarkKind, TrueLandmarks, kind_codes
from twinslam.frontend.types import FloatArray, IntArray


@dataclass(frozen=True)
class MapErrors:
    """Estimated landmarks against the true map.

    ``pairs`` are ``(estimated index, true index)`` matched within the gate; ``duplicates`` are
    unmatched estimates within the gate of an already matched true landmark (the same cylinder
    mapped twice); ``spurious`` unmatched estimates near no true landmark; ``missed`` true
    landmarks with no estimate matched to them.
    """

    estimated: int
    true: int
    matched: int
    rmse_m: float | None
    duplicates: int
    spurious: int
    missed: int
    gate_m: float
    pairs: tuple[tuple[int, int], ...]
    #: the rigid 2-D transform ``(x, y, theta)`` laid on the estimate before matching (a run
    #: without robot ground truth, whose map is in its own start frame), else ``None``
    fit: tuple[float, float, float] | None = None


def rigid_fit_2d(source: FloatArray, target: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The rotation ``R`` (2 x 2, det +1) and translation ``t`` of least squares
    ``|R source_i + t - target_i|^2`` (Umeyama, IEEE PAMI 13(4), 1991, without scale).

    Written here because the libraries' fits do not keep a planar fit proper: scipy's
    ``orthogonal_procrustes`` may return a reflection, and a 3-D fit of points in a plane (evo's
    ``umeyama_alignment``) may return a half turn about an in-plane axis, a mirror in 2-D."""
    src = np.asarray(source, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(target, dtype=np.float64).reshape(-1, 2)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((dst - mu_d).T @ (src - mu_s))
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot: FloatArray = u @ d @ vt
    shift: FloatArray = mu_d - rot @ mu_s
    return rot, shift


def map_errors(
    estimated: FloatArray,
    true_landmarks: TrueLandmarks | None,
    *,
    gate_m: float = 0.3,
    kinds: IntArray | None = None,
    fit_pairs: Sequence[tuple[int, int]] = (),
) -> MapErrors:
    """Hungarian matching of ``estimated`` ``(m, 2)`` to the true map with a distance gate.

    With landmark kinds (``kinds`` of the estimates, or the true map's) an estimate is matched
    only to a true landmark of its own kind (:func:`map_errors_by_kind`), and the counts are
    the sums over the kinds.  With ``fit_pairs`` (``(estimated index, true index)``, at least
    two), the estimate is first moved by the rigid 2-D fit of those pairs
    (:func:`rigid_fit_2d`): the score of a map built in its own frame, for a run without robot
    ground truth."""
    est = np.asarray(estimated, dtype=np.float64).reshape(-1, 2)
    fit: tuple[float, float, float] | None = None
    if true_landmarks is not None and len(fit_pairs) >= 2:
        i, j = (np.array(k, dtype=np.int64) for k in zip(*fit_pairs, strict=True))
        rot, shift = rigid_fit_2d(est[i], np.asarray(true_landmarks.positions)[j])
        est = est @ rot.T + shift
        fit = (float(shift[0]), float(shift[1]), float(np.arctan2(rot[1, 0], rot[0, 0])))
    if true_landmarks is not None and (kinds is not None or true_landmarks.kinds is not None):
        by_kind = map_errors_by_kind(est, true_landmarks, gate_m=gate_m, kinds=kinds)
        return replace(_summed(list(by_kind.values()), gate_m), fit=fit)
    return replace(_map_errors(est, true_landmarks, gate_m=gate_m), fit=fit)


def map_errors_by_kind(
    estimated: FloatArray,
    true_landmarks: TrueLandmarks,
    *,
    gate_m: float = 0.3,
    kinds: IntArray | None = None,
) -> dict[LandmarkKind, MapErrors]:
    """:func:`map_errors` of each kind among the estimates and the true map, its ``pairs``
    indexing the whole ``estimated`` and ``true_landmarks``."""
    est = np.asarray(estimated, dtype=np.float64).reshape(-1, 2)
    est_kind = kind_codes(kinds, len(est))
    true_kind = true_landmarks.kind_array()
    out: dict[LandmarkKind, MapErrors] = {}
    for kind in sorted(set(est_kind.tolist()) | set(true_kind.tolist())):
        ei = np.flatnonzero(est_kind == kind)
        ti = np.flatnonzero(true_kind == kind)
        sub = TrueLandmarks(
            true_landmarks.ids[ti], true_landmarks.positions[ti], true_landmarks.radii_m[ti]
        )
        m = _map_errors(est[ei], sub, gate_m=gate_m)
        pairs = tuple((int(ei[a]), int(ti[b])) for a, b in m.pairs)
        out[LandmarkKind(kind)] = replace(m, pairs=pairs)
    return out


def _summed(parts: Sequence[MapErrors], gate_m: float) -> MapErrors:
    matched = sum(p.matched for p in parts)
    sq = sum(p.matched * p.rmse_m**2 for p in parts if p.rmse_m is not None)
    return MapErrors(
        estimated=sum(p.estimated for p in parts),
        true=sum(p.true for p in parts),
        matched=matched,
        rmse_m=math.sqrt(sq / matched) if matched else None,
        duplicates=sum(p.duplicates for p in parts),
        spurious=sum(p.spurious for p in parts),
        missed=sum(p.missed for p in parts),
        gate_m=gate_m,
        pairs=tuple(sorted(pair for p in parts for pair in p.pairs)),
    )


def _map_errors(
    estimated: FloatArray, true_landmarks: TrueLandmarks | None, *, gate_m: float
) -> MapErrors:
    est = np.asarray(estimated, dtype=np.float64).reshape(-1, 2)
    if true_landmarks is None:
        return MapErrors(len(est), 0, 0, None, 0, 0, 0, gate_m, ())
    true = np.asarray(true_landmarks.positions, dtype=np.float64).reshape(-1, 2)
    if len(est) == 0 or len(true) == 0:
        return MapErrors(len(est), len(true), 0, None, 0, len(est), len(true), gate_m, ())
    dist = np.linalg.norm(est[:, None, :] - true[None, :, :], axis=2)
    # pairs beyond the gate cost more than any admissible pair so that they are chosen last
    big = gate_m * (len(est) + len(true)) + 1.0
    rows, cols = linear_sum_assignment(np.where(dist <= gate_m, dist, big))
    pairs = tuple((int(r), int(c)) for r, c in zip(rows, cols, strict=True) if dist[r, c] <= gate_m)
    matched_est = {p[0] for p in pairs}
    unmatched = [i for i in range(len(est)) if i not in matched_est]
    duplicates = sum(1 for i in unmatched if np.any(dist[i] <= gate_m))
    d = np.array([dist[r, c] for r, c in pairs])
    rmse = float(np.sqrt(np.mean(d * d))) if len(d) else None
    return MapErrors(
        estimated=len(est),
        true=len(true),
        matched=len(pairs),
        rmse_m=rmse,
        duplicates=duplicates,
        spurious=len(unmatched) - duplicates,
        missed=len(true) - len(pairs),
        gate_m=gate_m,
        pairs=pairs,
    )

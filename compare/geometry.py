"""Confidence ellipses of 2-D Gaussians, for every figure and marker that draws one.

The ``p`` confidence region of a 2-D Gaussian ``N(mu, P)`` is the ellipse
``{x : (x - mu)^T P^-1 (x - mu) <= chi2_2(p)}``, where ``chi2_2(p)`` is the ``p`` quantile of
the chi-square distribution with 2 degrees of freedom; for two degrees of freedom the quantile
has the closed form ``chi2_2(p) = -2 ln(1 - p)`` (5.991 for 95 %).  With ``P = V diag(lambda)
V^T`` its semi-axes are ``sqrt(chi2_2(p) lambda_i)`` along the eigenvectors ``v_i``
(Bar-Shalom, Li & Kirubarajan, Estimation with Applications to Tracking and Navigation, 2001,
sec. 3.7).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.stats import chi2

from twinslam.compare.metrics import CONFIDENCE
from twinslam.frontend.types import FloatArray, TrajectoryPoint, TruthSample

#: Points of an ellipse outline (the first is repeated to close it).
ELLIPSE_POINTS = 48


def chi2_2dof(confidence: float) -> float:
    """The ``confidence`` quantile of the chi-square distribution with 2 degrees of freedom
    (``-2 ln(1 - confidence)``; computed by ``scipy.stats.chi2.ppf``)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    return float(chi2.ppf(confidence, 2))


#: 95 % quantile of the chi-square distribution with 2 degrees of freedom (= 5.991).
CHI2_95_2DOF = chi2_2dof(0.95)


def ellipse_points(
    center: FloatArray,
    cov: FloatArray,
    n: int = ELLIPSE_POINTS,
    *,
    confidence: float = CONFIDENCE,
) -> FloatArray:
    """``(n + 1, 2)`` points of the ``confidence`` ellipse of ``N(center, cov)`` (closed).

    ``{x : (x - mu)^T P^-1 (x - mu) = chi2_2(confidence)}``, traced as
    ``mu + V diag(sqrt(chi2 lambda)) [cos t, sin t]^T`` for ``t`` from 0 to ``2 pi`` with
    ``P = V diag(lambda) V^T`` (``numpy.linalg.eigh``; eigenvalues down to round-off below zero
    count as zero).  Raises ``ValueError`` for a non-finite or indefinite ``P``.
    """
    p = np.asarray(cov, dtype=np.float64).reshape(2, 2)
    if not np.isfinite(p).all():
        raise ValueError("covariance is not finite")
    lam, vec = np.linalg.eigh(0.5 * (p + p.T))
    if lam.min() < -1e-12 * max(1.0, float(lam.max())):
        raise ValueError(f"covariance is not positive semi-definite (eigenvalues {lam})")
    axes = vec * np.sqrt(chi2_2dof(confidence) * np.clip(lam, 0.0, None))
    t = np.linspace(0.0, 2.0 * math.pi, n + 1)
    circle = np.stack([np.cos(t), np.sin(t)])
    out: FloatArray = np.asarray(center, dtype=np.float64).reshape(2) + (axes @ circle).T
    return out


__all__ = ["CHI2_95_2DOF", "ELLIPSE_POINTS", "chi2_2dof", "ellipse_points"]


class PoseTrack:
    """Poses of a trajectory (estimates or ground truth) interpolated linearly in time, the
    heading unwrapped first so that it never interpolates across the +-pi cut."""

    def __init__(self, points: Sequence[TrajectoryPoint] | Sequence[TruthSample]) -> None:
        self.stamps_ns = np.array([p.stamp_ns for p in points], dtype=np.float64)
        xyt = np.array([[p.pose.x, p.pose.y, p.pose.theta] for p in points]).reshape(-1, 3)
        xyt[:, 2] = np.unwrap(xyt[:, 2])
        self._xyt = xyt

    def at(self, t_ns: FloatArray | float) -> FloatArray:
        """``(n, 3)`` poses ``[x, y, theta]`` at the stamps ``t_ns`` (``(3,)`` for one stamp);
        outside the track's span the end poses."""
        t = np.asarray(t_ns, dtype=np.float64)
        out: FloatArray = np.stack(
            [np.interp(t, self.stamps_ns, self._xyt[:, k]) for k in range(3)], axis=-1
        )
        return out

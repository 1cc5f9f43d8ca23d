"""Measurement noise as a back end's innovations say it is, beside the noise it was given.

Covariance matching (Mehra, "Approaches to adaptive filtering", IEEE Transactions on Automatic
Control 17(5), 1972; Myers & Tapley, "Adaptive sequential estimation with unknown noise
statistics", IEEE TAC 21(4), 1976): for a consistent estimator the innovation ``y = z - h(x)``
of a matched observation has covariance ``S = H P H^T + R``, so over many matches

    R_fit = mean(y y^T) - mean(S - R)

estimates the measurement covariance that the data show, where ``R`` is the covariance the
observation came with (``Observations.cov``) and ``S - R`` the state's share of the innovation
covariance.  Reported per landmark kind as standard deviations of range and bearing, fitted
and configured (the root of the mean configured variance), and their variance ratio: near 1
when the noise model fits, above 1 when the sensor is noisier than assumed (or matches are
wrong), below when it is quieter (or the state's share is overstated).  The estimate assumes
the state covariance is right; it is a diagnostic of the run, never fed back into it.

Written here because no library of the field computes it from a back end's update reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twinslam.frontend.landmarks import LandmarkKind
from twinslam.frontend.types import Decision, Observations, UpdateReport


@dataclass
class _Sums:
    count: int = 0
    yy: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    state: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    configured: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))


class InnovationNoise:
    """Sums of the matched innovations of one back end, per landmark kind (module docstring)."""

    def __init__(self) -> None:
        self._sums: dict[int, _Sums] = {}

    def add(self, obs: Observations, report: UpdateReport) -> None:
        kinds = obs.kind_array()
        for o in report.outcomes:
            if o.decision is not Decision.MATCHED or o.innovation is None:
                continue
            if o.innovation_cov is None:
                continue
            y = np.asarray(o.innovation, dtype=np.float64)
            s = np.asarray(o.innovation_cov, dtype=np.float64)
            r = np.asarray(obs.cov[o.index], dtype=np.float64)
            if y.shape != (2,) or s.shape != (2, 2) or not np.all(np.isfinite(y)):
                continue
            sums = self._sums.setdefault(int(kinds[o.index]), _Sums())
            sums.count += 1
            sums.yy += np.outer(y, y)
            sums.state += s - r
            sums.configured += r

    def summary(self) -> dict[str, dict[str, Any]]:
        """Per kind label: ``matches``, ``range_std_m`` and ``bearing_std_rad`` fitted and
        configured, and ``range_ratio`` / ``bearing_ratio`` (fitted over configured variance);
        a fitted variance the data make negative is ``None``."""
        out: dict[str, dict[str, Any]] = {}
        for code, sums in sorted(self._sums.items()):
            n = sums.count
            fitted = (sums.yy - sums.state) / n
            configured = sums.configured / n
            row: dict[str, Any] = {"matches": n}
            for k, (name, unit) in enumerate((("range", "m"), ("bearing", "rad"))):
                var, conf = float(fitted[k, k]), float(configured[k, k])
                row[f"{name}_std_{unit}"] = math.sqrt(var) if var > 0 else None
                row[f"configured_{name}_std_{unit}"] = math.sqrt(conf)
                row[f"{name}_ratio"] = var / conf if conf > 0 else None
            out[LandmarkKind(code).label] = row
        return out


__all__ = ["InnovationNoise"]

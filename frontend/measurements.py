"""Turning sensor samples into :class:`Observations` with their measurement covariance."""

from __future__ import annotations

import numpy as np

from twinslam.frontend.noise import RangeBearingNoise
from twinslam.frontend.types import LandmarkSample, Observations


def observations_from_landmarks(sample: LandmarkSample, noise: RangeBearingNoise) -> Observations:
    """Range-bearing landmark measurements (fake sensor, camera datasets) as observations,
    with the covariance ``noise`` gives at each range (and one measurement's spread where the
    noise model says it is smaller, :class:`RangeBearingNoise`)."""
    r = np.asarray(sample.range_m, dtype=np.float64)
    b = np.asarray(sample.bearing_rad, dtype=np.float64)
    ids = None if sample.ids is None else np.asarray(sample.ids, dtype=np.int64)
    cov = noise.covs(r)
    single = None if noise.independent else noise.single_covs(cov)
    return Observations(sample.stamp_ns, r, b, cov, ids, single_cov=single)

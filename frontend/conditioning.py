"""Conditioning a recording before the estimators see it: a landmark sensor's systematic range
error, its window of trusted measurements, and the latency of the motion samples.

These are ordinary run options (``conditioning`` in the run configuration) that any source may
need; a source recommends values for them in its configuration overlay.  The defaults change
nothing, and :func:`prepare` hands such a recording on untouched.

- **Range bias.**  A camera's range is often off by a fraction of itself that grows towards the
  image edges: ``r_meas - r_true = r_meas (k0 + k2 b^2)`` with ``b`` the measured bearing,
  ``k0 = range_scale_bias``, ``k2 = range_scale_bias_per_rad2``; :func:`correct_ranges` inverts
  it, ``r = r_meas (1 - k0 - k2 b^2)``.
- **Window.**  Measurements with ``|b| > max_abs_bearing_rad`` or a corrected range outside
  ``[min_range_m, max_range_m]`` are dropped before any back end sees them.
- **Latency.**  Where logged motion commands lead the motion the robot makes (a command is
  executed some time after it is logged), every velocity sample is re-stamped
  ``t -> t + odometry_latency_s``, so that odometry and the exteroceptive sensor agree on when
  the robot turned.  Without it the predicted heading at a measurement is ahead by
  ``w * latency``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, replace

import numpy as np

from twinslam.frontend.checks import require_finite, require_nonnegative
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.types import (
    FloatArray,
    LandmarkSample,
    Recording,
    Sample,
    VelocitySample,
)


@dataclass(frozen=True, slots=True)
class ConditioningConfig:
    """Range-bias correction, measurement window and odometry latency (module docstring).

    - ``range_scale_bias``: ``k0``, the range error as a fraction of the range on the axis.
    - ``range_scale_bias_per_rad2``: ``k2``, its growth with the squared bearing [1/rad^2].
    - ``max_abs_bearing_rad``: measurements further off the axis are dropped.
    - ``min_range_m`` / ``max_range_m``: corrected ranges outside are dropped.
    - ``odometry_latency_s``: velocity samples are re-stamped this much later (0 to 2 s).
    """

    range_scale_bias: float = 0.0
    range_scale_bias_per_rad2: float = 0.0
    max_abs_bearing_rad: float = math.pi
    min_range_m: float = 0.0
    max_range_m: float = 1000.0
    odometry_latency_s: float = 0.0

    def __post_init__(self) -> None:
        require_finite(
            "conditioning",
            range_scale_bias=self.range_scale_bias,
            range_scale_bias_per_rad2=self.range_scale_bias_per_rad2,
        )
        require_nonnegative(
            "conditioning",
            min_range_m=self.min_range_m,
            max_range_m=self.max_range_m,
            odometry_latency_s=self.odometry_latency_s,
        )
        if not 0 < self.max_abs_bearing_rad <= math.pi:
            raise ConfigError(
                "conditioning.max_abs_bearing_rad must be in (0, pi], "
                f"got {self.max_abs_bearing_rad!r}"
            )
        edge = self.max_abs_bearing_rad
        factor = 1.0 - self.range_scale_bias - self.range_scale_bias_per_rad2 * edge * edge
        if not 0.5 <= factor <= 1.5 or not 0.5 <= 1.0 - self.range_scale_bias <= 1.5:
            raise ConfigError(
                "conditioning: the range correction factor must stay within [0.5, 1.5] over "
                f"|bearing| <= max_abs_bearing_rad (it is {factor:.3f} at {edge:.3f} rad)"
            )
        if not self.min_range_m < self.max_range_m:
            raise ConfigError(
                "conditioning: need min_range_m < max_range_m, got "
                f"{self.min_range_m}, {self.max_range_m}"
            )
        if self.odometry_latency_s > 2.0:
            raise ConfigError(
                f"conditioning.odometry_latency_s must be in [0, 2] s, got "
                f"{self.odometry_latency_s!r}"
            )

    @property
    def identity(self) -> bool:
        """Whether this conditioning changes nothing (the defaults)."""
        return self == ConditioningConfig()


def correct_ranges(
    range_m: FloatArray, bearing_rad: FloatArray, config: ConditioningConfig
) -> FloatArray:
    """Ranges with the systematic error removed: ``r_meas (1 - k0 - k2 b^2)``."""
    r = np.asarray(range_m, dtype=np.float64)
    b = np.asarray(bearing_rad, dtype=np.float64)
    k0, k2 = config.range_scale_bias, config.range_scale_bias_per_rad2
    out: FloatArray = r * (1.0 - k0 - k2 * b * b)
    return out


def condition(
    sample: LandmarkSample, config: ConditioningConfig
) -> tuple[LandmarkSample | None, int]:
    """Range correction and window of one sample: the kept part (or None) and the drop count."""
    r = correct_ranges(sample.range_m, sample.bearing_rad, config)
    b = np.asarray(sample.bearing_rad, dtype=np.float64)
    keep = (np.abs(b) <= config.max_abs_bearing_rad) & (r >= config.min_range_m)
    keep &= r <= config.max_range_m
    dropped = int((~keep).sum())
    if not keep.any():
        return None, dropped
    ids = None if sample.ids is None else sample.ids[keep]
    return LandmarkSample(sample.stamp_ns, ids, r[keep], b[keep]), dropped


def prepare(recording: Recording, config: ConditioningConfig) -> Recording:
    """The recording as the estimators should see it (module docstring).

    Every landmark sample goes through :func:`condition`; every velocity sample is re-stamped
    ``t + odometry_latency_s`` (the samples are re-sorted, other stamps unchanged; a command
    re-stamped past the recording's last stamp is kept).  ``metadata["counts"]
    ["prefilter_dropped"]`` counts the measurements the window dropped.  With the default
    configuration the recording is returned as it is.
    """
    if config.identity:
        return recording
    shift_ns = round(config.odometry_latency_s * 1e9)
    keyed: list[tuple[int, int, Sample]] = []
    dropped = 0
    for s in recording.samples:
        if isinstance(s, LandmarkSample):
            kept, n = condition(s, config)
            dropped += n
            if kept is not None:
                keyed.append((kept.stamp_ns, 1, kept))
        elif isinstance(s, VelocitySample):
            if shift_ns:
                s = replace(s, stamp_ns=s.stamp_ns + shift_ns)
            keyed.append((s.stamp_ns, 0, s))
        else:
            keyed.append((s.stamp_ns, 2, s))
    keyed.sort(key=lambda item: (item[0], item[1]))
    metadata = dict(recording.metadata)
    counts = dict(metadata.get("counts", {}))
    counts["prefilter_dropped"] = dropped
    metadata["counts"] = counts
    return dataclasses.replace(
        recording, samples=tuple(s for _, _, s in keyed), metadata=metadata
    )

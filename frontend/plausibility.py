"""Is a recording physically possible?  The checks a run makes before any estimator sees it.

A reader checks that each file or message is well formed; this module checks what well-formed
data can still get wrong, and what no estimator can repair:

- **a motion source**: at least two motion samples (wheel encoders or body velocities), without
  which every estimate is the start pose and every error zero;
- **speeds**: the body speed and turn rate of each motion sample (a velocity sample's ``v, w``,
  or the rate between two encoder readings) within :class:`PlausibilityLimits`; a single
  impossible row otherwise drives the prediction kilometres away, and with it every gate;
- **time ranges**: every other stream (scans, landmark measurements, ground truth) overlaps
  the motion stream's time range, and none of its samples lies more than
  ``max_outside_motion_s`` after the last motion sample (the pose there would be extrapolated
  from a command held for that long) nor, for a sensor, before the first one (ground truth may
  begin earlier: a robot resting at its start pose before its first command).

:func:`check_recording` raises one :class:`ImplausibleInput` naming the stream, the sample (the
file and line where the source recorded them, ``metadata["origins"]``, else its index and time)
and the limit, with the option that changes it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twinslam.frontend.checks import require_positive
from twinslam.frontend.errors import SourceError
from twinslam.frontend.types import (
    LandmarkSample,
    Recording,
    Sample,
    ScanSample,
    TruthSample,
    VelocitySample,
    WheelSample,
    seconds,
)


class ImplausibleInput(SourceError):
    """A recording no robot could have made (names the sample and the limit)."""


@dataclass(frozen=True, slots=True)
class PlausibilityLimits:
    """What a recording may hold (module docstring).

    - ``max_speed_m_s``: the largest body speed a motion sample may show [m/s]; the default
      allows any indoor differential-drive robot with a margin.
    - ``max_turn_rate_rad_s``: the largest turn rate [rad/s] (default one turn per second).
    - ``max_outside_motion_s``: how far [s] a sensor or ground-truth sample may lie before the
      first or after the last motion sample.
    """

    max_speed_m_s: float = 3.0
    max_turn_rate_rad_s: float = 2.0 * math.pi
    max_outside_motion_s: float = 5.0

    def __post_init__(self) -> None:
        require_positive(
            "limits",
            max_speed_m_s=self.max_speed_m_s,
            max_turn_rate_rad_s=self.max_turn_rate_rad_s,
            max_outside_motion_s=self.max_outside_motion_s,
        )


#: the streams checked against the motion stream's time range: their names in messages, and
#: whether they may begin long before the motion does
_STREAMS: tuple[tuple[type[Sample], str, bool], ...] = (
    (ScanSample, "scan", False),
    (LandmarkSample, "landmark measurement", False),
    (TruthSample, "ground-truth", True),
)


def _where(recording: Recording, kind: type[Sample], index: int, stamp_ns: int) -> str:
    """The sample's file and line where the source recorded them, else its index and time."""
    origins: Mapping[str, Any] = recording.metadata.get("origins", {})
    origin = origins.get(kind.__name__)
    at = f"t = {seconds(stamp_ns - recording.start_ns):.3f} s into the recording"
    if origin is not None:
        path, lines = origin
        if 0 <= index < len(lines):
            return f"{path}: line {int(lines[index])} ({at})"
    return f"{recording.name}: {kind.__name__} {index} ({at})"


def _body_rates(
    recording: Recording, wheels: Sequence[WheelSample]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed, turn rate and time step between consecutive encoder readings (index of the later)."""
    t = np.array([s.stamp_ns for s in wheels], dtype=np.int64)
    left = np.array([s.left_rad for s in wheels])
    right = np.array([s.right_rad for s in wheels])
    r = recording.robot.wheel_radius_m
    dt = np.diff(t) / 1e9
    dl, dr = np.diff(left) * r, np.diff(right) * r
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(dt > 0, 0.5 * (dl + dr) / dt, np.where(dl + dr == 0, 0.0, np.inf))
        w = np.where(
            dt > 0,
            (dr - dl) / recording.robot.track_width_m / dt,
            np.where(dr - dl == 0, 0.0, np.inf),
        )
    return np.abs(v), np.abs(w), dt


def _check_speeds(recording: Recording, limits: PlausibilityLimits) -> None:
    velocities = recording.of_type(VelocitySample)
    wheels = recording.of_type(WheelSample)
    checks: list[tuple[type[Sample], np.ndarray, np.ndarray, int, list[Sample]]] = []
    if velocities:
        v = np.abs([s.v_m_s for s in velocities])
        w = np.abs([s.w_rad_s for s in velocities])
        checks.append((VelocitySample, v, w, 0, list(velocities)))
    if len(wheels) > 1:
        v, w, _ = _body_rates(recording, wheels)
        checks.append((WheelSample, v, w, 1, list(wheels)))
    for kind, v, w, offset, samples in checks:
        for values, limit, what, option in (
            (v, limits.max_speed_m_s, "speed", "max_speed_m_s"),
            (w, limits.max_turn_rate_rad_s, "turn rate", "max_turn_rate_rad_s"),
        ):
            bad = np.flatnonzero(~(values <= limit))
            if bad.size:
                i = int(bad[0])
                unit = "m/s" if what == "speed" else "rad/s"
                sample = samples[i + offset]
                raise ImplausibleInput(
                    f"{_where(recording, kind, i + offset, sample.stamp_ns)}: a {what} of "
                    f"{float(values[i]):.4g} {unit}, above the plausible {limit:g} {unit} "
                    f"(limits.{option}; {bad.size} such sample(s))"
                )


def _check_times(recording: Recording, limits: PlausibilityLimits) -> None:
    motion = [s for s in recording.samples if isinstance(s, (WheelSample, VelocitySample))]
    lo, hi = motion[0].stamp_ns, motion[-1].stamp_ns
    slack = round(limits.max_outside_motion_s * 1e9)
    span = f"{seconds(lo - recording.start_ns):.3f}..{seconds(hi - recording.start_ns):.3f} s"
    for kind, name, early in _STREAMS:
        samples = [s for s in recording.samples if isinstance(s, kind)]
        if not samples:
            continue
        stamps = np.array([s.stamp_ns for s in samples], dtype=np.int64)
        if stamps[-1] < lo or stamps[0] > hi:
            first, last = (seconds(int(x) - recording.start_ns) for x in (stamps[0], stamps[-1]))
            raise ImplausibleInput(
                f"{recording.name}: the {name} samples ({first:.3f}..{last:.3f} s) and the "
                f"motion samples ({span}) do not overlap in time"
            )
        before = np.zeros(len(stamps), dtype=bool) if early else stamps < lo - slack
        outside = np.flatnonzero(before | (stamps > hi + slack))
        if outside.size:
            i = int(outside[0])
            raise ImplausibleInput(
                f"{_where(recording, kind, i, int(stamps[i]))}: a {name} sample outside the motion "
                f"samples' time range ({span}) by more than {limits.max_outside_motion_s:g} s "
                f"(limits.max_outside_motion_s; {outside.size} such sample(s))"
            )


def check_recording(recording: Recording, limits: PlausibilityLimits) -> None:
    """Raise :class:`ImplausibleInput` unless ``recording`` is physically possible (module
    docstring): a motion source, speeds within ``limits``, streams that overlap in time."""
    n_motion = sum(1 for s in recording.samples if isinstance(s, (WheelSample, VelocitySample)))
    if n_motion < 2:
        raise ImplausibleInput(
            f"{recording.name}: {n_motion} motion sample(s) (wheel encoders or body velocities); "
            "a run needs a motion source over the whole recording"
        )
    _check_speeds(recording, limits)
    _check_times(recording, limits)

"""Known association for detected landmarks in simulation: each detection is labelled with the
true landmark it came from.

A simulated lidar's cylinders, corners and door edges are found by the detectors in the scans,
so they carry no landmark ids, and a run with them could only be judged under unknown
association.  With ground truth the judge can say which landmark a detection is: the true
landmark of its kind nearest to the detection seen from the true pose at the scan's stamp,
if it lies within ``metrics.landmark_gate_m`` (the gate by which the map metrics match an
estimated landmark to a true one).  A detection near none (a wall fragment, a merged pair of
cylinders) is dropped; of two detections labelled with one landmark in a scan the nearer one is
kept.  The labelled observations are what the ``known`` association policy needs, so the same
detections can be run with known and with unknown association: the difference between the two
runs is the association's alone, not the sensor's (the fake landmark sensor has other noise and
other visibility than the lidar).

This is an oracle for evaluation: it needs the robot's ground truth and the true map, which
only a simulation (or a source that records both) has.  :class:`LabelledFrontEnd` is the front
end that applies it; the runner builds it for ``association.policy: known`` with a detector
sensor (:func:`twinslam.compare.runner.make_frontend`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twinslam.compare.geometry import PoseTrack
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.pipeline import FrontEnd
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import LandmarkSample, Observations, Recording, ScanSample, seconds


class TruthLabels:
    """Labels detections with the ids of the true landmarks they came from (module docstring).

    ``dropped`` counts the detections near no true landmark of their kind, ``labelled`` those
    given an id.
    """

    def __init__(self, recording: Recording, gate_m: float) -> None:
        truth = recording.truth()
        true_map = TrueLandmarks.join(recording.true_landmarks, recording.true_features)
        if not truth or true_map is None or len(true_map.ids) == 0:
            raise ConfigError(
                f"{recording.name}: association 'known' with detected landmarks labels each "
                "detection from the ground truth, which needs the robot's true poses and the "
                "true map (a simulated world has both); this source lacks "
                + ("both" if not truth and true_map is None else
                   "the robot's true poses" if not truth else "the true map")
            )
        self.gate_m = gate_m
        self._track = PoseTrack(truth)
        self._map = true_map
        self._kinds = true_map.kind_array()
        self._start_ns = recording.start_ns
        self.dropped = 0
        self.labelled = 0

    def _pose(self, stamp_ns: int) -> Pose2:
        stamps = self._track.stamps_ns
        if not stamps[0] <= float(stamp_ns) <= stamps[-1]:
            raise ConfigError(
                f"observations at t={seconds(stamp_ns - self._start_ns):.3f} s lie outside the "
                "ground truth's time range: they cannot be labelled with true landmarks"
            )
        x, y, theta = self._track.at(float(stamp_ns)).tolist()
        return Pose2(x, y, theta)

    def label(self, obs: Observations) -> Observations:
        """``obs`` with the ids of their true landmarks; those near none are left out."""
        if len(obs) == 0:
            return obs.take(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        world = self._pose(obs.stamp_ns).apply(obs.points())
        dist = np.linalg.norm(world[:, None, :] - self._map.positions[None, :, :], axis=2)
        dist = np.where(obs.kind_array()[:, None] == self._kinds[None, :], dist, np.inf)
        nearest = np.argmin(dist, axis=1)
        d = dist[np.arange(len(obs)), nearest]
        best: dict[int, int] = {}  # true landmark index -> the nearest detection of it
        for i in np.flatnonzero(d <= self.gate_m).tolist():
            j = int(nearest[i])
            if j not in best or d[i] < d[best[j]]:
                best[j] = i
        keep = np.array(sorted(best.values()), dtype=np.int64)
        self.labelled += len(keep)
        self.dropped += len(obs) - len(keep)
        ids = self._map.ids[nearest[keep]].astype(np.int64)
        return obs.take(keep, ids)


class LabelledFrontEnd(FrontEnd):
    """The front end whose detections carry their true landmarks' ids (:class:`TruthLabels`)."""

    def __init__(self, labels: TruthLabels, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.labels = labels

    def observations(self, sample: LandmarkSample | ScanSample) -> Observations | None:
        obs = super().observations(sample)
        return None if obs is None else self.labels.label(obs)


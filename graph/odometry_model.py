"""How the graph turns odometry into factors: as measured, or with the calibration variable.

Three strategies of one protocol (:class:`OdometryModel`), chosen once from the configuration
(:func:`odometry_model`), so that the graph's core asks its strategy and does not branch on the
option:

- :class:`MeasuredOdometry`: a ``BetweenFactorPose2`` per keyframe, nothing estimated (the
  default; the graph as it is without ``GraphConfig.odometry_calibration``).
- :class:`OnlineCalibration`: the calibration ``C`` with its prior in the first update and the
  calibrated factor (:func:`~twinslam.graph.odometry_calibration.calibrated_between_factor`) per
  keyframe, so iSAM2 and the batch smoother both estimate it; reported by both.
- :class:`BatchCalibration`: iSAM2 gets the measured factors; the batch smoother's graph has
  them replaced, in place (the order of the factors is kept), by the calibrated ones with the
  same keys, increment, duration and noise, and ``C`` and its prior appended.  For when iSAM2
  with a variable that every odometry factor shares is too slow: every change of ``C`` moves
  the whole trajectory, which iSAM2 then relinearises.

Between keyframes the graph predicts its current pose with the measured odometry; the
calibration enters when a keyframe's factor is solved.
"""

from __future__ import annotations

from typing import Protocol

import gtsam
import numpy as np

from twinslam.frontend.odometry_calibration import CalibrationEstimate, OdometryCalibrationConfig
from twinslam.frontend.se2 import Pose2
from twinslam.graph.noise import from_gtsam, to_gtsam
from twinslam.graph.odometry_calibration import (
    CALIBRATION_KEY,
    calibrated_between_factor,
    calibration_prior,
)


class OdometryModel(Protocol):
    """How the graph turns odometry into factors, and what it reports of it."""

    def start(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """Add the model's own variables, priors and initial values to the first update."""

    def between(
        self, key_i: int, key_j: int, delta: Pose2, dt_s: float, noise: gtsam.noiseModel.Base
    ) -> gtsam.NonlinearFactor:
        """The odometry factor between keyframes ``key_i`` and ``key_j`` given to iSAM2, for
        the measured increment ``delta`` over ``dt_s`` seconds with ``noise``."""

    def batch_problem(
        self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """The kept graph and iSAM2's estimate as the batch smoother is to solve them (factor
        ``f`` of ``graph`` stays factor ``f``; anything added is appended)."""

    def online_report(self, isam: gtsam.ISAM2) -> dict[str, float]:
        """Diagnostics of iSAM2's estimate (``{}`` without any)."""

    def batch_report(self, values: gtsam.Values, marginals: gtsam.Marginals) -> dict[str, float]:
        """Diagnostics of the batch solution (``{}`` without any)."""


class MeasuredOdometry:
    """The odometry as measured: a ``BetweenFactorPose2`` per keyframe, nothing estimated."""

    def start(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        return None

    def between(
        self, key_i: int, key_j: int, delta: Pose2, dt_s: float, noise: gtsam.noiseModel.Base
    ) -> gtsam.NonlinearFactor:
        return gtsam.BetweenFactorPose2(key_i, key_j, to_gtsam(delta), noise)

    def batch_problem(
        self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        return graph, values

    def online_report(self, isam: gtsam.ISAM2) -> dict[str, float]:
        return {}

    def batch_report(self, values: gtsam.Values, marginals: gtsam.Marginals) -> dict[str, float]:
        return {}


def _report(
    mean: np.ndarray, cov: np.ndarray, config: OdometryCalibrationConfig
) -> dict[str, float]:
    estimate = CalibrationEstimate.from_gaussian(mean, cov, config)
    return {k: float(v) for k, v in estimate.as_dict().items()}


def batch_report_of(
    values: gtsam.Values, marginals: gtsam.Marginals, config: OdometryCalibrationConfig
) -> dict[str, float]:
    """:meth:`CalibrationEstimate.as_dict` of ``C`` at a batch solution."""
    return _report(
        np.asarray(values.atPoint2(CALIBRATION_KEY)),
        np.asarray(marginals.marginalCovariance(CALIBRATION_KEY)),
        config,
    )


class OnlineCalibration:
    """The calibration ``C`` in iSAM2 and in the batch smoother (module docstring)."""

    def __init__(self, config: OdometryCalibrationConfig) -> None:
        self.config = config

    def start(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        graph.add(calibration_prior(self.config))
        values.insert(CALIBRATION_KEY, np.zeros(2))

    def between(
        self, key_i: int, key_j: int, delta: Pose2, dt_s: float, noise: gtsam.noiseModel.Base
    ) -> gtsam.NonlinearFactor:
        return calibrated_between_factor(key_i, key_j, delta, dt_s, noise)

    def batch_problem(
        self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        return graph, values

    def online_report(self, isam: gtsam.ISAM2) -> dict[str, float]:
        return _report(
            np.asarray(isam.calculateEstimatePoint2(CALIBRATION_KEY)),
            np.asarray(isam.marginalCovariance(CALIBRATION_KEY)),
            self.config,
        )

    def batch_report(self, values: gtsam.Values, marginals: gtsam.Marginals) -> dict[str, float]:
        return batch_report_of(values, marginals, self.config)


class BatchCalibration:
    """The calibration ``C`` in the batch smoother only (module docstring): the duration of
    each keyframe's odometry is kept, by the key of the keyframe it ends at."""

    def __init__(self, config: OdometryCalibrationConfig) -> None:
        self.config = config
        self._durations_s: dict[int, float] = {}

    def start(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        return None

    def between(
        self, key_i: int, key_j: int, delta: Pose2, dt_s: float, noise: gtsam.noiseModel.Base
    ) -> gtsam.NonlinearFactor:
        self._durations_s[key_j] = dt_s
        return gtsam.BetweenFactorPose2(key_i, key_j, to_gtsam(delta), noise)

    def batch_problem(
        self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values
    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        out = gtsam.NonlinearFactorGraph()
        for f in range(graph.size()):
            factor = graph.at(f)
            if isinstance(factor, gtsam.BetweenFactorPose2):
                key_i, key_j = factor.keys()[0], factor.keys()[1]
                factor = calibrated_between_factor(
                    key_i, key_j, from_gtsam(factor.measured()), self._durations_s[key_j],
                    factor.noiseModel(),
                )
            out.push_back(factor)
        out.add(calibration_prior(self.config))
        start = gtsam.Values(values)
        start.insert(CALIBRATION_KEY, np.zeros(2))
        return out, start

    def online_report(self, isam: gtsam.ISAM2) -> dict[str, float]:
        return {}

    def batch_report(self, values: gtsam.Values, marginals: gtsam.Marginals) -> dict[str, float]:
        return batch_report_of(values, marginals, self.config)


def odometry_model(
    config: OdometryCalibrationConfig, online: bool = True
) -> MeasuredOdometry | OnlineCalibration | BatchCalibration:
    """The strategy for ``config``: as measured when its priors are off, else the calibration
    in iSAM2 and the batch smoother (``online``) or in the batch smoother only."""
    if not config.enabled:
        return MeasuredOdometry()
    return OnlineCalibration(config) if online else BatchCalibration(config)

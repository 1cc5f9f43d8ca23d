"""iSAM2's extra updates after a loop closure (``GraphConfig.extra_updates``): one Gauss-Newton
step from a linearisation point far from the solution can leave the new factors far from their
measurements; more updates that relinearise every variable bring them to their solution."""

from __future__ import annotations

import math

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from twinslam.graph.config import GraphConfig
from twinslam.graph.isam import KeptIsam2


def _drifted_square(config: GraphConfig) -> tuple[KeptIsam2, gtsam.NonlinearFactorGraph]:
    """A robot drives a 4 m square whose odometry turned 0.15 rad too little at every corner,
    having mapped a landmark at the start; the closing sighting of that landmark is the
    update returned (not yet given to iSAM2)."""
    isam = KeptIsam2(config)
    odo = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.02, 0.02, 0.02]))
    rb = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.01, 0.005]))
    first = gtsam.NonlinearFactorGraph()
    tight = gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)
    first.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), tight))
    first.add(gtsam.BearingRangeFactor2D(X(0), L(0), gtsam.Rot2(0.0), 1.0, rb))
    values = gtsam.Values()
    values.insert(X(0), gtsam.Pose2())
    values.insert(L(0), np.array([1.0, 0.0]))
    isam.update(first, values, {0: 0})
    isam.keep(first, values)
    pose = gtsam.Pose2()
    k = 0
    for _side in range(4):
        for metre in range(4):
            turn = (math.pi / 2 - 0.15) if metre == 3 else 0.0
            step = gtsam.Pose2(1.0, 0.0, turn)
            pose = pose.compose(step)
            g = gtsam.NonlinearFactorGraph()
            g.add(gtsam.BetweenFactorPose2(X(k), X(k + 1), step, odo))
            v = gtsam.Values()
            v.insert(X(k + 1), pose)
            isam.update(g, v, {0: 0})
            isam.keep(g, v)
            k += 1
    # back at the start in truth: the landmark is 1 m straight ahead
    closing = gtsam.NonlinearFactorGraph()
    closing.add(gtsam.BearingRangeFactor2D(X(k), L(0), gtsam.Rot2(0.0), 1.0, rb))
    return isam, closing


def test_a_far_loop_closure_gets_more_updates_until_its_factors_fit() -> None:
    errors = {}
    for extra in (0, 5):
        isam, closing = _drifted_square(GraphConfig(extra_updates=extra))
        isam.update(closing, gtsam.Values(), {0: 0})
        errors[extra] = closing.error(isam.isam.calculateEstimate())
        assert isam.extra_updates <= extra
        if extra:
            assert isam.extra_updates >= 1
    assert errors[5] < 0.5 * errors[0]


def test_updates_that_fit_get_no_extra_update() -> None:
    isam, _ = _drifted_square(GraphConfig())
    assert isam.extra_updates == 0

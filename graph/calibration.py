"""Range-scale self-calibration for the batch smoother: a range-bearing factor whose range is
multiplied by ``1 + s``, with ``s`` one unknown of the whole run.

A camera that measures range from the apparent size of a target reads every range off by the
same factor when its focal length or the target size is off, and a range model fitted on one
camera does not know another's.  With ``s`` in the graph the smoother estimates it
from the data: odometry fixes the metric scale of the trajectory, so a landmark seen from
several places fixes the scale of its ranges.

Error of the factor, in GTSAM's (bearing, range) order, for pose ``X`` and landmark ``l`` with
``d = R(theta)^T (l - t)`` the landmark in the body frame, ``q = |d|^2``, ``r = sqrt(q)``::

    e = (wrap(atan2(d_y, d_x) - z_b), (1 + s) r - z_r)

Jacobians (pose on GTSAM's right-perturbation chart ``[v_x, v_y, omega]``, where
``d' = d - v + omega (d_y, -d_x)`` to first order)::

    de/dX = [[d_y / q, -d_x / q, -1], (1 + s) [-d_x / r, -d_y / r, 0]]
    de/dl = [[-d_y / q, d_x / q] R^T, (1 + s) [d_x / r, d_y / r] R^T]
    de/ds = [0, r]

Written by hand: GTSAM has no range-bearing factor with a range-scale variable, so this is a
``gtsam.CustomFactor`` (a Python callback; only the batch smoother uses it, never iSAM2's
per-step updates).  The tests check the Jacobians by finite differences and that with ``s = 0``
the error equals ``BearingRangeFactor2D``'s.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from twinslam.frontend.types import FloatArray

#: The key of the range-scale unknown.
SCALE_KEY = gtsam.symbol("s", 0)


def scaled_error(
    pose: gtsam.Pose2, landmark: FloatArray, scale: float, bearing: float, range_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The error and its Jacobians ``(e, de/dX, de/dl, de/ds)`` (module docstring)."""
    c, s = math.cos(pose.theta()), math.sin(pose.theta())
    wx, wy = float(landmark[0]) - pose.x(), float(landmark[1]) - pose.y()
    dx, dy = c * wx + s * wy, -s * wx + c * wy
    q = max(dx * dx + dy * dy, 1e-24)
    r = math.sqrt(q)
    k = 1.0 + scale
    e = np.array([math.remainder(math.atan2(dy, dx) - bearing, 2.0 * math.pi), k * r - range_m])
    h_pose = np.array([[dy / q, -dx / q, -1.0], [-k * dx / r, -k * dy / r, 0.0]])
    rt = np.array([[c, s], [-s, c]])
    h_lm = np.vstack([np.array([-dy / q, dx / q]) @ rt, k * np.array([dx / r, dy / r]) @ rt])
    h_scale = np.array([[0.0], [r]])
    return e, h_pose, h_lm, h_scale


def scaled_factor(factor: gtsam.BearingRangeFactor2D) -> gtsam.CustomFactor:
    """``factor`` (same keys, measurement and noise model) with the range scale ``s``."""
    measured = factor.measured()
    bearing, range_m = float(measured.bearing().theta()), float(measured.range())
    pose_key, landmark_key = factor.keys()[0], factor.keys()[1]

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None) -> FloatArray:  # type: ignore[type-arg]
        e, h_pose, h_lm, h_scale = scaled_error(
            values.atPose2(pose_key),
            values.atPoint2(landmark_key),
            float(values.atVector(SCALE_KEY)[0]),
            bearing,
            range_m,
        )
        if jacobians is not None:
            jacobians[0], jacobians[1], jacobians[2] = h_pose, h_lm, h_scale
        return e

    return gtsam.CustomFactor(factor.noiseModel(), [pose_key, landmark_key, SCALE_KEY], error)


def with_range_scale(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, std: float
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """A copy of ``graph`` whose range-bearing factors share the range scale ``s``, with a
    zero-mean Gaussian prior of standard deviation ``std`` on ``s``, and ``values`` with
    ``s = 0`` added."""
    out = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None:
            continue
        out.add(scaled_factor(f) if isinstance(f, gtsam.BearingRangeFactor2D) else f)
    out.add(
        gtsam.PriorFactorVector(SCALE_KEY, np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, std))
    )
    start = gtsam.Values(values)
    start.insert(SCALE_KEY, np.zeros(1))
    return out, start

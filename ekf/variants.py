"""The variants of the EKF beside its core (:mod:`twinslam.ekf.slam`), chosen once from the
configuration: how the matched observations of a batch update the state, what happens to the
ambiguous observations the policy rejects, and whether landmarks mapped twice are merged.

- Matched observations (``EkfConfig.iterations``, ``close_ratio``, ``close_iterations``): all of
  a batch iterated jointly (:class:`~twinslam.ekf.iterated.IteratedUpdate`), or one at a time
  with the poorly linearised ones of close landmarks iterated
  (:class:`~twinslam.ekf.close_landmarks.CloseLandmarkRule`; only with the textbook
  ``current`` Jacobians, whose linearisation point moves).
- Ambiguous observations (``EkfConfig.ambiguous``): a mixture update over the landmarks they
  may belong to (:class:`~twinslam.ekf.mixture.MixtureUpdate`), or left out
  (:class:`~twinslam.ekf.mixture.RejectAmbiguous`).  The mixture serves the filter's own
  unknown-association policy only.
- Duplicates (``EkfConfig.merge_gate_d2``): merged after each update
  (:class:`~twinslam.ekf.merging.DuplicateMerger`), with an unknown-association policy only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from twinslam.ekf.close_landmarks import CloseLandmarkRule
from twinslam.ekf.config import EkfConfig
from twinslam.ekf.covariance import StateGaussian
from twinslam.ekf.iterated import IteratedUpdate
from twinslam.ekf.merging import DuplicateMerger
from twinslam.ekf.mixture import AmbiguousUpdate, MixtureUpdate, RejectAmbiguous
from twinslam.ekf.range_scale import RangeModel
from twinslam.frontend.types import FloatArray, Observations

__all__ = ["Correct", "Variants", "make_variants"]

#: the core's update with one observation: ``(state index, observations, index) -> (y, S, d2)``
Correct = Callable[[int, Observations, int], tuple[FloatArray, FloatArray, float]]


@dataclass(frozen=True)
class Variants:
    """The strategies one filter uses."""

    matched: IteratedUpdate | CloseLandmarkRule
    ambiguous: AmbiguousUpdate
    merger: DuplicateMerger | None


def make_variants(
    cfg: EkfConfig,
    state: StateGaussian,
    correct: Correct,
    range_model: RangeModel,
    policy_name: str,
) -> Variants:
    """The variants ``cfg`` asks for, on the filter's ``state`` and its ``correct`` step."""
    matched: IteratedUpdate | CloseLandmarkRule
    if cfg.iterations > 1:
        matched = IteratedUpdate(
            state, iterations=cfg.iterations, tolerance=cfg.iteration_tol, range_model=range_model
        )
    else:
        close = cfg.close_iterations > 1 and cfg.jacobians == "current"
        matched = CloseLandmarkRule(
            state,
            correct,
            ratio=cfg.close_ratio if close else math.inf,
            iterations=cfg.close_iterations,
            tolerance=cfg.iteration_tol,
            range_model=range_model,
        )
    unknown = policy_name != "known"
    ambiguous: AmbiguousUpdate = (
        MixtureUpdate(
            state,
            correct,
            gate_d2=cfg.ambiguous_gate_d2,
            radius_m=cfg.ambiguous_radius_m,
            max_extent_m=cfg.ambiguous_max_extent_m,
        )
        if cfg.ambiguous == "mixture" and unknown
        else RejectAmbiguous()
    )
    merger = (
        DuplicateMerger(state, cfg.merge_gate_d2)
        if cfg.merge_gate_d2 is not None and unknown
        else None
    )
    return Variants(matched, ambiguous, merger)

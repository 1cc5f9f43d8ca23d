"""The batch smoother: Levenberg-Marquardt over the whole graph, then the re-association.

At the end of a run the whole problem, every factor iSAM2 received, is solved again at once by
Levenberg-Marquardt (Dellaert & Kaess, *Factor Graphs for Robot Perception*, 2017, chapter 2),
warm-started from the incremental solution (Kaess et al., "iSAM2", IJRR 2012).  Then,
when :class:`~twinslam.graph.config.GraphConfig` asks for it:

1. **Range scale** (``batch_range_scale_std``): the landmark factors share one range scale
   ``s`` of the whole run (:mod:`twinslam.graph.calibration`).
2. **Matches judged again** (``batch_recheck_matches``): an online match whose own landmark is
   not the clear best at the first solution is taken out, the graph solved again, and the
   observation held (:func:`~twinslam.graph.reassociation.unmatch`).
3. **Re-association** (``batch_reassociation_gate_d2``): held observations are placed with the
   one landmark they fit, in up to ``batch_reassociation_rounds`` rounds of placing and solving
   again (:func:`~twinslam.graph.reassociation.place`).

:class:`HeldRecord` is what the online graph keeps for this, frame by frame; :func:`smooth`
runs it on a copy of the graph, so iSAM2 is not changed; the result is a
:class:`~twinslam.frontend.backend.BatchSolution` (:class:`GraphBatchSolution`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L

from twinslam.frontend.backend import BatchSolution
from twinslam.frontend.types import Decision, FloatArray, ObservationOutcome, Observations
from twinslam.graph.calibration import SCALE_KEY, scaled_factor, with_range_scale
from twinslam.graph.config import GraphConfig
from twinslam.graph.reassociation import FitCriteria, HeldObservation, place, unmatch

log = logging.getLogger(__name__)

#: ``(pose key, landmark key, range_m, bearing_rad, (range, bearing) covariance) -> factor``
FactorMaker = Callable[[int, int, float, float, FloatArray], gtsam.BearingRangeFactor2D]
Solve = Callable[
    [gtsam.NonlinearFactorGraph, gtsam.Values], tuple[gtsam.Values, gtsam.Marginals, int]
]
Placements = tuple[tuple[int, int, int], ...]


@dataclass(frozen=True)
class GraphBatchSolution(BatchSolution):
    """The graph's :class:`BatchSolution`, its diagnostics also readable as attributes.

    ``diagnostics``: ``iterations`` (of the first solve), ``initial_error`` / ``final_error``
    (the graph's nonlinear error ``0.5 sum |r_i|^2``, whitened, at the warm start and at the
    solution of the final graph, which holds the placed factors too) and, with the range scale
    on, ``range_scale`` / ``range_scale_std`` (the estimated ``s`` and its marginal standard
    deviation); with ``GraphConfig.odometry_calibration`` on, :meth:`GraphSlam.batch` adds the
    estimated odometry calibration and its marginal standard deviations
    (:meth:`CalibrationEstimate.as_dict`: ``odometry_scale``, ``turn_rate_bias_rad_s``, ...).
    ``reassociated`` / ``unmatched`` as in :class:`BatchSolution`; a match taken out and placed
    again is in both, with the landmark it went to in ``reassociated``.
    """

    @property
    def iterations(self) -> int:
        return int(self.diagnostics["iterations"])

    @property
    def initial_error(self) -> float:
        return float(self.diagnostics["initial_error"])

    @property
    def final_error(self) -> float:
        return float(self.diagnostics["final_error"])

    @property
    def range_scale(self) -> float | None:
        return self._optional("range_scale")

    @property
    def range_scale_std(self) -> float | None:
        return self._optional("range_scale_std")

    def _optional(self, key: str) -> float | None:
        value = self.diagnostics.get(key)
        return None if value is None else float(value)


@dataclass
class HeldRecord:
    """What the smoother revisits, kept frame by frame (one frame per observation update).

    ``held``: the observations the policy rejected; ``claimed[frame]``: the landmark indices a
    frame observed; ``matches``: the online matches ``(observation, landmark index, index of its
    factor in the kept graph)`` for the re-check.
    """

    held: list[HeldObservation] = field(default_factory=list)
    claimed: dict[int, set[int]] = field(default_factory=dict)
    matches: list[tuple[HeldObservation, int, int]] = field(default_factory=list)

    def add_frame(
        self,
        obs: Observations,
        outcomes: Sequence[ObservationOutcome],
        pose_key: int,
        landmark_index: Mapping[int, int],
        matched: Sequence[tuple[int, int, int]] = (),
    ) -> None:
        """Keep a frame's rejected observations, the landmarks it observed and, from
        ``matched`` (observation, landmark index, factor index), its matches."""
        frame = len(self.claimed)
        self.claimed[frame] = {
            landmark_index[o.landmark_id]
            for o in outcomes
            if o.decision is not Decision.REJECTED and o.landmark_id is not None
        }
        for o in outcomes:
            if o.decision is Decision.REJECTED:
                self.held.append(_held(obs, o.index, frame, pose_key))
        for i, j, f in matched:
            self.matches.append((_held(obs, i, frame, pose_key), j, f))


def _held(obs: Observations, i: int, frame: int, pose_key: int) -> HeldObservation:
    return HeldObservation(
        obs.stamp_ns,
        i,
        frame,
        pose_key,
        float(obs.range_m[i]),
        float(obs.bearing_rad[i]),
        np.array(obs.cov[i], dtype=np.float64),
        np.array(obs.one_measurement_cov()[i], dtype=np.float64),
    )


@dataclass(frozen=True)
class Smoothed:
    """:func:`smooth`'s solution: values and marginals of the final graph, the solver's
    figures (:class:`GraphBatchSolution`) and what was placed / taken out."""

    values: gtsam.Values
    marginals: gtsam.Marginals
    diagnostics: dict[str, float]
    reassociated: Placements
    unmatched: Placements


def lm_params(config: GraphConfig) -> gtsam.LevenbergMarquardtParams:
    """Levenberg-Marquardt settings, eliminating the same way as iSAM2 does."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(config.batch_max_iterations)
    if config.factorization == "qr":
        params.setLinearSolverType("MULTIFRONTAL_QR")
    return params


def smooth(
    config: GraphConfig,
    graph: gtsam.NonlinearFactorGraph,
    start: gtsam.Values,
    record: HeldRecord,
    landmark_ids: Sequence[int],
    factor: FactorMaker,
    active: Sequence[int] | None = None,
) -> Smoothed:
    """Solve ``graph`` from ``start`` and run the module docstring's steps on a copy; GTSAM's
    ``RuntimeError`` is left to the caller.  ``landmark_ids[j]`` is the id of ``L(j)``; held
    observations are offered to the landmarks ``active`` (default: all)."""
    calibrate = config.batch_range_scale_std > 0
    kept = graph.size()
    params = lm_params(config)
    params.setRelativeErrorTol(config.batch_relative_error_tol)
    params.setAbsoluteErrorTol(config.batch_absolute_error_tol)
    if calibrate:  # built once; factors added later are wrapped the same way
        graph, start = with_range_scale(graph, start, config.batch_range_scale_std)

    def solve(
        graph: gtsam.NonlinearFactorGraph, start: gtsam.Values
    ) -> tuple[gtsam.Values, gtsam.Marginals, int]:
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, start, params)
        result = optimizer.optimize()
        return result, gtsam.Marginals(graph, result), int(optimizer.iterations())

    initial_error = float(graph.error(start))
    values, marginals, iterations = solve(graph, start)
    criteria = FitCriteria(
        config.batch_reassociation_gate_d2,
        config.batch_reassociation_margin_d2,
        config.candidate_gate_m,
    )
    held = list(record.held)
    claimed = {frame: set(js) for frame, js in record.claimed.items()}
    landmarks = list(range(len(landmark_ids))) if active is None else list(active)
    unmatched: list[tuple[int, int, int]] = []
    if record.matches:
        matches = [(o, j) for o, j, _ in record.matches]
        out = unmatch(matches, values, marginals, landmarks, criteria)
        if out:
            # factor f of the kept graph is factor f of graph (with_range_scale keeps the order
            # and appends the scale prior), so the range-scaled factors are shared, not rebuilt
            assert graph.size() == kept + int(calibrate)
            drop = {record.matches[m][2] for m in out}
            given, graph = graph, gtsam.NonlinearFactorGraph()
            for f in range(given.size()):
                if f not in drop:
                    graph.push_back(given.at(f))
            for m in out:
                o, j, _ = record.matches[m]
                claimed[o.frame].discard(j)
                held.append(o)
                unmatched.append((o.stamp_ns, o.index, landmark_ids[j]))
            values, marginals, _ = solve(graph, values)
            log.info("batch re-check took out %d of %d matches", len(out), len(record.matches))
    placed: list[tuple[int, int, int]] = []
    if held:
        given, graph = graph, gtsam.NonlinearFactorGraph()
        graph.push_back(given)  # shares the factors (a range-scaled CustomFactor has no clone)
        for _ in range(config.batch_reassociation_rounds):
            chosen = place(held, values, marginals, landmarks, claimed, criteria)
            if not chosen:
                break
            for h, j in sorted(chosen.items()):
                o = held[h]
                new = factor(o.pose_key, L(j), o.range_m, o.bearing_rad, o.cov)
                graph.add(scaled_factor(new) if calibrate else new)
                claimed.setdefault(o.frame, set()).add(j)
                placed.append((o.stamp_ns, o.index, landmark_ids[j]))
            held = [o for h, o in enumerate(held) if h not in chosen]
            values, marginals, _ = solve(graph, values)
        log.info(
            "batch re-association placed %d of %d held observations", len(placed), len(held)
        )
    diagnostics: dict[str, float] = {
        "iterations": iterations,
        "initial_error": initial_error,
        "final_error": float(graph.error(values)),
    }
    if calibrate:
        diagnostics["range_scale"] = float(values.atVector(SCALE_KEY)[0])
        diagnostics["range_scale_std"] = math.sqrt(
            float(marginals.marginalCovariance(SCALE_KEY)[0, 0])
        )
    return Smoothed(values, marginals, diagnostics, tuple(sorted(placed)), tuple(sorted(unmatched)))

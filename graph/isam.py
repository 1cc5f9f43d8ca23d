"""iSAM2 with every factor and initial guess it was given kept beside it.

iSAM2 (Kaess et al., "iSAM2: Incremental smoothing and mapping using the Bayes tree", IJRR
2012) receives only the new factors and values of each update; the accumulated graph and seeds
are kept here for the batch smoother and for rebuilding.  A failed ``ISAM2.update`` cannot be
rolled back, so on a GTSAM ``RuntimeError`` iSAM2 is rebuilt from the kept factors (linearised
at their Levenberg-Marquardt solution, or the seeds) and :class:`GraphSolveError` is raised:
the new factors are dropped and the graph is as before.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import gtsam
from scipy.stats import chi2

from twinslam.graph.batch import lm_params
from twinslam.graph.config import GraphConfig
from twinslam.graph.errors import (
    GraphBrokenError,
    GraphInputError,
    GraphSolveError,
    describe_gtsam_error,
)

log = logging.getLogger(__name__)


class KeptIsam2:
    """``isam``: the iSAM2 solver; ``graph`` / ``seeds``: every factor and initial value it
    received, in order; ``solves``: successful updates and rebuilds (a version of the
    solution)."""

    def __init__(self, config: GraphConfig) -> None:
        self._config = config
        self._params = gtsam.ISAM2Params()
        self._params.setRelinearizeThreshold(config.relinearize_threshold)
        self._params.relinearizeSkip = config.relinearize_skip
        if config.factorization == "qr":
            self._params.setFactorization("QR")
        self.isam = gtsam.ISAM2(self._params)
        self.graph = gtsam.NonlinearFactorGraph()
        self.seeds = gtsam.Values()
        self.solves = 0
        #: the extra updates :meth:`_converge` made (``GraphConfig.extra_updates``)
        self.extra_updates = 0

    def update(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        landmark_ids: Mapping[int, int],
    ) -> None:
        """One iSAM2 update with only the new factors and values (not yet kept: :meth:`keep`
        them once the caller has read what it needs).  ``landmark_ids[j]`` names ``L(j)`` in
        messages.  On failure rebuild and raise :class:`GraphSolveError`."""
        self._check_keys(graph, values)
        try:
            self.isam.update(graph, values)
            self.solves += 1
            if self._config.extra_updates > 0 and graph.size() > 0:
                self._converge(graph)
        except RuntimeError as exc:
            message = describe_gtsam_error(exc, landmark_ids)
            log.warning("iSAM2 update failed (%s); rebuilding from the kept graph", message)
            try:
                self._rebuild()
            except RuntimeError as again:
                raise GraphBrokenError(
                    f"GTSAM rejected the update ({message}) and rebuilding from the kept graph "
                    f"failed too ({describe_gtsam_error(again, landmark_ids)})"
                ) from again
            raise GraphSolveError(
                f"GTSAM rejected the update ({message}); the new factors were dropped and the "
                "graph is as before"
            ) from exc

    def _converge(self, graph: gtsam.NonlinearFactorGraph) -> None:
        """More iSAM2 updates, each relinearising every variable, while the new factors'
        error is beyond its chi-square bound and falling (``GraphConfig.extra_updates``)."""
        dim = sum(graph.at(i).dim() for i in range(graph.size()))
        limit = 0.5 * float(chi2.ppf(self._config.extra_updates_confidence, dim))
        error = graph.error(self._estimate_of(graph))
        for _ in range(self._config.extra_updates):
            if error <= limit:
                return
            params = gtsam.ISAM2UpdateParams()
            params.force_relinearize = True
            self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), params)
            self.extra_updates += 1
            after = graph.error(self._estimate_of(graph))
            if after > error * (1.0 - 1e-3):
                return
            error = after

    def _estimate_of(self, graph: gtsam.NonlinearFactorGraph) -> gtsam.Values:
        """iSAM2's estimate of the variables of ``graph`` only (poses ``x``; every other
        variable is a ``Point2``: landmarks ``l``, the odometry calibration ``c``)."""
        out = gtsam.Values()
        for key in graph.keyVector():
            if out.exists(key):
                continue
            if gtsam.Symbol(key).chr() == ord("x"):
                out.insert(key, self.isam.calculateEstimatePose2(key))
            else:
                out.insert(key, self.isam.calculateEstimatePoint2(key))
        return out

    def keep(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        self.graph.push_back(graph)
        self.seeds.insert(values)

    def _rebuild(self) -> None:
        """A fresh iSAM2 from the kept factors, linearised at their LM solution (or the seeds)."""
        values = self.seeds
        try:
            optimizer = gtsam.LevenbergMarquardtOptimizer(
                self.graph, self.seeds, lm_params(self._config)
            )
            values = optimizer.optimize()
        except RuntimeError:
            log.warning("LM on the kept graph failed; rebuilding iSAM2 from the seeds")
        self.isam = gtsam.ISAM2(self._params)
        self.isam.update(self.graph, values)
        self.solves += 1

    def _check_keys(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """Every key of every new factor must have a value (in iSAM2 or new), none twice."""
        new_keys = values.keys()
        for key in new_keys:
            if self.isam.valueExists(key):
                raise GraphInputError(f"variable {gtsam.DefaultKeyFormatter(key)} already exists")
        for f in range(graph.size()):
            factor_keys = graph.at(f).keys()
            for key in factor_keys:
                if not (values.exists(key) or self.isam.valueExists(key)):
                    raise GraphInputError(
                        f"factor on {gtsam.DefaultKeyFormatter(key)}, which has no value"
                    )

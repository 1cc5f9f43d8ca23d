"""What the EKF does with observations its association policy rejected as ambiguous
(``EkfConfig.ambiguous``): nothing, or a Gaussian-sum update over the candidate landmarks.

An unknown-association policy rejects an observation when it cannot tell neighbouring landmarks
apart.  Near a cluster of landmarks that can be most of the observations, and a filter that drops
them all loses the information they carry about the robot, which is the same whichever of the
close candidates the observation came from.  The mixture update uses it:

- **Gaussian sum** (Alspach & Sorenson, "Nonlinear Bayesian estimation using Gaussian sum
  approximations", IEEE TAC 17(4), 1972): one EKF update per candidate landmark ``j``, weighted
  by its likelihood ``N(y_j; 0, S_j)``.
- **Collapse** by moment matching, as in the probabilistic data association filter
  (Bar-Shalom, Daum & Huang, "The probabilistic data association filter", IEEE CSM 29(6),
  2009): ``x = sum_j w_j x_j``, ``P = sum_j w_j (P_j + (x_j - x)(x_j - x)^T)`` (heading
  differences wrapped).

The weights ask how likely this one measurement is from each candidate, which its own spread
answers: their ``S_j`` take :meth:`Observations.one_measurement_cov` in place of the
observation's covariance (the two differ where that covariance is inflated for errors that
successive sightings share).  The updates, and the choice of candidates, keep ``cov``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Protocol

import numpy as np

from twinslam.ekf.covariance import StateGaussian
from twinslam.frontend.association import LandmarkBelief, innovations
from twinslam.frontend.se2 import wrap_angle, wrap_angles
from twinslam.frontend.types import Decision, FloatArray, ObservationOutcome, Observations

#: The filter's correction with observation ``i`` of the landmark at state index ``j``:
#: ``correct(j, observations, i) -> (innovation, S, d2)``.
Correct = Callable[[int, Observations, int], tuple[FloatArray, FloatArray, float]]


class AmbiguousUpdate(Protocol):
    """What the filter does, after a batch's matches and new landmarks, with the observations
    its own policy rejected."""

    def resolve(
        self, obs: Observations, outcomes: Sequence[ObservationOutcome], prior: LandmarkBelief
    ) -> None:
        """``outcomes``: the batch's, rejected ones included; ``prior``: the belief the policy
        decided the batch on."""
        ...

    def diagnostics(self) -> Mapping[str, float]:
        """Counts for the run's report."""
        ...


class RejectAmbiguous:
    """A rejected observation stays unused, as the policy said."""

    def resolve(
        self, obs: Observations, outcomes: Sequence[ObservationOutcome], prior: LandmarkBelief
    ) -> None:
        return None

    def diagnostics(self) -> Mapping[str, float]:
        return {}


class MixtureUpdate:
    """The Gaussian-sum update of a rejected observation over its candidate landmarks.

    The candidates are the landmarks no other observation of the batch took with
    ``d2 < gate_d2`` on the belief the policy decided on.  The update is made only when there
    are at least two, all within ``radius_m`` of the likeliest, and the gate reaches no farther
    than ``max_extent_m`` from it (``sqrt(gate_d2 * max(S_rr, r^2 S_bb))`` of the likeliest
    candidate's ``S``): a wider gate could hold a landmark the map does not have yet, whose
    observation the mixture would then give to the wrong cluster.  ``updates`` counts the
    updates made.
    """

    def __init__(
        self,
        state: StateGaussian,
        correct: Correct,
        *,
        gate_d2: float,
        radius_m: float,
        max_extent_m: float,
    ) -> None:
        self._state = state
        self._correct = correct
        self.gate_d2 = gate_d2
        self.radius_m = radius_m
        self.max_extent_m = max_extent_m
        self.updates = 0

    def diagnostics(self) -> Mapping[str, float]:
        return {"mixture_updates": self.updates}

    def resolve(
        self, obs: Observations, outcomes: Sequence[ObservationOutcome], prior: LandmarkBelief
    ) -> None:
        taken = {o.landmark_id for o in outcomes if o.decision is not Decision.REJECTED}
        for o in outcomes:
            if o.decision is Decision.REJECTED:
                self.update(obs, o.index, prior, taken)

    def update(
        self, obs: Observations, i: int, prior: LandmarkBelief, taken: set[int | None]
    ) -> bool:
        """The mixture update of rejected observation ``i``; ``True`` if its conditions held
        and it was made.

        The candidates are judged on ``prior`` (its landmark indices are the state's, new
        landmarks being appended); the updates start from the current state, after the batch's
        matches and new landmarks.  The weights are the candidates' likelihoods there,
        ``exp(-d2_j / 2) / sqrt(det S_j)`` of those updates' innovations, with the
        observation's covariance in ``S_j`` replaced by one measurement's."""
        inn = innovations(obs, prior)
        d2 = inn.d2[i]
        ids = prior.landmark_ids
        gated = np.flatnonzero(d2 < self.gate_d2)
        cands = [int(j) for j in gated if int(ids[j]) not in taken]
        if len(cands) < 2:
            return False
        best = min(cands, key=lambda j: float(d2[j]))
        spread = prior.positions[cands] - prior.positions[best]
        if float(np.max(np.hypot(spread[:, 0], spread[:, 1]))) > self.radius_m:
            return False
        s_best = inn.s[i, best]
        r = float(obs.range_m[i])
        reach = math.sqrt(self.gate_d2 * max(float(s_best[0, 0]), r * r * s_best[1, 1]))
        if reach > self.max_extent_m:
            return False
        r_less = obs.cov[i] - obs.one_measurement_cov()[i]  # what the weights take out of S
        state = self._state
        n = state.dim
        x0, p0 = state.snapshot()
        means = np.empty((len(cands), n))
        covs = np.empty((len(cands), n, n))
        loglik = np.empty(len(cands))
        for k, j in enumerate(cands):
            state.restore(x0, p0)
            y, s, _ = self._correct(j, obs, i)
            means[k], covs[k] = state.snapshot()
            s_w = s - r_less
            det = float(s_w[0, 0] * s_w[1, 1] - s_w[0, 1] * s_w[1, 0])
            loglik[k] = -0.5 * float(y @ np.linalg.solve(s_w, y)) - 0.5 * math.log(det)
        w = np.exp(loglik - loglik.max())
        w /= w.sum()
        dev = means - means[0]
        dev[:, 2] = wrap_angles(dev[:, 2])
        shift = w @ dev
        dev -= shift
        mean = means[0] + shift
        mean[2] = wrap_angle(float(mean[2]))
        state.restore(mean, np.einsum("k,kij->ij", w, covs) + (w[:, None] * dev).T @ dev)
        self.updates += 1
        return True

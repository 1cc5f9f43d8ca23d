"""Joint compatibility branch and bound (Neira & Tardos, "Data association in stochastic
mapping using the joint compatibility test", IEEE Trans. Robotics and Automation 17(6), 2001).

Written here because no library in the stack implements it.  The joint test of a hypothesis is
grown one pairing at a time from the Cholesky factor of the hypothesis before it
(:meth:`JcbbPolicy._search`), so that a node costs ``O(t^2)`` for ``t`` pairings, not ``O(t^3)``.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg.lapack import dtrtrs

from twinslam.frontend.association import gates
from twinslam.frontend.association.belief import Innovations, LandmarkBelief, innovations
from twinslam.frontend.errors import InputError
from twinslam.frontend.types import Association, Decision, FloatArray, IntArray, Observations

if TYPE_CHECKING:
    from twinslam.frontend.association.config import AssociationConfig

log = logging.getLogger(__name__)


class JcbbPolicy:
    """Joint compatibility branch and bound (Neira & Tardos 2001), configured by the gates and
    the ``jcbb_*`` fields of :class:`~twinslam.frontend.association.config.AssociationConfig`.

    A hypothesis pairs some observations one-to-one with landmarks.  Its joint innovation
    ``nu = [y_1; ...; y_n]`` has covariance ``C = H P H^T + blockdiag(R_i)``, where ``H P H^T``
    is ``belief.joint_hph`` over the paired landmarks: it holds the cross terms through the
    shared pose uncertainty, so a pose error that moves every observation alike is recognised
    as one error.  The hypothesis is jointly compatible when ``D2 = nu^T C^-1 nu`` is below
    ``chi2.ppf(jcbb_confidence, 2 n)``.  Depth-first over the observations (fewest candidates
    first), each one paired with an individually compatible landmark (``d2 < match_gate_d2``,
    nearest first) or left unpaired; a branch is cut when it cannot reach the best number of
    pairings found so far.  The best hypothesis has the most pairings and, among those, the
    least ``D2``.  The search stops after ``jcbb_max_nodes`` nodes (a count of work, so that a run
    is reproducible from its configuration on any machine) or, if set, after the wall-clock
    safety stop ``jcbb_max_time_s``; then it returns the best hypothesis so far, and
    :meth:`diagnostics` counts the searches each limit cut short.

    Unpaired observations: ``NEW`` when ``d2 > new_gate_d2`` for every landmark, otherwise
    ``REJECTED``.  ``distance`` of a match is its individual ``d2``.

    **Ambiguous hypotheses** (``jcbb_ambiguity_margin_d2 > 0``).  With a large pose uncertainty a
    whole constellation can fit two places of the map: after a long stretch without landmarks
    two clusters of look-alike landmarks are both jointly compatible, and the best ``D2`` only
    says which one the drifted pose happens to favour.  Committing to it is a coin toss that a
    filter cannot undo and that moves the map.  So the search also keeps every hypothesis with
    the best number of pairings (the bound already visits them all), and a pairing ``i -> j``
    of the best hypothesis is ``REJECTED`` when some other of them with
    ``D2 < D2_best + jcbb_ambiguity_margin_d2`` pairs ``i`` with a landmark ``k`` standing farther
    than ``jcbb_ambiguity_radius_m`` from ``j``.  The margin is the likelihood ratio
    ``exp(margin / 2)`` the best must win by (4: about 7.4).  Pairings every close rival agrees
    on are kept, and so are rivals that only trade ``j`` for a neighbour within the radius: a
    cluster's own landmarks seen from afar are told apart by the careful rules' rule 1
    (:class:`~twinslam.frontend.association.careful.TentativePolicy`),
    and rejecting every frame in which two neighbours could swap starves the estimator of the
    updates that shrink its uncertainty.

    **What a pairing must be worth** (``jcbb_unpaired_cost_d2`` finite).  The classic ranking
    puts any hypothesis with more pairings first, however much worse its ``D2``.  Where landmarks
    stand in a row at the spacing of their neighbours, a robot seeing a mapped one and an
    unmapped one next to it can pair both by shifting the row one place: jointly compatible,
    and preferred to the hypothesis that pairs the mapped one with its own landmark and leaves
    the other unpaired (a new landmark).  Priced, the best hypothesis is the one of least
    ``D2 + jcbb_unpaired_cost_d2 * (unpaired observations)``, so a pairing is kept only when it
    raises the joint ``D2`` by less than the cost: with the cost at ``match_gate_d2``, the
    innovation a pairing adds *given the others* must pass the same gate an observation
    matched alone must pass.  The bound cuts a branch once its ``D2`` plus the cost of the
    observations it left unpaired reaches the best score (plus the ambiguity margin when
    rivals are kept); rivals are the hypotheses within the margin of the best score.

    **After a blind stretch** (``jcbb_reacquire_after_s`` set; off by default).  When the robot
    has seen nothing it could pair for that long, its pose may be off by more than its
    covariance says: odometry through a long turn errs by more than its noise model admits, and
    then a lone sighting can fit a wrong landmark better than the right one, because the wrong
    one happens to stand where the drifted pose predicts.  A small margin then commits to it,
    every later match follows the wrong pose, and the map is built a second time.  So from the
    first search after such a stretch until a pairing is kept, a search with one observation
    that has candidates is judged with the margin ``jcbb_reacquire_margin_d2`` (at
    ``match_gate_d2``: any rival pairing with a far landmark that is not worse by a whole gate
    rejects it); a batch of several is left to the joint test and the usual margin.  Before the
    first pairing of a run there is no map to re-acquire.  :meth:`diagnostics` counts these
    searches and the pairings they dropped.  On MR.CLAM it repairs one failing robot and ruins
    another whose filter is uncertain after its stretches (every lone sighting then has a far
    rival, and the filter starves): measured in ``docs/mrclam.md``, not in the shipped overlay.
    """

    name = "jcbb"

    def __init__(self, config: AssociationConfig) -> None:
        self.config = config
        #: nodes visited by the last call (for diagnostics and tests)
        self.last_nodes = 0
        #: observations whose pairing the last call dropped as ambiguous
        self.last_ambiguous: tuple[int, ...] = ()
        self._searches = 0
        self._node_stops = 0
        self._time_stops = 0
        after = config.jcbb_reacquire_after_s
        self._reacquire_after_ns = None if after is None else int(after * 1e9)
        self._last_paired_ns: int | None = None
        self._reacquire_searches = 0
        self._reacquire_dropped = 0

    def diagnostics(self) -> dict[str, float]:
        """Joint searches run, and those the node budget or the wall-clock safety stop cut
        short (a run with ``jcbb_time_stops`` above 0 is not reproducible from its config);
        with ``jcbb_reacquire_after_s``, the searches after a blind stretch and the pairings
        they dropped as ambiguous."""
        out: dict[str, float] = {
            "jcbb_searches": self._searches,
            "jcbb_node_stops": self._node_stops,
            "jcbb_time_stops": self._time_stops,
        }
        if self._reacquire_after_ns is not None:
            out["jcbb_reacquire_searches"] = self._reacquire_searches
            out["jcbb_reacquire_dropped"] = self._reacquire_dropped
        return out

    def _lone_after_blind_stretch(self, stamp_ns: int, pairable: int) -> bool:
        """Whether a search at ``stamp_ns`` with ``pairable`` observations that have
        candidates is a lone sighting after a blind stretch (class docstring)."""
        after, last = self._reacquire_after_ns, self._last_paired_ns
        return pairable == 1 and after is not None and last is not None and stamp_ns - last >= after

    def associate(self, observations: Observations, belief: LandmarkBelief) -> list[Association]:
        trivial = gates.trivial(observations, belief)
        if trivial is not None:
            return trivial
        k = len(observations)
        if belief.joint_hph is None:
            raise InputError(
                "jcbb needs the joint H P H^T of the candidate landmarks, and this back end's "
                "belief does not provide joint_hph: choose the mahalanobis policy"
            )
        inn = innovations(observations, belief)
        d2 = inn.d2
        compat = d2 < self.config.match_gate_d2
        cands = [np.flatnonzero(compat[i])[np.argsort(d2[i, compat[i]])] for i in range(k)]
        pairable = sorted((i for i in range(k) if len(cands[i])), key=lambda i: len(cands[i]))
        best: dict[int, int] = {}
        self.last_ambiguous = ()
        if pairable:
            reacquiring = self._lone_after_blind_stretch(observations.stamp_ns, len(pairable))
            c = self.config
            margin = c.jcbb_reacquire_margin_d2 if reacquiring else c.jcbb_ambiguity_margin_d2
            best, rivals = self._search(observations, belief, inn, cands, pairable, margin)
            if rivals:
                self.last_ambiguous = self._ambiguous(best, rivals, belief.positions)
                for i in self.last_ambiguous:
                    del best[i]
            if reacquiring:
                self._reacquire_searches += 1
                self._reacquire_dropped += len(self.last_ambiguous)
            if best:
                self._last_paired_ns = observations.stamp_ns
        out = gates.decisions(best, d2, belief, self.config.new_gate_d2)
        for i in self.last_ambiguous:  # compatible with something: never NEW
            out[i] = Association(i, Decision.REJECTED, None, out[i].distance)
        return out

    def _ambiguous(
        self, best: dict[int, int], rivals: list[dict[int, int]], positions: FloatArray
    ) -> tuple[int, ...]:
        """The observations of ``best`` some rival pairs with a landmark farther than
        ``jcbb_ambiguity_radius_m`` from best's."""
        radius = self.config.jcbb_ambiguity_radius_m
        out = []
        for i, j in best.items():
            for rival in rivals:
                k = rival.get(i)
                if k is None or k == j:
                    continue
                if float(np.hypot(*(positions[k] - positions[j]))) > radius:
                    out.append(i)
                    break
        return tuple(sorted(out))

    def _search(
        self,
        observations: Observations,
        belief: LandmarkBelief,
        inn: Innovations,
        cands: list[IntArray],
        pairable: list[int],
        margin: float,
    ) -> tuple[dict[int, int], list[dict[int, int]]]:
        """The best hypothesis and its rivals within ``margin`` (class docstring; none when
        the margin is 0)."""
        assert belief.joint_hph is not None
        union = sorted({int(j) for i in pairable for j in cands[i]})
        joint = np.asarray(belief.joint_hph(union), dtype=np.float64)
        if joint.shape != (2 * len(union), 2 * len(union)) or not np.isfinite(joint).all():
            raise InputError(
                f"landmark belief: joint_hph of {len(union)} landmarks must be a finite "
                f"({2 * len(union)}, {2 * len(union)}) matrix, got shape {joint.shape}"
            )
        slot = {j: t for t, j in enumerate(union)}
        joint_gates = gates.joint_gates(self.config.jcbb_confidence, len(pairable))
        n_levels = len(pairable)
        limit_s = self.config.jcbb_max_time_s
        deadline = math.inf if limit_s is None else time.monotonic() + limit_s
        state = {"nodes": 0, "stopped": False, "timed_out": False}
        best_pairs: list[tuple[int, int]] = []
        best_d2 = math.inf
        max_nodes = self.config.jcbb_max_nodes
        keep_rivals = margin > 0
        cost = self.config.jcbb_unpaired_cost_d2
        priced = math.isfinite(cost)  # else the classic ranking: most pairings, then least D2
        slack = margin if keep_rivals else 0.0
        best_score = math.inf  # priced: D2 + cost * unpaired of the best leaf
        leaves: list[tuple[float, list[tuple[int, int]]]] = []  # with the most pairings so far
        empty = np.zeros((0, 0))

        def extend(
            pairs: list[tuple[int, int]], chol: FloatArray, white: FloatArray, i: int, j: int
        ) -> tuple[FloatArray, FloatArray, float] | None:
            """The joint test of ``pairs + (i, j)`` from that of ``pairs``: with ``C = L L^T``
            and ``w = L^-1 nu`` of the hypothesis so far, the new block row of the Cholesky
            factor is ``[X^T, L_D]`` with ``X = L^-1 B`` and ``L_D L_D^T = D - X^T X``, and the
            joint ``d2`` grows by ``|L_D^-1 (nu_ij - X^T w)|^2``: O(t^2) per node, not O(t^3)."""
            new = 2 * slot[j]
            d = joint[new : new + 2, new : new + 2] + observations.cov[i]
            nu = inn.y[i, j]
            if pairs:
                rows = [2 * slot[jj] + e for _, jj in pairs for e in (0, 1)]
                x, info = dtrtrs(chol, joint[rows, new : new + 2], lower=1)  # LAPACK: L^-1 B
                if info != 0:
                    return None
                d = d - x.T @ x
                nu = nu - x.T @ white
            a, b, c = float(d[0, 0]), float(d[1, 0]), float(d[1, 1])
            if a <= 0.0:
                return None
            l00 = math.sqrt(a)
            l10 = b / l00
            rest = c - l10 * l10
            if rest <= 0.0:
                return None
            l11 = math.sqrt(rest)
            w0 = float(nu[0]) / l00
            w1 = (float(nu[1]) - l10 * w0) / l11
            t = len(white)
            grown = np.zeros((t + 2, t + 2))
            grown[:t, :t] = chol
            if pairs:
                grown[t:, :t] = x.T
            grown[t, t], grown[t + 1, t], grown[t + 1, t + 1] = l00, l10, l11
            return grown, np.concatenate([white, [w0, w1]]), w0 * w0 + w1 * w1

        def visit(
            level: int,
            pairs: list[tuple[int, int]],
            used: frozenset[int],
            d2: float,
            chol: FloatArray,
            white: FloatArray,
        ) -> None:
            nonlocal best_pairs, best_d2, best_score
            if state["stopped"]:
                return
            if level == n_levels and priced:
                score = d2 + cost * (n_levels - len(pairs))
                if keep_rivals and score < best_score + margin:
                    leaves.append((score, list(pairs)))
                if score < best_score:
                    best_pairs, best_d2, best_score = list(pairs), d2, score
                return
            if level == n_levels:
                # a rival must come within the margin of the best; at one size the best D2 only
                # falls, so a leaf beyond the margin now stays beyond it
                if keep_rivals and len(pairs) >= len(best_pairs):
                    if len(pairs) > len(best_pairs):
                        leaves.clear()
                    if len(pairs) > len(best_pairs) or d2 < best_d2 + margin:
                        leaves.append((d2, list(pairs)))
                if len(pairs) > len(best_pairs) or (len(pairs) == len(best_pairs) and d2 < best_d2):
                    best_pairs, best_d2 = list(pairs), d2
                return
            i = pairable[level]
            remaining = n_levels - level
            for j in cands[i]:
                if state["stopped"]:
                    return
                jj = int(j)
                if jj in used or (not priced and len(pairs) + remaining < len(best_pairs)):
                    continue
                if state["nodes"] >= max_nodes:
                    state["stopped"] = True
                    return
                if limit_s is not None and time.monotonic() > deadline:
                    state["stopped"] = state["timed_out"] = True
                    return
                state["nodes"] += 1
                grown = extend(pairs, chol, white, i, jj)
                if grown is None:
                    continue
                trial_d2 = d2 + grown[2]
                # priced: D2 only grows and the unpaired so far stay unpaired
                if priced and trial_d2 + cost * (level - len(pairs)) >= best_score + slack:
                    continue
                if trial_d2 < joint_gates[len(pairs)]:
                    visit(level + 1, [*pairs, (i, jj)], used | {jj}, trial_d2, grown[0], grown[1])
            if priced:
                if d2 + cost * (level + 1 - len(pairs)) < best_score + slack:
                    visit(level + 1, pairs, used, d2, chol, white)
            elif len(pairs) + remaining - 1 >= len(best_pairs):
                visit(level + 1, pairs, used, d2, chol, white)

        visit(0, [], frozenset(), 0.0, empty, np.zeros(0))
        self.last_nodes = int(state["nodes"])
        self._searches += 1
        if state["timed_out"]:
            self._time_stops += 1
        elif state["stopped"]:
            self._node_stops += 1
        if state["stopped"]:
            log.debug(
                "jcbb stopped after %d nodes; best hypothesis so far has %d pairings",
                state["nodes"],
                len(best_pairs),
            )
        top = best_score if priced else best_d2  # leaves carry the score or the D2
        near = top + margin
        rivals = [dict(p) for d, p in leaves if p and p != best_pairs and d < near]
        return dict(best_pairs), rivals

"""The association configuration (one frozen dataclass, defaults defined here once) and
:func:`make_policy`, which builds the policy it names.

Every policy takes this configuration and reads its own fields: ``known`` reads
``known_gate_d2``, ``nearest`` reads ``nearest_max_distance_m``, ``mahalanobis`` the two gates,
``jcbb`` the gates and the ``jcbb_*`` fields, and the careful rules (:class:`CarefulConfig`,
:class:`~twinslam.frontend.association.careful.TentativePolicy`) the gates and ``careful``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

from twinslam.frontend.association.belief import AssociationPolicy
from twinslam.frontend.association.careful import TentativePolicy
from twinslam.frontend.association.jcbb import JcbbPolicy
from twinslam.frontend.association.simple import (
    GatedKnownPolicy,
    KnownPolicy,
    MahalanobisPolicy,
    NearestPolicy,
)
from twinslam.frontend.checks import require_choice, require_nonnegative, require_positive
from twinslam.frontend.errors import ConfigError

PolicyName = Literal["known", "nearest", "mahalanobis", "jcbb"]


@dataclass(frozen=True, slots=True)
class CarefulConfig:
    """The careful rules of unknown association (:class:`TentativePolicy`, rules 1-5); off by
    default.  With ``enabled`` and a policy other than ``known``, :func:`make_policy` wraps the
    policy in them.

    - ``ambiguity_margin_d2`` / ``ambiguity_radius_m`` (rule 1): a match is dropped when another
      free landmark within the radius of it is compatible and less than the margin worse.
    - ``distinct_d2`` (rule 2): two observations of one frame are distinct landmarks when they
      differ by more than this squared distance against the per-frame noise.
    - ``confirmations`` / ``window_s`` / ``candidate_radius_m`` (rule 3): a new landmark is
      added after this many sightings, each within the window of the one before, within the
      radius (plus three times the observation's spread) of the tentative landmark.
    - ``frame_range_std_per_m`` / ``frame_bearing_std_rad`` (rule 2): the noise of one frame
      (range standard deviation per metre of range, bearing standard deviation) without the
      time-correlated part that the measurement covariance may include; two observations of
      one frame share that part.  A property of the sensor, so there is no default: both must
      be given when ``enabled``.
    - ``rigid_tolerance_m`` / ``rigid_tolerance_per_m`` (rule 4): how far the distance between
      two matched observations may differ from that of their landmarks, plus a fraction of the
      two ranges.
    - ``new_min_distance_m`` (rule 5, off at 0): no new landmark this close to a mapped one.

    The defaults are those of ``TentativePolicy``'s keyword arguments before this class existed
    (the same as the MR.CLAM source's ``CarefulAssociation`` for every field but the two frame
    noises, which ``TentativePolicy`` had no default for).
    """

    enabled: bool = False
    ambiguity_margin_d2: float = 4.0
    ambiguity_radius_m: float = 0.5
    distinct_d2: float = 16.0
    confirmations: int = 3
    window_s: float = 2.0
    candidate_radius_m: float = 0.15
    frame_range_std_per_m: float | None = None
    frame_bearing_std_rad: float | None = None
    rigid_tolerance_m: float = 0.3
    rigid_tolerance_per_m: float = 0.05
    new_min_distance_m: float = 0.0

    def __post_init__(self) -> None:
        require_positive(
            "CarefulConfig",
            ambiguity_radius_m=self.ambiguity_radius_m,
            distinct_d2=self.distinct_d2,
            window_s=self.window_s,
            candidate_radius_m=self.candidate_radius_m,
            rigid_tolerance_m=self.rigid_tolerance_m,
            rigid_tolerance_per_m=self.rigid_tolerance_per_m,
        )
        require_nonnegative(
            "CarefulConfig",
            ambiguity_margin_d2=self.ambiguity_margin_d2,
            new_min_distance_m=self.new_min_distance_m,
        )
        if isinstance(self.confirmations, bool) or not (
            isinstance(self.confirmations, int) and self.confirmations >= 1
        ):
            raise ConfigError(
                f"CarefulConfig.confirmations must be an integer >= 1, got {self.confirmations!r}"
            )
        if self.frame_range_std_per_m is not None:
            require_positive("CarefulConfig", frame_range_std_per_m=self.frame_range_std_per_m)
        if self.frame_bearing_std_rad is not None:
            require_positive("CarefulConfig", frame_bearing_std_rad=self.frame_bearing_std_rad)
        if self.enabled:
            self.frame_noise()

    def frame_noise(self) -> tuple[float, float]:
        """``(frame_range_std_per_m, frame_bearing_std_rad)``; :class:`ConfigError` if unset."""
        r, b = self.frame_range_std_per_m, self.frame_bearing_std_rad
        if r is None or b is None:
            name = "frame_range_std_per_m" if r is None else "frame_bearing_std_rad"
            raise ConfigError(
                f"CarefulConfig.{name} must be given for the careful rules (the per-frame noise "
                f"of the sensor)"
            )
        return r, b


@dataclass(frozen=True, slots=True)
class AssociationConfig:
    """Which policy, and its settings.

    ``policy``: ``known`` takes the landmark ids the sensor reports (the fake landmark sensor,
    barcoded landmarks; in a simulated world a detector's cylinders, corners and door edges are
    labelled with their true landmarks from the ground truth, :mod:`twinslam.compare.truth_labels`);
    ``nearest``, ``mahalanobis`` and ``jcbb`` decide without ids.

    Gates are on the **squared** Mahalanobis distance ``d2 = y^T S^-1 y``, chi-square with 2
    degrees of freedom for a correct match (:mod:`~twinslam.frontend.association.gates`):

    - ``match_gate_d2 = 16`` (4 sigma): below it an observation may match; a correct match
      exceeds it with probability ``P(chi2_2 > 16) = e^-8 = 3.4e-4``.
    - ``new_gate_d2 = 100`` (10 sigma): above it for every landmark, an observation is a new
      landmark; between the gates it is rejected (no update).  A correct match exceeds 100 with
      probability 2e-22.  The upper gate must stay below the ``d2`` of neighbouring landmarks
      against each other: a landmark within the upper gate of a mapped one is never added.
    - ``known_gate_d2 = 100`` (10 sigma, as ``new_gate_d2``; ``known`` only; ``None``: off):
      a ``MATCHED`` decision whose ``d2`` against the landmark its id names exceeds it is
      ``REJECTED`` and reported, never applied (:class:`GatedKnownPolicy`): a correct match of
      a consistent estimator exceeds it with probability 2e-22, so what it rejects is a
      misread id or an event the estimator's models do not explain (a kidnap, a large bump,
      a badly overconfident belief).  An estimator that such an event left farther from the
      truth than the gate allows rejects every later sighting of the landmarks it knows: the
      rejections are reported, and a run summary names them (``twinslam run``).  ``None``
      applies every innovation, however large; a tighter gate (e.g. 16) suits a sensor that
      misreads ids.
    - ``nearest_max_distance_m = 0.3``: the ``nearest`` policy's threshold on the map-frame
      Euclidean distance; choose it below half the spacing of neighbouring landmarks.
    - ``jcbb_confidence``: the joint compatibility gate of ``jcbb`` is
      ``chi2.ppf(jcbb_confidence, 2 n)`` for ``n`` pairings; individual compatibility
      (``d2 < match_gate_d2``) pre-gates the candidates.
    - ``jcbb_max_nodes``: the search stops after this many nodes and returns the best
      hypothesis found so far (a count of work: the same configuration gives the same decisions
      on any machine, however loaded).
    - ``jcbb_max_time_s`` (``None``: off): a wall-clock safety stop for the search; a search it
      cuts short is counted (``jcbb_time_stops`` in the back end's diagnostics in
      ``metrics.json``), and such a run depends on the machine's speed.
    - ``jcbb_ambiguity_margin_d2`` / ``jcbb_ambiguity_radius_m``: above 0, a pairing of
      ``jcbb``'s best hypothesis is dropped when another hypothesis with as many pairings,
      jointly compatible and within this much joint ``D2`` of the best, pairs that observation
      with a landmark farther than the radius from the best's (:class:`JcbbPolicy`); a margin
      of 0 (the default) is the classic JCBB, which always commits to its best hypothesis.
    - ``jcbb_reacquire_after_s`` (``None``: off) / ``jcbb_reacquire_margin_d2``: after a blind
      stretch (no pairing by ``jcbb`` for at least this long, once it has paired), a lone
      sighting (one observation with candidates) is judged with the ambiguity margin
      ``jcbb_reacquire_margin_d2`` instead of ``jcbb_ambiguity_margin_d2``, until a pairing is
      kept (:class:`JcbbPolicy`, "After a blind stretch").
    - ``jcbb_unpaired_cost_d2``: what leaving an observation unpaired costs in ``jcbb``'s
      ranking of hypotheses, in units of joint ``D2``.  Infinite (the default) is the classic
      JCBB: the most pairings win, then the least ``D2``.  Finite, the best hypothesis is the one
      of least ``D2 + cost * unpaired``: a pairing is only worth adding when it raises the joint
      ``D2`` by less than ``cost`` (:class:`JcbbPolicy`, "What a pairing must be worth").
    - ``careful``: the careful rules (:class:`CarefulConfig`) around any policy but ``known``.
    """

    policy: PolicyName = "mahalanobis"
    nearest_max_distance_m: float = 0.3
    match_gate_d2: float = 16.0
    new_gate_d2: float = 100.0
    known_gate_d2: float | None = 100.0
    jcbb_confidence: float = 0.999
    jcbb_max_nodes: int = 20_000
    jcbb_max_time_s: float | None = None
    jcbb_ambiguity_margin_d2: float = 0.0
    jcbb_ambiguity_radius_m: float = 0.0
    jcbb_unpaired_cost_d2: float = math.inf
    jcbb_reacquire_after_s: float | None = None
    jcbb_reacquire_margin_d2: float = 16.0
    careful: CarefulConfig = dataclasses.field(default_factory=CarefulConfig)

    def __post_init__(self) -> None:
        require_choice(
            "AssociationConfig", "policy", self.policy, ("known", "nearest", "mahalanobis", "jcbb")
        )
        require_positive(
            "AssociationConfig",
            nearest_max_distance_m=self.nearest_max_distance_m,
            match_gate_d2=self.match_gate_d2,
            new_gate_d2=self.new_gate_d2,
        )
        if self.jcbb_max_time_s is not None:
            require_positive("AssociationConfig", jcbb_max_time_s=self.jcbb_max_time_s)
        if self.jcbb_reacquire_after_s is not None:
            require_positive(
                "AssociationConfig", jcbb_reacquire_after_s=self.jcbb_reacquire_after_s
            )
        if self.known_gate_d2 is not None:
            require_positive("AssociationConfig", known_gate_d2=self.known_gate_d2)
        if self.new_gate_d2 < self.match_gate_d2:
            raise ConfigError(
                f"AssociationConfig.new_gate_d2 ({self.new_gate_d2}) must be at least "
                f"match_gate_d2 ({self.match_gate_d2})"
            )
        require_nonnegative(
            "AssociationConfig",
            jcbb_ambiguity_margin_d2=self.jcbb_ambiguity_margin_d2,
            jcbb_ambiguity_radius_m=self.jcbb_ambiguity_radius_m,
            jcbb_reacquire_margin_d2=self.jcbb_reacquire_margin_d2,
        )
        require_positive(
            "AssociationConfig", allow_inf=True, jcbb_unpaired_cost_d2=self.jcbb_unpaired_cost_d2
        )
        if not 0.0 < self.jcbb_confidence < 1.0:
            raise ConfigError(
                f"AssociationConfig.jcbb_confidence must be in (0, 1), got {self.jcbb_confidence}"
            )
        if isinstance(self.jcbb_max_nodes, bool) or not (
            isinstance(self.jcbb_max_nodes, int) and self.jcbb_max_nodes >= 1
        ):
            raise ConfigError(
                f"AssociationConfig.jcbb_max_nodes must be a positive integer, "
                f"got {self.jcbb_max_nodes!r}"
            )
        if not isinstance(self.careful, CarefulConfig):
            raise ConfigError(
                f"AssociationConfig.careful must be a CarefulConfig, got {self.careful!r}"
            )


def make_policy(config: AssociationConfig) -> AssociationPolicy:
    """The policy ``config.policy`` names, with its settings: ``known`` is :class:`KnownPolicy`,
    or :class:`GatedKnownPolicy` with ``known_gate_d2``; the others are wrapped in
    :class:`TentativePolicy` when ``careful.enabled``.  Careful rules hold state: build one
    policy per run (and per back end)."""
    if config.policy == "known":
        return KnownPolicy() if config.known_gate_d2 is None else GatedKnownPolicy(config)
    inner: AssociationPolicy
    if config.policy == "nearest":
        inner = NearestPolicy(config)
    elif config.policy == "mahalanobis":
        inner = MahalanobisPolicy(config)
    else:
        inner = JcbbPolicy(config)
    return TentativePolicy(inner, config) if config.careful.enabled else inner

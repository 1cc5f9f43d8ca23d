"""The association configuration's options any source may turn on: ``known_gate_d2`` (known
association gated against misread ids) and ``careful`` (the careful rules around an unknown
association policy), and :func:`make_policy` building from them what the MR.CLAM source's
parameters built before they became ordinary options, decision for decision."""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import math
from typing import Any

import numpy as np
import pytest

from tests.beliefs import belief_from_state
from twinslam.frontend.association import (
    AssociationConfig,
    AssociationPolicy,
    CarefulConfig,
    GatedKnownPolicy,
    JcbbPolicy,
    KnownPolicy,
    MahalanobisPolicy,
    NearestPolicy,
    TentativePolicy,
    make_policy,
)
from twinslam.frontend.config import build, to_dict
from twinslam.frontend.errors import ConfigError
from twinslam.frontend.se2 import Pose2, wrap_angles
from twinslam.frontend.sources.mrclam import MrclamSource
from twinslam.frontend.types import FloatArray, Observations

#: per-frame noise of the careful rules in the tests that build them by hand
FRAME: dict[str, Any] = {"frame_range_std_per_m": 0.010, "frame_bearing_std_rad": 0.0097}


def clustered_world() -> FloatArray:
    """Landmarks in pairs 0.25 m apart, the pairs 2 m apart on a ring: close neighbours that
    can trade observations, and clusters a drifting pose can confuse."""
    angles = np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)
    centres = np.column_stack([4.0 * np.cos(angles), 4.0 * np.sin(angles)])
    offset = np.column_stack([-np.sin(angles), np.cos(angles)]) * 0.125
    return np.concatenate([centres + offset, centres - offset])


def decide_along_a_circle(policy: AssociationPolicy, *, ids: bool) -> list[tuple[str, int | None]]:
    """Every decision of ``policy`` along 300 camera frames (0.2 s apart) of a robot driving a
    circle of radius 2 m inside :func:`clustered_world`, seeded: range-bearing observations
    within 4.5 m and 0.8 rad with the noise of mrclam.yaml's ``measurement``, and a spurious
    detection in one frame of ten; with ``ids``, one observation in 25 carries a wrong id.  The
    belief's pose drifts from the true one by a random walk; a landmark enters its map, at its
    true position plus 3 cm of noise, after its third frame in view.  The inputs do not depend
    on the decisions."""
    rng = np.random.default_rng(7)
    world = clustered_world()
    n = len(world)
    landmark_ids = np.arange(n) + 6
    r_std, b_std = 0.023, 0.0175
    seen = np.zeros(n, dtype=int)
    mapped_at = world + rng.normal(scale=0.03, size=world.shape)
    drift = np.zeros(3)
    out: list[tuple[str, int | None]] = []
    for k in range(300):
        phi = 2.0 * math.pi * k / 300
        truth = Pose2(2.0 * math.cos(phi), 2.0 * math.sin(phi), phi + math.pi / 2)
        drift += rng.normal(scale=[0.02, 0.02, 0.008])
        drift *= 0.97
        believed = Pose2(truth.x + drift[0], truth.y + drift[1], truth.theta + drift[2])
        rel = truth.inverse().apply(world)
        r = np.hypot(rel[:, 0], rel[:, 1])
        b = np.arctan2(rel[:, 1], rel[:, 0])
        visible = np.flatnonzero((r < 4.5) & (np.abs(b) < 0.8))
        mapped = np.flatnonzero(seen >= 3)
        seen[visible] += 1
        if visible.size == 0:
            continue
        r_obs = r[visible] * (1.0 + rng.normal(scale=r_std, size=visible.size))
        b_obs = wrap_angles(b[visible] + rng.normal(scale=b_std, size=visible.size))
        cov = np.zeros((visible.size, 2, 2))
        cov[:, 0, 0] = (r_std * r_obs) ** 2
        cov[:, 1, 1] = b_std**2
        obs_ids = landmark_ids[visible].copy()
        wrong = rng.random(visible.size) < 0.04
        obs_ids[wrong] = rng.integers(6, 6 + n, size=int(wrong.sum()))
        if rng.random() < 0.1:  # a spurious detection
            r_obs = np.append(r_obs, rng.uniform(1.0, 4.0))
            b_obs = np.append(b_obs, rng.uniform(-0.8, 0.8))
            cov = np.concatenate([cov, cov[:1]])
            obs_ids = np.append(obs_ids, 99)
        if len(np.unique(obs_ids)) < len(obs_ids):
            obs_ids[: visible.size] = landmark_ids[visible]
        observations = Observations(
            k * 200_000_000, r_obs, b_obs, cov, obs_ids if ids else None
        )
        m = len(mapped)
        p = np.diag([0.05**2, 0.05**2, 0.02**2] + [0.03**2] * (2 * m))
        belief = belief_from_state(believed, landmark_ids[mapped], mapped_at[mapped], p)
        out += [(a.decision.name, a.landmark_id) for a in policy.associate(observations, belief)]
    return out


def shipped_config(policy: str) -> AssociationConfig:
    """The association options the MR.CLAM source recommends (its overlay's ``association``,
    with ``known_gate_d2`` against misread barcodes and the ``careful`` rules)."""
    values = {**MrclamSource.recommended()["association"], "policy": policy}
    return build(AssociationConfig, values)


#: decisions along :func:`decide_along_a_circle` of the policies the MR.CLAM source's own
#: builder made from its shipped parameters before the careful rules and the id gate became
#: ordinary association options (count of MATCHED, NEW, REJECTED; sha256 of the decision list,
#: first 16 hex digits): the options must decide exactly as it did
SHIPPED_DECISIONS = {
    "known": ((825, 88, 14), "60f44bc2f64cb203"),
    "nearest": ((745, 45, 137), "9da77726e97fb406"),
    "mahalanobis": ((842, 68, 17), "30474096448fda22"),
    "jcbb": ((839, 66, 22), "a968e8cf4876fb47"),
}


@pytest.mark.parametrize("policy", ["known", "nearest", "mahalanobis", "jcbb"])
def test_make_policy_decides_as_the_mrclam_sources_own_builder_did(policy: str) -> None:
    config = shipped_config(policy)
    assert config.careful.enabled
    ours = decide_along_a_circle(make_policy(config), ids=policy == "known")
    counts = collections.Counter(d for d, _ in ours)
    digest = hashlib.sha256(repr(ours).encode()).hexdigest()[:16]
    assert ((counts["MATCHED"], counts["NEW"], counts["REJECTED"]), digest) == (
        SHIPPED_DECISIONS[policy]
    )


def test_the_careful_rules_and_the_id_gate_change_decisions_in_that_scenario() -> None:
    """The scenario above exercises the options: without them the decisions differ."""
    for policy in ("known", "mahalanobis", "jcbb"):
        plain = shipped_config(policy)
        bare = dataclasses.replace(plain, careful=CarefulConfig(), known_gate_d2=None)
        assert decide_along_a_circle(make_policy(bare), ids=policy == "known") != (
            decide_along_a_circle(make_policy(shipped_config(policy)), ids=policy == "known")
        )


def test_make_policy_wraps_and_gates_as_configured() -> None:
    careful = CarefulConfig(enabled=True, **FRAME)
    ungated = AssociationConfig(policy="known", known_gate_d2=None)
    assert isinstance(make_policy(ungated), KnownPolicy)
    assert isinstance(make_policy(AssociationConfig(policy="known")), GatedKnownPolicy)  # default
    gated = make_policy(AssociationConfig(policy="known", known_gate_d2=9.0, careful=careful))
    assert isinstance(gated, GatedKnownPolicy)  # the careful rules are for unknown association
    assert gated.gate_d2 == 9.0
    for name, cls in (
        ("nearest", NearestPolicy),
        ("mahalanobis", MahalanobisPolicy),
        ("jcbb", JcbbPolicy),
    ):
        config = AssociationConfig(policy=name, careful=careful)  # type: ignore[arg-type]
        wrapped = make_policy(config)
        assert isinstance(wrapped, TentativePolicy)
        assert isinstance(wrapped.inner, cls)
        assert wrapped.name == name
        assert wrapped.careful is careful
        off = AssociationConfig(policy=name, careful=CarefulConfig(**FRAME))  # type: ignore[arg-type]
        assert isinstance(make_policy(off), cls)


def test_careful_config_defaults_validation_and_round_trip() -> None:
    assert not CarefulConfig().enabled
    assert (CarefulConfig().confirmations, CarefulConfig().new_min_distance_m) == (3, 0.0)
    with pytest.raises(ConfigError, match="frame_range_std_per_m"):
        CarefulConfig(enabled=True)
    with pytest.raises(ConfigError, match="frame_bearing_std_rad"):
        CarefulConfig(enabled=True, frame_range_std_per_m=0.01)
    with pytest.raises(ConfigError, match="frame_range_std_per_m"):
        TentativePolicy(KnownPolicy(), AssociationConfig())  # no per-frame noise given
    with pytest.raises(ConfigError, match="confirmations"):
        CarefulConfig(confirmations=0)
    with pytest.raises(ConfigError, match="distinct_d2"):
        CarefulConfig(distinct_d2=math.nan)
    with pytest.raises(ConfigError, match="known_gate_d2"):
        AssociationConfig(known_gate_d2=-1.0)
    with pytest.raises(ConfigError, match=r"careful\.confirmations"):
        build(AssociationConfig, {"careful": {"confirmations": 1.5}})
    config = shipped_config("jcbb")
    assert build(AssociationConfig, to_dict(config)) == config
    assert build(AssociationConfig, to_dict(AssociationConfig())) == AssociationConfig()


def test_gated_known_policy_rejects_a_misread_barcode() -> None:
    from twinslam.frontend.association import AssociationConfig, GatedKnownPolicy, LandmarkBelief
    from twinslam.frontend.noise import RangeBearingNoise
    from twinslam.frontend.se2 import Pose2
    from twinslam.frontend.types import Decision, Observations

    # one mapped landmark, id 9, predicted at range 3 m, bearing 0.1 rad
    belief = LandmarkBelief(
        Pose2(0.0, 0.0, 0.0),
        np.array([9]),
        np.array([[3.0 * math.cos(0.1), 3.0 * math.sin(0.1)]]),
        np.array([[3.0, 0.1]]),
        np.array([np.diag([0.01**2, 0.005**2])]),
    )
    noise = RangeBearingNoise(range_std_m=0.0, range_std_per_m=0.02, bearing_std_rad=0.02)
    policy = GatedKnownPolicy(AssociationConfig(policy="known", known_gate_d2=16.0))

    def decide(range_m: float, bearing_rad: float, landmark_id: int) -> tuple[Decision, float]:
        r = np.array([range_m])
        obs = Observations(7, r, np.array([bearing_rad]), noise.covs(r), np.array([landmark_id]))
        (a,) = policy.associate(obs, belief)
        return a.decision, math.inf if a.distance is None else a.distance

    good, d2_good = decide(3.05, 0.12, 9)
    assert good is Decision.MATCHED
    assert d2_good < 16.0
    misread, d2_misread = decide(3.0, 0.1 + 2.6, 9)  # barcode 9 read on another tube
    assert misread is Decision.REJECTED
    assert d2_misread > 1000.0
    assert decide(2.0, -0.3, 11)[0] is Decision.NEW  # first sighting of landmark 11

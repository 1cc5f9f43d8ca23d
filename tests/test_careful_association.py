"""The careful rules of unknown association (:class:`TentativePolicy`): ambiguity, side by side
landmarks, tentative landmarks, rigid consistency, no new landmark next to a mapped one."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from twinslam.frontend.errors import ConfigError


def _two_tube_belief(mapped: int) -> object:
    """Two tubes 0.2 m apart 3 m ahead (the dataset's clusters); ``mapped`` of them in the map,
    with a pose uncertainty that makes both compatible with either observation."""
    from twinslam.frontend.association import LandmarkBelief
    from twinslam.frontend.se2 import Pose2

    pts = np.array([[3.0, 0.1], [3.0, -0.1]])[:mapped]
    d = pts
    pred = np.column_stack([np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0])])
    hph = np.array([np.diag([0.02**2, 0.03**2])] * mapped).reshape(-1, 2, 2)
    return LandmarkBelief(Pose2(0.0, 0.0, 0.0), np.arange(mapped) + 6, pts, pred, hph)


def _tube_obs(bearings: list[float], stamp_ns: int = 0) -> object:
    from twinslam.frontend.noise import RangeBearingNoise
    from twinslam.frontend.types import Observations

    r = np.full(len(bearings), 3.0)
    noise = RangeBearingNoise(range_std_m=0.0, range_std_per_m=0.023, bearing_std_rad=0.0175)
    return Observations(stamp_ns, r, np.array(bearings), noise.covs(r), None)


def test_careful_association_rules() -> None:
    from twinslam.frontend.association import (
        AssociationConfig,
        CarefulConfig,
        MahalanobisPolicy,
        TentativePolicy,
    )
    from twinslam.frontend.types import Decision

    def config(**careful: Any) -> AssociationConfig:
        frame = CarefulConfig(frame_range_std_per_m=0.010, frame_bearing_std_rad=0.0097)
        rules = dataclasses.replace(frame, **careful)
        return AssociationConfig(match_gate_d2=16.0, new_gate_d2=25.0, careful=rules)

    def policy(confirmations: int = 1) -> TentativePolicy:
        c = config(confirmations=confirmations)
        return TentativePolicy(MahalanobisPolicy(c), c)

    b1, b2 = math.atan2(0.1, 3.0), math.atan2(-0.1, 3.0)  # +-0.033 rad
    inner = MahalanobisPolicy(config())
    # 1. ambiguity: one tube seen alone, both mapped and both compatible -> no update
    both = _two_tube_belief(2)
    (a,) = inner.associate(_tube_obs([b1]), both)  # type: ignore[arg-type]
    assert a.decision is Decision.MATCHED  # the inner policy would commit to one of them
    (a,) = policy().associate(_tube_obs([b1]), both)  # type: ignore[arg-type]
    assert a.decision is Decision.REJECTED
    # both seen in one frame: one-to-one, no rival left, both matched to the right tube
    out = policy().associate(_tube_obs([b1, b2]), both)  # type: ignore[arg-type]
    assert [(o.decision, o.landmark_id) for o in out] == [
        (Decision.MATCHED, 6),
        (Decision.MATCHED, 7),
    ]
    # 2. side by side: only tube 6 mapped; the inner policy rejects the second observation
    # (d2 < new gate against tube 6), but 0.067 rad apart in one frame is d2 = 24 > 16 against
    # the per-frame noise of the two: a different tube, so it becomes a new landmark
    one = _two_tube_belief(1)
    first, second = inner.associate(_tube_obs([b1, b2]), one)  # type: ignore[arg-type]
    assert (first.decision, second.decision) == (Decision.MATCHED, Decision.REJECTED)
    first, second = policy().associate(_tube_obs([b1, b2]), one)  # type: ignore[arg-type]
    assert (first.decision, first.landmark_id, second.decision) == (
        Decision.MATCHED,
        6,
        Decision.NEW,
    )
    # 3. tentative landmarks: with 3 confirmations a lone sighting is held back twice
    p = policy(confirmations=3)
    empty = _two_tube_belief(0)
    decisions = [
        p.associate(_tube_obs([b1], stamp_ns=k * 250_000_000), empty)[0].decision  # type: ignore[arg-type]
        for k in range(3)
    ]
    assert decisions == [Decision.REJECTED, Decision.REJECTED, Decision.NEW]
    assert p.candidates == 0
    # a candidate not seen again within the window is forgotten
    p.associate(_tube_obs([b1], stamp_ns=10_000_000_000), empty)  # type: ignore[arg-type]
    p.associate(_tube_obs([b1], stamp_ns=20_000_000_000), empty)  # type: ignore[arg-type]
    assert p.candidates == 1

    # 5. no new landmark next to a mapped one: tube 6 mapped, an observation 0.5 m beyond it
    # is beyond the new gate (NEW for the inner policy) but within 1 m of tube 6 -> rejected;
    # side by side (rule 2) still creates tube 7 next to it; 1.5 m beyond it is a new landmark
    def placed(policy_object: TentativePolicy, r: float) -> Decision:
        obs = _tube_obs([b1])
        far = dataclasses.replace(obs, range_m=np.array([r]))  # type: ignore[type-var]
        return policy_object.associate(far, one)[0].decision  # type: ignore[arg-type]

    near = TentativePolicy(inner, config(confirmations=1, new_min_distance_m=1.0))
    assert (
        inner.associate(dataclasses.replace(_tube_obs([b1]), range_m=np.array([3.5])), one)[  # type: ignore[arg-type,type-var]
            0
        ].decision
        is Decision.NEW
    )
    assert placed(near, 3.5) is Decision.REJECTED
    assert placed(policy(), 3.5) is Decision.NEW  # the rule is off by default
    assert placed(near, 4.5) is Decision.NEW
    assert [o.decision for o in near.associate(_tube_obs([b1, b2]), one)] == [  # type: ignore[arg-type]
        Decision.MATCHED,
        Decision.NEW,
    ]
    # 4. rigid consistency: two observations 0.2 m apart matched to two landmarks 3 m apart in
    # the map (a constellation that fits only under a wrong pose) -> the worse match is dropped
    from twinslam.frontend.association import Association, LandmarkBelief
    from twinslam.frontend.se2 import Pose2

    far = LandmarkBelief(
        Pose2(0.0, 0.0, 0.0),
        np.array([6, 7]),
        np.array([[3.0, 0.1], [3.0, -2.9]]),
        np.zeros((2, 2)),
        np.zeros((2, 2, 2)),
    )
    decided = [
        Association(0, Decision.MATCHED, 6, 1.0),
        Association(1, Decision.MATCHED, 7, 9.0),
    ]
    checked = policy()._rigid_check(_tube_obs([b1, b2]), far, decided)  # type: ignore[arg-type]
    assert [(a.decision, a.landmark_id) for a in checked] == [
        (Decision.MATCHED, 6),
        (Decision.REJECTED, None),
    ]
    close = _two_tube_belief(2)
    assert policy()._rigid_check(_tube_obs([b1, b2]), close, decided) == decided  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="confirmations"):
        policy(confirmations=0)
    with pytest.raises(ConfigError, match="new_min_distance_m"):
        config(new_min_distance_m=-1.0)

"""The contract both back ends obey, tested on both: one rule for a batch of decisions
(:meth:`Observations.check_associations`), refused before anything changes."""

from __future__ import annotations

import numpy as np
import pytest

from twinslam.ekf.slam import EkfConfig, EkfSlam
from twinslam.frontend.association import KnownPolicy
from twinslam.frontend.backend import Backend
from twinslam.frontend.errors import TwinslamError
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import Association, Decision, Observations
from twinslam.graph.slam import GraphConfig, GraphSlam


def _backend(kind: str) -> Backend:
    start, cov = Pose2(0.0, 0.0, 0.0), np.diag([1e-4, 1e-4, 1e-4])
    if kind == "ekf":
        return EkfSlam(EkfConfig(), initial_pose=start, initial_cov=cov, policy=KnownPolicy())
    return GraphSlam(GraphConfig(), initial_pose=start, initial_cov=cov, policy=KnownPolicy())


def _two(stamp_ns: int = 1) -> Observations:
    r = np.array([2.0, 2.1])
    cov = np.array([np.diag([0.01**2, 0.01**2])] * 2)
    return Observations(stamp_ns, r, np.array([0.3, 0.32]), cov)


@pytest.mark.parametrize("kind", ["ekf", "graph"])
def test_a_match_to_a_landmark_created_in_the_same_batch_is_refused(kind: str) -> None:
    backend = _backend(kind)
    decisions = [Association(0, Decision.NEW, 7), Association(1, Decision.MATCHED, 7)]
    with pytest.raises(TwinslamError, match="created NEW in this batch"):
        backend.update(_two(), decisions)
    assert len(backend.estimate().landmark_ids) == 0  # refused before anything changed
    # the same landmark created in one batch and matched in the next is what the rule allows
    backend.update(
        _two(1), [Association(0, Decision.NEW, 7), Association(1, Decision.REJECTED, None)]
    )
    report = backend.update(
        _two(2), [Association(0, Decision.MATCHED, 7), Association(1, Decision.REJECTED, None)]
    )
    assert [o.decision for o in report.outcomes] == [Decision.MATCHED, Decision.REJECTED]
    assert backend.estimate().landmark_ids.tolist() == [7]


@pytest.mark.parametrize("kind", ["ekf", "graph"])
@pytest.mark.parametrize(
    ("decisions", "message"),
    [
        ([Association(0, Decision.NEW, 7)], "no decision for observations"),
        (
            [Association(0, Decision.NEW, 7), Association(0, Decision.NEW, 8)],
            "associated twice",
        ),
        (
            [Association(0, Decision.NEW, 7), Association(1, Decision.NEW, 7)],
            "already exists",
        ),
        (
            [Association(0, Decision.MATCHED, 3), Association(1, Decision.REJECTED, None)],
            "not in the map",
        ),
    ],
)
def test_both_back_ends_refuse_the_same_bad_decisions(
    kind: str, decisions: list[Association], message: str
) -> None:
    backend = _backend(kind)
    with pytest.raises(TwinslamError, match=message):
        backend.update(_two(), decisions)
    assert len(backend.estimate().landmark_ids) == 0

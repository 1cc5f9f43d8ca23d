"""Data association: which landmark, if any, each observation belongs to.

Every back end calls a policy with its *own* belief: it describes its map at the current pose as
a :class:`LandmarkBelief` (predicted measurements and the ``H P H^T`` part of each innovation
covariance); a policy adds each observation's own measurement covariance ``R_i`` to form
``S_ij = H_j P H_j^T + R_i`` and returns, per observation, an :class:`Association`: matched to a
landmark, new, or rejected, with the distance it used.

Modules: :mod:`.belief` (the belief, the policy protocol, the innovations), :mod:`.gates`
(chi-square gates and the checks every policy shares), :mod:`.simple` (``known``, ``nearest``,
``mahalanobis``), :mod:`.jcbb` (joint compatibility branch and bound, Neira & Tardos 2001),
:mod:`.careful` (the careful rules for unknown association on real data) and :mod:`.config`
(:class:`AssociationConfig`, :class:`CarefulConfig` and :func:`make_policy`).
"""

from twinslam.frontend.association.belief import (
    AssociationPolicy,
    Innovations,
    LandmarkBelief,
    innovations,
)
from twinslam.frontend.association.careful import TentativePolicy
from twinslam.frontend.association.config import (
    AssociationConfig,
    CarefulConfig,
    PolicyName,
    make_policy,
)
from twinslam.frontend.association.jcbb import JcbbPolicy
from twinslam.frontend.association.simple import (
    GatedKnownPolicy,
    KnownPolicy,
    MahalanobisPolicy,
    NearestPolicy,
)
from twinslam.frontend.types import Association

__all__ = [
    "Association",
    "AssociationConfig",
    "AssociationPolicy",
    "CarefulConfig",
    "GatedKnownPolicy",
    "Innovations",
    "JcbbPolicy",
    "KnownPolicy",
    "LandmarkBelief",
    "MahalanobisPolicy",
    "NearestPolicy",
    "PolicyName",
    "TentativePolicy",
    "innovations",
    "make_policy",
]

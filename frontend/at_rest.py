"""Sightings from a robot at rest: use one, skip the repeats.

A lidar scan taken where the last used one was taken puts its beams on the same points of the
same surfaces, so every error of a detection but the fresh range noise (where the beams fall on
a cylinder, which beams an edge cuts, the fit's bias at the fewest beams) repeats exactly.  A
filter that fuses those sightings as independent divides its covariance by their number while
the error stays: a robot that stands still for seconds becomes over-confident.  The same holds
for a camera's sightings of a barcode and for a compass heading from the same walls.

With :attr:`AtRestConfig.skip` the front end hands on the observations (and wall
segments) of a scan or landmark sample only when the odometry has moved the robot by at least
``distance_m`` or turned it by ``rotation_rad`` since the last sample whose observations were
used, the rule laser SLAM and localisation have long used to decide when a scan is worth
processing (GMapping's ``linearUpdate`` / ``angularUpdate``, Grisetti, Stachniss & Burgard,
IEEE T-RO 23(1), 2007; AMCL's ``update_min_d`` / ``update_min_a``).  The odometry still reaches
the back ends; only the repeated sightings are left out, and the run counts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from twinslam.frontend.checks import require_positive
from twinslam.frontend.se2 import Pose2, wrap_angle


@dataclass(frozen=True, slots=True)
class AtRestConfig:
    """When a sighting repeats the last used one (module docstring).

    - ``skip``: leave out the observations (and wall segments) of a sample taken where the last
      used one was taken; off by default;
    - ``distance_m``, ``rotation_rad``: the odometry's motion since the last used sample [m,
      rad] below both of which a sample counts as a repeat; well under the spacing of 1-degree
      beams on a surface 1 m away (17 mm), where the beams fall on nearly the same points.
    """

    skip: bool = False
    distance_m: float = 0.01
    rotation_rad: float = 0.01

    def __post_init__(self) -> None:
        require_positive("at_rest", distance_m=self.distance_m, rotation_rad=self.rotation_rad)


class AtRestGate:
    """Decides per observation sample whether the robot moved since the last used one.

    :meth:`moved` is fed every odometry pose (``T_odom_base``); :meth:`use` answers for a
    sample and, when it says yes, makes the current pose the reference.  ``skipped`` counts
    the samples it held back.
    """

    def __init__(self, config: AtRestConfig) -> None:
        self.config = config
        self._pose: Pose2 | None = None
        self._used_at: Pose2 | None = None
        self.skipped = 0

    def moved(self, odom_pose: Pose2) -> None:
        self._pose = odom_pose

    def use(self) -> bool:
        """Whether the sample taken now is used (always, when the rule is off)."""
        if not self.config.skip or self._pose is None:
            return True
        ref, now = self._used_at, self._pose
        if ref is not None:
            step = math.hypot(now.x - ref.x, now.y - ref.y)
            turn = abs(wrap_angle(now.theta - ref.theta))
            if step < self.config.distance_m and turn < self.config.rotation_rad:
                self.skipped += 1
                return False
        self._used_at = now
        return True

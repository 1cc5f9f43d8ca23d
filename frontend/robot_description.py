"""The robot description: what the software needs to know about the robot's body.

Wheel radius, track width and encoder ticks (the differential drive,
:class:`twinslam.frontend.diffdrive.DiffDrive`), the collision radius and the lidar's mount in
the base frame (REP 105: ``base_footprint -> base_scan``).  TurtleBot3 Burger defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from twinslam.frontend.checks import require_positive
from twinslam.frontend.diffdrive import (
    TB3_COLLISION_RADIUS_M,
    TB3_LIDAR_X_M,
    TB3_TICKS_PER_REV,
    TB3_TRACK_WIDTH_M,
    TB3_WHEEL_RADIUS_M,
    DiffDrive,
)
from twinslam.frontend.se2 import Pose2


@dataclass(frozen=True, slots=True)
class RobotDescription:
    """What the software needs to know about the robot (TurtleBot3 Burger defaults).

    ``lidar_mount`` is ``T_base_footprint_base_scan``: the lidar's pose in the base frame.
    """

    wheel_radius_m: float = TB3_WHEEL_RADIUS_M
    track_width_m: float = TB3_TRACK_WIDTH_M
    ticks_per_rev: int = TB3_TICKS_PER_REV
    collision_radius_m: float = TB3_COLLISION_RADIUS_M
    lidar_mount: Pose2 = field(default_factory=lambda: Pose2(TB3_LIDAR_X_M, 0.0, 0.0))

    def __post_init__(self) -> None:
        self.drive()  # validates radius, track and ticks
        require_positive("robot", collision_radius_m=self.collision_radius_m)

    def drive(self) -> DiffDrive:
        return DiffDrive(self.wheel_radius_m, self.track_width_m, self.ticks_per_rev)

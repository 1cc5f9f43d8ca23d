"""Command sources: what twist the robot is asked to follow at each control period.

A source is asked once per control period with the time and the robot's true pose (the
simulator's controller sees ground truth, like a perfectly localised robot, so that the
driven path follows the scenario whatever the odometry drift).  Every twist has ``vy = 0``.
"""

from __future__ import annotations

import bisect
import itertools
import math
from typing import TYPE_CHECKING, Protocol

from twinslam.frontend.errors import ConfigError
from twinslam.frontend.se2 import Twist2D, wrap_angle
from twinslam.sim.command_config import (
    CommandConfig,
    ConstantTwist,
    TwistSequence,
    WaypointFollower,
)

if TYPE_CHECKING:
    from twinslam.sim.world import WorldGeometry

STOP = Twist2D(0.0, 0.0, 0.0)


class CommandSource(Protocol):
    def twist(self, t_s: float, x: float, y: float, theta: float) -> Twist2D:
        """The body twist commanded at time ``t_s`` [s] for a robot at ``(x, y, theta)``."""
        ...


class ConstantSource:
    def __init__(self, cfg: ConstantTwist) -> None:
        self._twist = Twist2D(cfg.omega_rad_s, cfg.vx_m_s, 0.0)

    def twist(self, t_s: float, x: float, y: float, theta: float) -> Twist2D:
        return self._twist


class SequenceSource:
    """Piecewise-constant twists over consecutive intervals (optionally repeated)."""

    def __init__(self, cfg: TwistSequence) -> None:
        self._ends = list(itertools.accumulate(cfg.durations_s))
        self._twists = [
            Twist2D(w, v, 0.0) for v, w in zip(cfg.vx_m_s, cfg.omega_rad_s, strict=True)
        ]
        self._repeat = cfg.repeat

    def twist(self, t_s: float, x: float, y: float, theta: float) -> Twist2D:
        total = self._ends[-1]
        if self._repeat:
            t_s = math.fmod(t_s, total)
        elif t_s >= total:
            return STOP
        return self._twists[bisect.bisect_right(self._ends, t_s)]


class WaypointSource:
    """Turn-then-go pure pursuit through the waypoints (see :class:`WaypointFollower`)."""

    def __init__(self, cfg: WaypointFollower) -> None:
        self._cfg = cfg
        self._targets = [tuple(map(float, p)) for p in cfg.points()] * cfg.laps
        self._index = 0
        self._turning = True

    @property
    def finished(self) -> bool:
        return self._index >= len(self._targets)

    def twist(self, t_s: float, x: float, y: float, theta: float) -> Twist2D:
        cfg = self._cfg
        while not self.finished:
            tx, ty = self._targets[self._index]
            d = math.hypot(tx - x, ty - y)
            if d >= cfg.tolerance_m:
                break
            self._index += 1
        if self.finished:
            return STOP
        e = wrap_angle(math.atan2(ty - y, tx - x) - theta)
        wmax = cfg.max_omega_rad_s
        if abs(e) > cfg.turn_in_place_rad:
            self._turning = True
        elif abs(e) < cfg.align_rad:
            self._turning = False
        if self._turning:
            return Twist2D(max(-wmax, min(wmax, cfg.turn_gain * e)), 0.0, 0.0)
        v = cfg.speed_m_s
        omega = v * 2.0 * math.sin(e) / d
        return Twist2D(max(-wmax, min(wmax, omega)), v, 0.0)


def make_source(cfg: CommandConfig, geometry: WorldGeometry | None = None) -> CommandSource:
    """A fresh (stateful) command source for one run; a wall follower senses ``geometry``."""
    if cfg.source == "wall_following":
        from twinslam.sim.wall_follower import WallFollower

        if geometry is None:
            raise ConfigError("command source 'wall_following' needs the world's geometry")
        return WallFollower(cfg.wall_following, geometry)
    if cfg.source == "constant":
        return ConstantSource(cfg.constant)
    if cfg.source == "sequence":
        return SequenceSource(cfg.sequence)
    return WaypointSource(cfg.waypoints)

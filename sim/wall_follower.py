"""A corridor navigator: follow the wall on the left, turn left at every opening.

The states of a left-wall-following state machine for a corridor loop (a navigator of the kind
of Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005, sec. 1.2, reactive control), each
control period sensing the walls as the robot's range sensor would (rays cast in the true
world, like every command source here the controller sees ground truth):

- ``STRAIGHT``: fit a line (total least squares) to the ray hits on the left within
  ``opening_range_m`` (none when they do not lie on one line: drive straight on); with
  ``alpha`` its direction in the body frame and ``d`` the distance to it, steer
  ``omega = heading_gain (alpha + clip(distance_gain (d - wall_distance_m)))``: parallel
  to the wall at the wanted distance.  Speed ``speed_m_s``, ``slow_speed_m_s`` when something
  ahead is nearer than ``slow_distance_m``; nearer than ``stop_distance_m``, turn away in place.
- ``REORIENT``: off parallel by more than ``reorient_rad``: turn in place until within
  ``align_rad``.
- An open stretch on the left (the beam square to the left reaching past ``opening_range_m``) at
  least ``max(opening_min_width_m, wall_distance_m)`` long is an opening: ``TURN`` left by 90
  degrees in place (the heading change counted from the true heading), then ``FIND_WALL``: drive
  straight until the left wall is seen again, then ``STRAIGHT``.
- At the opening after ``4 laps`` turns (the first leg driven once more to its end) the robot
  stops (``DONE``): every wall and corner of a rectangular loop seen at least ``laps`` times,
  those of the first leg once more at the end.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from twinslam.frontend.se2 import Twist2D, wrap_angle
from twinslam.sim.command_config import WallFollowing
from twinslam.sim.world import WorldGeometry

#: Body-frame angles of the rays that see the left wall [rad].
_LEFT_FAN = np.radians(np.arange(50.0, 131.0, 5.0))
#: A left wall fit with a larger residual RMS is not one wall [m].
_MAX_RMS_M = 0.03
#: Body-frame angles of the rays that look ahead [rad].
_AHEAD_FAN = np.radians(np.arange(-20.0, 21.0, 5.0))


class State(enum.Enum):
    STRAIGHT = "straight"
    REORIENT = "reorient"
    TURN = "turn"
    FIND_WALL = "find_wall"
    DONE = "done"


class WallFollower:
    """The command source (:class:`twinslam.sim.commands.CommandSource`), module docstring."""

    def __init__(self, cfg: WallFollowing, geometry: WorldGeometry) -> None:
        self._cfg = cfg
        self._geometry = geometry
        self.state = State.STRAIGHT
        self.turns = 0
        self._open_from: tuple[float, float] | None = None
        self._turn_target = 0.0

    def _cast(self, x: float, y: float, theta: float, fan: np.ndarray) -> np.ndarray:
        out: np.ndarray = self._geometry.cast_rays(np.array([[x, y]]), theta + fan)
        return out

    def _left_wall(self, x: float, y: float, theta: float) -> tuple[float, float] | None:
        """``(alpha, d)`` of the left wall in the body frame, ``None`` when none is seen."""
        r = self._cast(x, y, theta, _LEFT_FAN)
        ok = r < self._cfg.opening_range_m
        if int(ok.sum()) < 4:
            return None
        pts = np.column_stack([r[ok] * np.cos(_LEFT_FAN[ok]), r[ok] * np.sin(_LEFT_FAN[ok])])
        centre = pts.mean(axis=0)
        vals, vecs = np.linalg.eigh((pts - centre).T @ (pts - centre))
        if math.sqrt(max(float(vals[0]), 0.0) / len(pts)) > _MAX_RMS_M:
            return None  # not one straight wall (a corner ahead, an opening's far side)
        direction = vecs[:, 1] if vecs[0, 1] >= 0 else -vecs[:, 1]
        if direction[0] < 0:
            direction = -direction
        normal = np.array([-direction[1], direction[0]])
        return math.atan2(direction[1], direction[0]), abs(float(normal @ centre))

    def twist(self, t_s: float, x: float, y: float, theta: float) -> Twist2D:
        cfg = self._cfg
        if self.state is State.DONE:
            return Twist2D(0.0, 0.0, 0.0)
        if self.state is State.TURN:
            err = wrap_angle(self._turn_target - theta)
            if abs(err) < 0.5 * cfg.align_rad:
                self.state = State.FIND_WALL
            else:
                w = math.copysign(min(cfg.turn_omega_rad_s, max(0.05, 2.0 * abs(err))), err)
                return Twist2D(w, 0.0, 0.0)
        ahead = float(np.min(self._cast(x, y, theta, _AHEAD_FAN)))
        if ahead < cfg.stop_distance_m:
            return Twist2D(-cfg.turn_omega_rad_s, 0.0, 0.0)  # away from the left wall
        speed = cfg.slow_speed_m_s if ahead < cfg.slow_distance_m else cfg.speed_m_s
        side = float(self._cast(x, y, theta, np.array([0.5 * math.pi]))[0])
        wall = self._left_wall(x, y, theta) if side < cfg.opening_range_m else None
        if self.state is State.FIND_WALL:
            if side < cfg.opening_range_m and wall is not None:
                self.state = State.STRAIGHT
                self._open_from = None
            else:
                return Twist2D(0.0, speed, 0.0)
        if side >= cfg.opening_range_m:  # open on the left: straight on, measuring the gap
            if self._open_from is None:
                self._open_from = (x, y)
            gone = math.hypot(x - self._open_from[0], y - self._open_from[1])
            if gone >= max(cfg.opening_min_width_m, cfg.wall_distance_m):
                return self._turn(x, y, theta)
            return Twist2D(0.0, speed, 0.0)
        self._open_from = None
        if wall is None:
            return Twist2D(0.0, speed, 0.0)
        alpha, d = wall
        if self.state is State.REORIENT or abs(alpha) > cfg.reorient_rad:
            self.state = State.REORIENT
            if abs(alpha) < cfg.align_rad:
                self.state = State.STRAIGHT
            else:
                w = max(-cfg.max_omega_rad_s, min(cfg.max_omega_rad_s, cfg.heading_gain * alpha))
                return Twist2D(w, 0.0, 0.0)
        steer = max(-0.3, min(0.3, cfg.distance_gain * (d - cfg.wall_distance_m)))
        w = max(-cfg.max_omega_rad_s, min(cfg.max_omega_rad_s, cfg.heading_gain * (alpha + steer)))
        return Twist2D(w, speed, 0.0)

    def _turn(self, x: float, y: float, theta: float) -> Twist2D:
        if self.turns >= 4 * self._cfg.laps:
            self.state = State.DONE
            return Twist2D(0.0, 0.0, 0.0)
        self.turns += 1
        self._turn_target = wrap_angle(theta + 0.5 * math.pi)
        self._open_from = None
        self.state = State.TURN
        return Twist2D(0.0, 0.0, 0.0)

"""Unmodelled events of a simulated run: what happens to the robot that no estimator's model
says can happen, and the record of when it happened.

Three kinds, set in a scenario's ``events`` section (parallel arrays, as every list of a ROS 2
parameter file):

- **slip patches** (``events.slip_patches``): axis-aligned rectangles of slippery floor.  While
  the robot's centre is inside patch ``i``, the floor sees only ``1 - left_loss[i]`` of the left
  wheel's turning and ``1 - right_loss[i]`` of the right one's, while the encoders count all of
  it: a bias far beyond the zero-mean slip of :class:`~twinslam.frontend.noise.WheelNoise`.
  Unequal losses turn the robot without its odometry knowing.
- **displacements** (``events.displacements``): at ``time_s[i]`` the robot is moved by
  ``(dx_m[i], dy_m[i])`` in the world frame and turned by ``dtheta_rad[i]``, wheels still:
  ``kind[i]`` names it, ``"bump"`` (a shove, a few centimetres) or ``"kidnap"`` (carried away).
  A destination inside an obstacle is pushed out as in a collision.
- **collisions**: the intervals on which the robot was pushed out of a cylinder or a wall
  (recorded whether or not an ``events`` section exists: the wheels keep turning and the
  encoders keep counting while the robot stands against an obstacle).

:class:`EventLog` collects :class:`SimEvent` records (kind, start and end stamp, the
displacement where there is one) during the physics loop; they go into the recording's metadata
under ``events`` (:func:`events_to_metadata`) so that a report can mark them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from twinslam.frontend.checks import require_finite, require_fraction
from twinslam.frontend.errors import ConfigError

DISPLACEMENT_KINDS = ("bump", "kidnap")


@dataclass(frozen=True, slots=True)
class SlipPatches:
    """Rectangles ``[x_min_m[i], x_max_m[i]] x [y_min_m[i], y_max_m[i]]`` where the floor sees
    ``1 - left_loss[i]`` / ``1 - right_loss[i]`` of each wheel's turning (module docstring)."""

    x_min_m: tuple[float, ...] = ()
    x_max_m: tuple[float, ...] = ()
    y_min_m: tuple[float, ...] = ()
    y_max_m: tuple[float, ...] = ()
    left_loss: tuple[float, ...] = ()
    right_loss: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.x_min_m)
        for name in ("x_max_m", "y_min_m", "y_max_m", "left_loss", "right_loss"):
            if len(getattr(self, name)) != n:
                raise ConfigError(
                    f"slip_patches.{name} has {len(getattr(self, name))} entries but x_min_m "
                    f"has {n}"
                )
        for i in range(n):
            corners: dict[str, Any] = {
                f"x_min_m[{i}]": self.x_min_m[i], f"x_max_m[{i}]": self.x_max_m[i],
                f"y_min_m[{i}]": self.y_min_m[i], f"y_max_m[{i}]": self.y_max_m[i],
            }
            require_finite("slip_patches", **corners)
            losses: dict[str, Any] = {
                f"left_loss[{i}]": self.left_loss[i], f"right_loss[{i}]": self.right_loss[i]
            }
            require_fraction("slip_patches", open_low=False, **losses)
            if not (self.x_min_m[i] < self.x_max_m[i] and self.y_min_m[i] < self.y_max_m[i]):
                raise ConfigError(f"slip_patches: patch {i} is empty (min must be below max)")

    def __len__(self) -> int:
        return len(self.x_min_m)

    def patch_at(self, x: float, y: float) -> int | None:
        """The first patch holding ``(x, y)``, or ``None``."""
        for i in range(len(self)):
            if self.x_min_m[i] <= x <= self.x_max_m[i] and self.y_min_m[i] <= y <= self.y_max_m[i]:
                return i
        return None


@dataclass(frozen=True, slots=True)
class Displacements:
    """At ``time_s[i]`` the robot is moved by ``(dx_m[i], dy_m[i])`` (world frame) and turned by
    ``dtheta_rad[i]``; ``kind[i]`` is ``"bump"`` or ``"kidnap"`` (module docstring)."""

    time_s: tuple[float, ...] = ()
    dx_m: tuple[float, ...] = ()
    dy_m: tuple[float, ...] = ()
    dtheta_rad: tuple[float, ...] = ()
    kind: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.time_s)
        for name in ("dx_m", "dy_m", "dtheta_rad", "kind"):
            if len(getattr(self, name)) != n:
                raise ConfigError(
                    f"displacements.{name} has {len(getattr(self, name))} entries but time_s "
                    f"has {n}"
                )
        for i in range(n):
            values: dict[str, Any] = {
                f"time_s[{i}]": self.time_s[i], f"dx_m[{i}]": self.dx_m[i],
                f"dy_m[{i}]": self.dy_m[i], f"dtheta_rad[{i}]": self.dtheta_rad[i],
            }
            require_finite("displacements", **values)
            if self.time_s[i] < 0:
                raise ConfigError(f"displacements.time_s[{i}] must be >= 0, got {self.time_s[i]}")
            if self.kind[i] not in DISPLACEMENT_KINDS:
                raise ConfigError(
                    f"displacements.kind[{i}] must be one of {', '.join(DISPLACEMENT_KINDS)}, "
                    f"got {self.kind[i]!r}"
                )

    def __len__(self) -> int:
        return len(self.time_s)


@dataclass(frozen=True, slots=True)
class EventsConfig:
    """The unmodelled events of a scenario (none by default)."""

    slip_patches: SlipPatches = field(default_factory=SlipPatches)
    displacements: Displacements = field(default_factory=Displacements)


@dataclass(frozen=True, slots=True)
class SimEvent:
    """One unmodelled event: ``kind`` (``slip``, ``bump``, ``kidnap``, ``collision``) from
    ``start_ns`` to ``end_ns`` (equal for an instant), and the displacement of the robot it
    caused where it is known at once (``bump``, ``kidnap``: world frame, metres and radians)."""

    kind: str
    start_ns: int
    end_ns: int
    dx_m: float = 0.0
    dy_m: float = 0.0
    dtheta_rad: float = 0.0


class EventLog:
    """Collects events during the physics loop: instants as they happen, intervals (slip,
    collision) from the first to the last physics step inside them."""

    def __init__(self, config: EventsConfig, step_ns: int) -> None:
        self.config = config
        self._step_ns = step_ns
        self._due = sorted(
            (round(t * 1e9 / step_ns), i) for i, t in enumerate(config.displacements.time_s)
        )
        self._open: dict[str, int] = {}  # kind -> first step of the interval in progress
        self.events: list[SimEvent] = []

    def floor_factors(self, x: float, y: float) -> tuple[float, float]:
        """What fraction of each wheel's turning the floor sees at ``(x, y)``."""
        patches = self.config.slip_patches
        i = patches.patch_at(x, y)
        if i is None:
            return 1.0, 1.0
        return 1.0 - patches.left_loss[i], 1.0 - patches.right_loss[i]

    def displacements_at(self, step: int) -> list[tuple[float, float, float, str]]:
        """The displacements due at physics step ``step`` (``dx, dy, dtheta, kind``)."""
        d = self.config.displacements
        out = []
        while self._due and self._due[0][0] <= step:
            _, i = self._due.pop(0)
            out.append((d.dx_m[i], d.dy_m[i], d.dtheta_rad[i], d.kind[i]))
        return out

    def instant(self, step: int, kind: str, dx: float, dy: float, dtheta: float) -> None:
        t = step * self._step_ns
        self.events.append(SimEvent(kind, t, t, dx, dy, dtheta))

    def state(self, step: int, kind: str, active: bool) -> None:
        """Mark whether an interval event of ``kind`` holds at ``step``."""
        if active and kind not in self._open:
            self._open[kind] = step
        elif not active and kind in self._open:
            first = self._open.pop(kind)
            self.events.append(SimEvent(kind, first * self._step_ns, step * self._step_ns))

    def close(self, step: int) -> tuple[SimEvent, ...]:
        """End every open interval at ``step``; the events in time order."""
        for kind in list(self._open):
            self.state(step, kind, False)
        return tuple(sorted(self.events, key=lambda e: (e.start_ns, e.kind)))


def events_to_metadata(events: tuple[SimEvent, ...]) -> list[dict[str, Any]]:
    """Events as plain mappings for a recording's metadata (``kind``, ``start_ns``,
    ``end_ns``, and ``dx_m``, ``dy_m``, ``dtheta_rad`` for a displacement)."""
    out: list[dict[str, Any]] = []
    for e in events:
        item: dict[str, Any] = {"kind": e.kind, "start_ns": e.start_ns, "end_ns": e.end_ns}
        if e.kind in DISPLACEMENT_KINDS:
            item.update(dx_m=e.dx_m, dy_m=e.dy_m, dtheta_rad=e.dtheta_rad)
        out.append(item)
    return out

"""A simulated world as a data source (the simulator's adapter)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from twinslam.frontend.types import Recording
from twinslam.sim.run import simulate
from twinslam.sim.scenario import SimNoise


@dataclass(frozen=True, slots=True)
class WorldSource:
    """A shipped world (by name) or a scenario YAML file, simulated with ``seed``.

    ``noise`` replaces the scenario's simulated noise and ``duration_s`` shortens the run.
    """

    world: str
    seed: int
    duration_s: float | None = None
    noise: SimNoise | None = None

    #: the simulated arena is axis-aligned, so its wall directions are known in the map frame
    compass_reference_rad: ClassVar[float | None] = 0.0

    @staticmethod
    def recommended() -> dict[str, Any]:
        """No overlay: the run configuration's defaults are made for the simulator."""
        return {}

    def load(self) -> Recording:
        return simulate(self.world, self.seed, noise=self.noise, duration_s=self.duration_s)

    @property
    def run_name(self) -> str:
        return f"{Path(self.world).stem}-seed{self.seed}"

    @property
    def description(self) -> str:
        return f"simulated world {self.world} (seed {self.seed})"

"""The data sources the runner knows, each an adapter (:class:`SourceAdapter`).

One table maps a :class:`SourceConfig`'s kind to its adapter; the runner and the configuration
ask the table, never the kind: :func:`recommended` gives the overlay a source recommends (laid
beneath a run's own options when the configuration is built) and :func:`adapter` the adapter that
loads the recording.  A new source is one adapter and one row here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

#: the bag reader's options set from the command line (``twinslam run --bag``'s bag flags) and
#: under ``source:``, beside ``scan_topic``, ``odom_topic`` and ``robot_yaml``
BAG_FLAG_FIELDS = (
    "joint_topic",
    "landmark_topic",
    "truth_topic",
    "truth_frames",
    "twist_topic",
    "wheel_topics",
    "wheel_units",
    "wheel_signs",
    "motion",
    "lidar_mount",
    "allow_partial",
    "allow_stationary",
)

if TYPE_CHECKING:
    from twinslam.compare.config import RunConfig, SourceConfig
    from twinslam.frontend.sources.base import SourceAdapter


def _world(config: RunConfig) -> SourceAdapter:
    from twinslam.sim.source import WorldSource

    src = config.source
    assert src.world is not None
    return WorldSource(src.world, config.seed, src.duration_s, config.noise.sim)


def _bag(config: RunConfig) -> SourceAdapter:
    from twinslam.frontend.sources.bag_source import bag_source

    assert config.source.bag is not None
    return bag_source(config.source, config.scan_matching, config.sensor)


def _mrclam(config: RunConfig) -> SourceAdapter:
    from twinslam.frontend.sources.mrclam import MrclamSource

    src = config.source
    assert src.mrclam is not None
    assert src.robot is not None
    return MrclamSource(src.mrclam, src.robot, src.duration_s)


def _world_overlay(source: SourceConfig) -> dict[str, Any]:
    from twinslam.sim.source import WorldSource

    return WorldSource.recommended()


def _bag_overlay(source: SourceConfig) -> dict[str, Any]:
    from twinslam.frontend.sources.bag_source import BagSource

    return BagSource.recommended(source)


def _mrclam_overlay(source: SourceConfig) -> dict[str, Any]:
    from twinslam.frontend.sources.mrclam import MrclamSource

    return MrclamSource.recommended()


@dataclass(frozen=True, slots=True)
class _Entry:
    build: Callable[[RunConfig], SourceAdapter]
    overlay: Callable[[SourceConfig], dict[str, Any]]


#: every source kind of :class:`SourceConfig` and its adapter (imported on first use)
SOURCES: Mapping[str, _Entry] = {
    "world": _Entry(_world, _world_overlay),
    "bag": _Entry(_bag, _bag_overlay),
    "mrclam": _Entry(_mrclam, _mrclam_overlay),
}


def recommended(source: SourceConfig) -> dict[str, Any]:
    """The configuration overlay ``source``'s adapter recommends (a mapping, maybe empty)."""
    return SOURCES[source.kind].overlay(source)


def adapter(config: RunConfig) -> SourceAdapter:
    """The adapter that loads ``config.source``."""
    return SOURCES[config.source.kind].build(config)

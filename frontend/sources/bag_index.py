"""Opening a bag and deciding which of its topics serves which role of the contract.

:func:`plan_roles` matches a bag's topics and types against :class:`BagOptions` (see
:mod:`twinslam.frontend.sources.bag_topics`): a topic of the wrong type for its role is refused,
an explicitly asked-for topic that is absent is an error, an absent default topic is only a
note.  :func:`bag_info` lists what a bag holds and what the reader would use it for (the
``twinslam bag-info`` command).  Every problem a user can cause (a missing, truncated or damaged
file) is one :class:`SourceError` naming the file and the problem (:func:`guard`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from twinslam.frontend.errors import SourceError, TwinslamError
from twinslam.frontend.sources.bag_sidecar import find_sidecar
from twinslam.frontend.sources.bag_topics import EXPECTED_TYPES, ROLE_TEXT, BagOptions
from twinslam.frontend.types import NS_PER_S

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Plan:
    """Which topic each role uses, and what did not fit."""

    roles: dict[str, str]  # role -> topic used
    wrong_types: dict[str, tuple[str, str]]  # role -> (topic, type found)
    missing_explicit: dict[str, str]  # role -> topic asked for explicitly but absent
    notes: list[str]


def plan_roles(topics: Mapping[str, str | None], options: BagOptions) -> Plan:
    """The roles of a bag with topics ``topics`` (name -> type, ``None`` for several)."""
    defaults = BagOptions().topics()
    roles: dict[str, str] = {}
    wrong: dict[str, tuple[str, str]] = {}
    missing: dict[str, str] = {}
    notes: list[str] = []
    for role, topic in options.topics().items():
        if topic is None:
            continue
        if topic not in topics:
            if topic != defaults[role]:
                missing[role] = topic
            continue
        msgtype = topics[topic] or "(several types)"
        if msgtype not in EXPECTED_TYPES[role]:
            wrong[role] = (topic, msgtype)
            continue
        roles[role] = topic
    if "wheels" in roles and "odometry" in wrong:
        topic, msgtype = wrong.pop("odometry")
        notes.append(f"{topic} ({msgtype}) is not used: motion comes from {roles['wheels']}")
    if "wheels" in roles and "odometry" in roles:
        notes.append(
            f"motion from {roles['wheels']} (wheel angles); {roles['odometry']} is not used"
        )
        del roles["odometry"]
    if "scan" not in roles and "scan" not in wrong:
        notes.append(
            f"no scan topic: the bag has no {options.scan_topic} (sensor_msgs/LaserScan), "
            "so there is no lidar data and the recording has no scans"
        )
    if "wheels" not in roles and "odometry" not in roles:
        notes.append(
            f"no motion source: neither {options.joint_topic} (sensor_msgs/JointState) nor "
            f"{options.odom_topic} (nav_msgs/Odometry) is in the bag"
        )
    elif "wheels" not in roles:
        notes.append(f"odometry only: motion from the twists on {roles['odometry']}")
    return Plan(roles, wrong, missing, notes)


@dataclass(frozen=True, slots=True)
class TopicSummary:
    """One topic of a bag: name, type, message count, and what the reader uses it for."""

    name: str
    msgtype: str | None
    count: int
    role: str | None


@dataclass(frozen=True, slots=True)
class BagInfo:
    """What :func:`bag_info` found: storage, time span, topics, roles and notes."""

    path: Path
    storage: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: tuple[TopicSummary, ...]
    roles: Mapping[str, str]
    sidecar: Path | None
    notes: tuple[str, ...]

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / NS_PER_S

    def __str__(self) -> str:
        lines = [
            f"{self.path}: {self.storage}, {self.message_count} messages, "
            f"{self.duration_s:.3f} s (record time)"
        ]
        width_name = max([len("topic"), *(len(t.name) for t in self.topics)])
        width_type = max([len("type"), *(len(t.msgtype or "?") for t in self.topics)])
        lines.append(f"  {'topic':<{width_name}}  {'type':<{width_type}}  {'count':>7}  used as")
        for t in self.topics:
            used = ROLE_TEXT[t.role] if t.role else "-"
            lines.append(
                f"  {t.name:<{width_name}}  {t.msgtype or '?':<{width_type}}  {t.count:>7}  {used}"
            )
        lines.append(f"  sidecar: {self.sidecar if self.sidecar else 'none'}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def storage_name(path: Path) -> str:
    if path.is_dir():
        if any(path.glob("*.mcap")):
            return "rosbag2 folder (mcap)"
        if any(path.glob("*.db3")):
            return "rosbag2 folder (sqlite3)"
        return "rosbag2 folder"
    return {".mcap": "mcap", ".db3": "sqlite3", ".bag": "ROS 1 bag"}.get(path.suffix, "unknown")


def _check_path(path: Path) -> None:
    if not path.exists():
        raise SourceError(f"{path}: no such bag file or folder")
    if path.is_file() and path.suffix not in (".mcap", ".db3", ".bag"):
        raise SourceError(
            f"{path}: not a bag (expected a rosbag2 folder, a .mcap or .db3 file, or a ROS 1 .bag)"
        )


@contextmanager
def guard(path: Path, doing: str) -> Iterator[None]:
    """Turn whatever rosbags (or sqlite, or the OS) raises into one :class:`SourceError`."""
    try:
        yield
    except TwinslamError:
        raise
    except Exception as exc:  # the boundary to a third-party reader
        logger.debug("reading %s failed", path, exc_info=True)
        detail = " ".join(str(a) for a in exc.args) or type(exc).__name__
        raise SourceError(
            f"{path}: cannot {doing}: {detail} (is the file truncated or damaged?)"
        ) from exc


@contextmanager
def open_bag(path: Path) -> Iterator[AnyReader]:
    """An open ``AnyReader`` on ``path`` (Humble types for bags that carry none)."""
    _check_path(path)
    humble = get_typestore(Stores.ROS2_HUMBLE)
    with guard(path, "open the bag"):
        reader = AnyReader([path], default_typestore=humble)
        reader.open()
    try:
        yield reader
    finally:
        with guard(path, "close the bag"):
            reader.close()


def topic_types(reader: AnyReader) -> dict[str, str | None]:
    """Topic -> message type (``None`` when a topic has several types)."""
    return {name: info.msgtype for name, info in reader.topics.items()}


def bag_info(path: Path | str, options: BagOptions | None = None) -> BagInfo:
    """List a bag's topics, types and counts and which topic the reader would use for what."""
    options = options or BagOptions()
    p = Path(path)
    with open_bag(p) as reader, guard(p, "read the bag's index"):
        topics = reader.topics
        plan = plan_roles(topic_types(reader), options)
        start, end, count = reader.start_time, reader.end_time, reader.message_count
    by_topic = {topic: role for role, topic in plan.roles.items()}
    notes = list(plan.notes)
    for role, (topic, msgtype) in plan.wrong_types.items():
        notes.append(
            f"{topic} has type {msgtype}, not {' or '.join(EXPECTED_TYPES[role])}: "
            "read_bag refuses it"
        )
    for role, topic in plan.missing_explicit.items():
        notes.append(f"{topic} (asked for as {ROLE_TEXT[role]}) is not in the bag")
    side = find_sidecar(p)
    summaries = tuple(
        TopicSummary(name, info.msgtype, info.msgcount, by_topic.get(name))
        for name, info in sorted(topics.items())
    )
    return BagInfo(
        path=p,
        storage=storage_name(p),
        start_ns=int(start) if count else 0,
        end_ns=int(end) if count else 0,
        message_count=int(count),
        topics=summaries,
        roles=dict(plan.roles),
        sidecar=side,
        notes=tuple(notes),
    )


__all__ = [
    "BagInfo",
    "Plan",
    "TopicSummary",
    "bag_info",
    "guard",
    "open_bag",
    "plan_roles",
    "storage_name",
    "topic_types",
]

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
import shlex
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from twinslam.frontend.errors import SourceError, TwinslamError
from twinslam.frontend.sources.bag_roles import FLAGS, Plan, plan_roles
from twinslam.frontend.sources.bag_sidecar import find_sidecar
from twinslam.frontend.sources.bag_topics import EXPECTED_TYPES, ROLE_TEXT, BagOptions
from twinslam.frontend.types import NS_PER_S

logger = logging.getLogger(__name__)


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
    command: str = ""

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
        if self.command:
            lines.append(f"  command: {self.command}")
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
        types = topic_types(reader)
        plan = plan_roles(types, options)
        start, end, count = reader.start_time, reader.end_time, reader.message_count
        shortfall = _shortfall(reader)
        signs = _wheel_signs(reader, plan)
    by_topic = {topic: role for role, topic in plan.roles.items()}
    for role, topic in plan.motion_topics.items():
        if role == "wheel_pair":
            for t in topic.split(","):
                by_topic.setdefault(t, role)
    notes = list(plan.notes)
    for topic, (got, expected) in sorted(shortfall.items()):
        notes.append(
            f"{topic}: {got} of the index's {expected} messages can be read: the bag is "
            "truncated or damaged (run refuses it; --allow-partial uses what can be read)"
        )
    for role in plan.ambiguous:
        what = ROLE_TEXT.get(role, role)
        notes.append(f"several candidates for {what}: {plan.choose_text(role)}")
    pair = plan.wheel_pair
    if pair is not None:
        sign_text = ",".join(str(v) for v in signs or (1, 1))
        notes.append(
            f"wheel speeds on {pair[0]} (left) and {pair[1]} (right), signs {sign_text}: with a "
            f"robot YAML (wheel_radius, track_width) use --wheel-topics {pair[0]},{pair[1]} "
            f"--wheel-units rad/s|rev/s|m/s --wheel-signs {sign_text} --motion wheels; "
            f"twinslam calibrate --bag {shlex.quote(str(p))} --wheel-units UNIT --out robot.yaml "
            "fits one to the scan matching"
        )
    if plan.truth_candidates and "truth" not in plan.roles:
        notes.append(
            "pose topics that may be ground truth: "
            + ", ".join(f"--truth-topic {t}" for t in plan.truth_candidates)
        )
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
        command=proposed_command(p, plan, types, signs, options),
    )


def bag_roles(path: Path, options: BagOptions) -> dict[str, str]:
    """Role -> topic of the bag at ``path`` as :func:`plan_roles` decides from its index."""
    with open_bag(path) as reader, guard(path, "read the bag's index"):
        return dict(plan_roles(topic_types(reader), options).roles)


def _shortfall(reader: AnyReader) -> dict[str, tuple[int, int]]:
    """Topic -> (messages that can be read, messages the index or summary holds), where short."""
    read: dict[int, int] = {}
    try:
        for conn, _, _ in reader.messages():
            read[conn.id] = read.get(conn.id, 0) + 1
    except Exception:  # a damaged chunk ends the pass: what was read counts
        logger.debug("reading stopped early", exc_info=True)
    short: dict[str, tuple[int, int]] = {}
    for conn in reader.connections:
        got, expected = read.get(conn.id, 0), int(conn.msgcount)
        if got < expected:
            had = short.get(conn.topic, (0, 0))
            short[conn.topic] = (had[0] + got, had[1] + expected)
    return short


def _wheel_signs(reader: AnyReader, plan: Plan) -> tuple[int, int] | None:
    """Signs that make a wheel pair's speeds agree (a robot drives forward most of the time):
    ``(1, -1)`` where the two speeds' mean product is negative."""
    pair = plan.wheel_pair
    if pair is None:
        return None
    values: dict[str, list[float]] = {pair[0]: [], pair[1]: []}
    conns = [c for c in reader.connections if c.topic in values]
    for conn, _, raw in reader.messages(connections=conns):
        msg: Any = reader.deserialize(raw, conn.msgtype)
        values[conn.topic].append(float(msg.data))
    n = min(len(values[pair[0]]), len(values[pair[1]]))
    if n == 0:
        return None
    product = sum(a * b for a, b in zip(values[pair[0]][:n], values[pair[1]][:n], strict=True))
    return (1, -1) if product < 0 else (1, 1)


def proposed_command(
    path: Path,
    plan: Plan,
    types: Mapping[str, str | None],
    signs: tuple[int, int] | None,
    options: BagOptions,
) -> str:
    """A ``twinslam run`` line that reads the bag as the plan does, every found topic named."""
    words = ["twinslam", "run", "--bag", shlex.quote(str(path))]
    has_scan = "scan" in plan.roles
    if has_scan and "landmarks" not in plan.roles:
        words += ["--sensor", "lidar"]
    for role in ("scan", "landmarks", "truth"):
        if role in plan.discovered and role in plan.roles:
            words += [FLAGS[role], shlex.quote(plan.roles[role])]
    motion = plan.motion
    if motion == "wheel_pair" and options.robot_yaml is None and has_scan:
        motion = "scan"  # wheel speeds need a robot description: scan matching until then
    if motion is not None:
        if motion in plan.discovered and motion != "scan":
            words += [FLAGS[motion], shlex.quote(plan.motion_topics[motion])]
        if motion == "wheel_pair" and signs is not None and signs != (1, 1):
            words += ["--wheel-signs", ",".join(str(s) for s in signs)]
        name = {"wheels": "wheels", "wheel_pair": "wheels", "odometry": "odom"}.get(motion, motion)
        words += ["--motion", name]
    if has_scan and "tf_static" not in plan.roles and options.lidar_mount is None:
        words.append("--lidar-mount=-0.032,0,0")
    return " ".join(words)


__all__ = [
    "BagInfo",
    "Plan",
    "TopicSummary",
    "bag_info",
    "bag_roles",
    "guard",
    "open_bag",
    "storage_name",
    "topic_types",
]

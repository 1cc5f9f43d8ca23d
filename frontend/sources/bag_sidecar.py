"""The sidecar ``<bag>.twinslam.yaml``: what a Recording holds beyond its samples.

:func:`~twinslam.frontend.sources.bag_writer.write_recording_bag` writes, beside every bag, a
YAML document with the robot description, the initial pose, the true landmarks, the topics used
per role, the message count per topic and the recording's metadata (world, seed, noise, ...);
:func:`~twinslam.frontend.sources.bag_reader.read_bag` reads it back so that a written bag
rebuilds the same Recording.  A sidecar rather than the bag's own ``custom_data``: rosbags keeps
``custom_data`` only in a bag folder's ``metadata.yaml`` and does not read it back from a single
``.mcap`` or ``.db3`` file, while a sidecar works for every layout and for ROS 1 bags.  The
message counts let the reader notice a sidecar that belongs to another bag.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from twinslam.frontend.config import build, load_yaml, to_dict
from twinslam.frontend.errors import ConfigError, SourceError
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import Recording

SIDECAR_SUFFIX = ".twinslam.yaml"
SIDECAR_FORMAT = "twinslam-recording"
SIDECAR_VERSION = 1


def sidecar_path(bag: Path | str) -> Path:
    """The sidecar YAML beside a bag: ``run.mcap`` -> ``run.mcap.twinslam.yaml``."""
    p = Path(bag)
    return p.with_name(p.name + SIDECAR_SUFFIX)


def find_sidecar(bag: Path) -> Path | None:
    """The sidecar of ``bag``: beside it, or, for the storage file inside a rosbag2 folder,
    beside that folder."""
    candidates = [sidecar_path(bag)]
    if bag.is_file() and (bag.parent / "metadata.yaml").is_file():
        candidates.append(sidecar_path(bag.parent))
    return next((c for c in candidates if c.is_file()), None)


def plain(obj: Any) -> Any:
    """A YAML-safe structure (dicts, lists, str, int, float, bool, None) for ``obj``.

    Dataclasses and poses go through :func:`twinslam.frontend.config.to_dict`; numpy arrays
    become (nested) lists, numpy scalars Python numbers, paths strings, tuples lists.
    """
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, enum.Enum):
        return plain(obj.value)
    if isinstance(obj, Pose2) or (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        return plain(to_dict(obj))
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    return obj


def recording_sidecar(
    recording: Recording, *, topics: Mapping[str, str], message_counts: Mapping[str, int]
) -> dict[str, Any]:
    """The sidecar document for ``recording`` recorded under ``topics`` (role -> topic).

    ``message_counts`` (topic -> count) lets the reader notice a sidecar that belongs to another
    bag.  Everything needed to rebuild the Recording beyond its samples is here.
    """
    true = recording.true_landmarks
    return {
        "format": SIDECAR_FORMAT,
        "version": SIDECAR_VERSION,
        "name": recording.name,
        "robot": plain(recording.robot),
        "initial_pose": plain(recording.initial_pose),
        "true_landmarks": None
        if true is None
        else {
            "ids": plain(true.ids),
            "positions": plain(true.positions),
            "radii_m": plain(true.radii_m),
        },
        "topics": dict(topics),
        "message_counts": {str(k): int(v) for k, v in message_counts.items()},
        "metadata": plain(dict(recording.metadata)),
    }


@dataclass(frozen=True, slots=True)
class Sidecar:
    """A parsed sidecar (see :func:`recording_sidecar`)."""

    path: Path
    name: str
    robot: RobotDescription
    initial_pose: Pose2
    true_landmarks: TrueLandmarks | None
    topics: Mapping[str, str]
    message_counts: Mapping[str, int]
    metadata: Mapping[str, Any]


def load_sidecar(path: Path) -> Sidecar:
    """Parse a sidecar file; any malformation is a :class:`SourceError` naming the file."""
    try:
        doc = load_yaml(path)
    except ConfigError as exc:
        raise SourceError(str(exc)) from exc
    if not isinstance(doc, dict) or doc.get("format") != SIDECAR_FORMAT:
        raise SourceError(f"{path}: not a twinslam sidecar (expected 'format: {SIDECAR_FORMAT}')")
    if doc.get("version") != SIDECAR_VERSION:
        raise SourceError(
            f"{path}: sidecar version {doc.get('version')!r} is not supported "
            f"(this reader knows version {SIDECAR_VERSION})"
        )
    try:
        robot = build(RobotDescription, doc.get("robot") or {}, f"{path}: robot")
        initial_pose = build(_PoseBox, {"pose": doc.get("initial_pose")}, f"{path}").pose
        true_doc = doc.get("true_landmarks")
        true: TrueLandmarks | None = None
        if true_doc is not None:
            ids = np.asarray(true_doc["ids"], dtype=np.int64).reshape(-1)
            pos = np.asarray(true_doc["positions"], dtype=np.float64).reshape(-1, 2)
            radii = np.asarray(true_doc["radii_m"], dtype=np.float64).reshape(-1)
            if not (len(ids) == len(pos) == len(radii)):
                raise SourceError(
                    f"{path}: true_landmarks: ids, positions and radii_m differ in length"
                )
            true = TrueLandmarks(ids, pos, radii)
        topics = {str(k): str(v) for k, v in (doc.get("topics") or {}).items()}
        counts = {str(k): int(v) for k, v in (doc.get("message_counts") or {}).items()}
        metadata = doc.get("metadata") or {}
        if not isinstance(metadata, dict):
            raise SourceError(f"{path}: metadata must be a mapping")
    except ConfigError as exc:
        raise SourceError(str(exc)) from exc
    except (KeyError, TypeError, ValueError) as exc:
        raise SourceError(f"{path}: malformed sidecar ({type(exc).__name__}: {exc})") from exc
    return Sidecar(
        path, str(doc.get("name") or ""), robot, initial_pose, true, topics, counts, metadata
    )


def dump_sidecar(doc: Mapping[str, Any]) -> str:
    """YAML text of a sidecar document (floats are written with full precision)."""
    return yaml.safe_dump(dict(doc), sort_keys=False)


@dataclass(frozen=True)
class _PoseBox:
    pose: Pose2 = field(default_factory=Pose2.identity)


__all__ = [
    "SIDECAR_SUFFIX",
    "Sidecar",
    "dump_sidecar",
    "find_sidecar",
    "load_sidecar",
    "plain",
    "recording_sidecar",
    "sidecar_path",
]

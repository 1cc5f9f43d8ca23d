"""Atomic writing of a ROS 2 bag with rosbags: a whole bag (and the files beside it) or nothing.

:func:`write_bag_atomically` writes the bag under a temporary name in the target folder through a
:class:`BagSink` (connections created on first use, messages serialised as CDR) and renames it
into place only when complete; on any error nothing is left behind, and a bag folder being
replaced comes back.  A path ending in ``.mcap`` (or ``.db3`` for ``storage="sqlite3"``) becomes
one storage file, which Foxglove opens directly and ``ros2 bag play`` plays; any other path
becomes a rosbag2 folder (``metadata.yaml`` plus the storage file).  Bags are rosbag2 metadata
version 8, the oldest rosbags writes.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from twinslam.frontend.errors import TwinslamError
from twinslam.frontend.sources.bag_messages import DEFAULT_QOS

Storage = Literal["mcap", "sqlite3"]

_TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
_PLUGINS: Mapping[str, StoragePlugin] = {
    "mcap": StoragePlugin.MCAP,
    "sqlite3": StoragePlugin.SQLITE3,
}
_SUFFIX: Mapping[str, str] = {"mcap": ".mcap", "sqlite3": ".db3"}
_BAG_VERSION: Literal[8] = 8


class BagWriteError(TwinslamError):
    """A bag cannot be written (names the path and the problem)."""


class BagSink:
    """A rosbags writer with connections created on first use; messages serialised as CDR."""

    def __init__(self, writer: Writer) -> None:
        self._writer = writer
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}

    def topic(self, topic: str, msgtype: str, qos: Qos = DEFAULT_QOS) -> None:
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=_TYPESTORE, offered_qos_profiles=[qos]
            )
            self.counts[topic] = 0

    def write(self, topic: str, stamp_ns: int, msg: Any, qos: Qos = DEFAULT_QOS) -> None:
        self.topic(topic, msg.__msgtype__, qos)
        data = _TYPESTORE.serialize_cdr(msg, msg.__msgtype__)
        self._writer.write(self._connections[topic], int(stamp_ns), data)
        self.counts[topic] += 1


def _layout(path: Path, storage: str) -> bool:
    """``True`` for a single storage file, ``False`` for a rosbag2 folder."""
    if storage not in _PLUGINS:
        raise BagWriteError(f"{path}: unknown storage {storage!r} (expected 'mcap' or 'sqlite3')")
    known = {s: k for k, s in _SUFFIX.items()}
    if path.suffix in known:
        if known[path.suffix] != storage:
            raise BagWriteError(
                f"{path}: a '{path.suffix}' file holds {known[path.suffix]} storage, not "
                f"{storage}; name it '{path.stem}{_SUFFIX[storage]}' or pick the storage to match"
            )
        return True
    return False


def write_bag_atomically(
    path: Path | str,
    storage: str,
    fill: Callable[[BagSink], Mapping[Path, str]],
    *,
    overwrite: bool,
) -> Path:
    """Write a bag via ``fill`` (which returns extra files: final path -> text) atomically."""
    target = Path(path)
    single = _layout(target, storage)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise BagWriteError(f"{target}: the folder {parent} does not exist")
    if target.exists() and not overwrite:
        raise BagWriteError(f"{target} exists already (remove it or choose another name)")
    if target.exists() and target.is_dir() != (not single):
        raise BagWriteError(f"{target} exists and is a {'folder' if target.is_dir() else 'file'}")
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=parent))
    placed: list[Path] = []
    try:
        stem = target.stem if single else target.name
        writer = Writer(tmp / stem, version=_BAG_VERSION, storage_plugin=_PLUGINS[storage])
        with writer:
            extras = fill(BagSink(writer))
        staged: list[tuple[Path, Path]] = []
        for i, (final, text) in enumerate(extras.items()):
            staging = tmp / f"extra{i}"
            staging.write_text(text, encoding="utf-8")
            staged.append((staging, final))
        payload = tmp / stem / f"{stem}{_SUFFIX[storage]}" if single else tmp / stem
        if target.is_dir():
            os.replace(target, tmp / "previous")
        os.replace(payload, target)
        placed.append(target)
        for staging, final in staged:
            os.replace(staging, final)
            placed.append(final)
        return target
    except BaseException as exc:
        for done in placed:
            if done.is_dir():
                shutil.rmtree(done, ignore_errors=True)
            else:
                done.unlink(missing_ok=True)
        previous = tmp / "previous"
        if previous.exists() and not target.exists():
            os.replace(previous, target)  # a replaced bag folder comes back
        if isinstance(exc, TwinslamError):
            raise
        if isinstance(exc, Exception):
            raise BagWriteError(f"{target}: writing the bag failed: {exc}") from exc
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


__all__ = ["BagSink", "BagWriteError", "Storage", "write_bag_atomically"]

"""Damaged bags: zero bytes, random bytes, truncated, overwritten in the middle, without a motion
topic, without ``/tf_static``.  ``bag-info`` and ``run --bag`` either refuse with one line naming
the bag (a bag whose messages fall short of its index included), or, for a bag that is whole
but lacks an optional topic, run and say what they assumed."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from tests.fuzz.cli import judge, run_cli
from tests.fuzz.values import cases
from twinslam.compare.export import write_recording_bag
from twinslam.sim.run import simulate

DAMAGE = ("zero bytes", "random bytes", "truncated", "overwritten")


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One simulated recording (``basic``, 8 s) as an MCAP file and as a sqlite3 bag folder."""
    folder = tmp_path_factory.mktemp("bags")
    recording = simulate("basic", 3, duration_s=8.0)
    return {
        "mcap": write_recording_bag(recording, folder / "run.mcap", storage="mcap"),
        "sqlite3": write_recording_bag(recording, folder / "run_db", storage="sqlite3"),
    }


def _payload(bag: Path) -> Path:
    """The file holding a bag's messages (the bag itself, or the .db3 in its folder)."""
    return bag if bag.is_file() else next(bag.glob("*.db3"))


def _damaged(bag: Path, where: Path, how: str, at: float, seed: int) -> Path:
    target = where / bag.name
    if target.exists():
        shutil.rmtree(target) if target.is_dir() else target.unlink()
    if bag.is_dir():
        shutil.copytree(bag, target)
    else:
        shutil.copy2(bag, target)
    for extra in bag.parent.glob(f"{bag.name}*.yaml"):  # the sidecar
        shutil.copy2(extra, where / extra.name)
    payload = _payload(target)
    data = bytearray(payload.read_bytes())
    rng = np.random.default_rng(seed)
    if how == "zero bytes":
        data = bytearray()
    elif how == "random bytes":
        data = bytearray(rng.bytes(max(16, int(at * 20_000))))
    elif how == "truncated":
        data = data[: int(len(data) * (0.1 + 0.8 * at))]
    elif how == "overwritten":
        start = int((len(data) - 5_000) * (0.1 + 0.8 * at))
        data[start : start + 5_000] = rng.bytes(5_000)
    payload.write_bytes(bytes(data))
    return target


@cases(20)
@given(
    storage=st.sampled_from(["mcap", "sqlite3"]),
    how=st.sampled_from(DAMAGE),
    at=st.floats(min_value=0.0, max_value=1.0),
    seed=st.integers(min_value=0, max_value=2**16),
)
def test_a_damaged_bag(
    storage: str, how: str, at: float, seed: int, bags: dict[str, Path], tmp_path: Path
) -> None:
    bag = _damaged(bags[storage], tmp_path, how, at, seed)
    out = tmp_path / "out"
    if out.exists():
        shutil.rmtree(out)
    info = run_cli(["bag-info", str(bag)])
    judge("bag", info, must_refuse=True, names=(bag.name,), warning="truncated or damaged")
    outcome = run_cli(["run", "--bag", str(bag), "--out", str(out), "--no-progress"])
    judge("bag", outcome, must_refuse=True, names=(bag.name,))
    assert not out.exists()


def _copy_without(bag: Path, target: Path, dropped: set[str]) -> Path:
    """``bag`` (a ROS 2 MCAP bag of standard messages) copied message by message, less the
    ``dropped`` topics."""
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    out = target.with_suffix("")
    with Reader(bag) as reader, Writer(out, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        kept = {
            c.id: w.add_connection(c.topic, c.msgtype, typestore=typestore)
            for c in reader.connections
            if c.topic not in dropped
        }
        for c, stamp, raw in reader.messages():
            if c.id in kept:
                w.write(kept[c.id], stamp, raw)
    sidecar = bag.with_name(f"{bag.name}.twinslam.yaml")  # the robot description stays
    shutil.copy2(sidecar, out.with_name(f"{out.name}.twinslam.yaml"))
    return out


@pytest.mark.parametrize(
    ("dropped", "sensor"), [({"/joint_states", "/scan"}, "fake"), ({"/tf_static"}, "lidar")]
)
def test_a_bag_without_a_topic(
    dropped: set[str], sensor: str, bags: dict[str, Path], tmp_path: Path
) -> None:
    """Without a motion source (no wheels, no scans to match) the run is refused and says what
    to do; without ``/tf_static`` it runs (the sidecar's robot description holds the lidar
    mount) and warns that the bag's counts differ from the sidecar's."""
    bag = _copy_without(bags["mcap"], tmp_path / "cut.mcap", dropped)
    out = tmp_path / "out"
    argv = ["run", "--bag", str(bag), "--sensor", sensor, "--out", str(out), "--no-progress"]
    if sensor == "lidar":
        argv += ["--association", "mahalanobis"]
    outcome = run_cli(argv)
    motion = "/tf_static" not in dropped
    judge("bag", outcome, must_refuse=motion, names=(bag.name, "motion"))
    if not motion:
        assert outcome.code == 0
        assert "/tf_static: 1 vs 0" in outcome.err + outcome.out

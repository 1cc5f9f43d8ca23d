"""``twinslam simulate``: simulate a world and, optionally, record it as a ROS 2 bag."""

from __future__ import annotations

import argparse
from pathlib import Path

from twinslam.compare.cli_options import overwrite_option, seed
from twinslam.frontend.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sim = sub.add_parser("simulate", help="simulate a world; optionally record it as a ROS 2 bag")
    sim.add_argument("--world", required=True, help="shipped world name or scenario YAML file")
    sim.add_argument("--seed", type=seed, default=0)
    sim.add_argument("--duration", type=float, help="simulate only this many seconds")
    sim.add_argument("--out", type=Path, help="write the recording as a bag (e.g. run.mcap)")
    sim.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    overwrite_option(sim, "an existing --out bag")


def command(a: argparse.Namespace) -> int:
    from collections import Counter

    from twinslam.sim.run import simulate

    if a.duration is not None and not a.duration > 0:
        raise ConfigError(f"--duration must be positive, got {a.duration}")
    if a.out is not None:
        from twinslam.compare.results import check_new_file

        check_new_file(a.out, "--out", overwrite=a.overwrite)
    recording = simulate(a.world, a.seed, duration_s=a.duration)
    counts = Counter(type(s).__name__ for s in recording.samples)
    span_s = (recording.end_ns - recording.start_ns) / 1e9
    kinds = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    print(f"simulated {recording.name} (seed {a.seed}): {span_s:.1f} s, {kinds}")
    if a.out is not None:
        from twinslam.compare.export import write_recording_bag

        write_recording_bag(recording, a.out, storage=a.storage, overwrite=a.overwrite)
        print(f"bag: {a.out.resolve()}")
    return 0

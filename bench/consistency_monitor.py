"""Choosing the consistency monitor's window and confidence on MR.CLAM Dataset 6 (Vicon truth).

Usage::

    python bench/consistency_monitor.py [--data DIR] [--robots 1 2 3 4 5]
                                        [--associations known jcbb]
                                        [--windows 5 10 20] [--confidences 0.99 0.999 0.9999]

Per robot and association, one EKF pass exactly as ``twinslam run --mrclam DIR --robot N
--association A`` runs it (the source's recommended configuration, the EKF alone) with the
monitor's actions off (``ekf.lost.actions: false``: the filter is the one without them), keeping
the NIS of every accepted update and the pose NEES at the Vicon stamps (as ``metrics.json``
computes it).  The monitor (:class:`twinslam.frontend.consistency.ConsistencyMonitor`) is then
replayed on each NIS stream for every window and confidence.  Printed per setting, over all
passes: the episodes, the time inside them, **detected** (the share of the Vicon stamps with
NEES above ``chi2.ppf(0.999, 3)`` = 16.3 that lie inside an episode) and **false** (the share of
the episode time whose NEES is below it), then per pass the mean NEES, the largest window ratio
and the episodes of the shipped setting.  A replay does not act, so an episode's actions do not
change the stream it is judged on: it measures the test, not the actions.

The settings are chosen on this dataset, never per robot; Datasets 1, 2 and 4 (no robot truth)
then judge what the actions do to the map and the association (``bench/mrclam_report.py``).
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from mrclam_report import run_configuration
from scipy.stats import chi2

from twinslam.compare.evaluation import evaluate
from twinslam.compare.runner import load_recording, run_config
from twinslam.frontend.consistency import ConsistencyConfig, ConsistencyMonitor
from twinslam.frontend.types import Decision, FloatArray, IntArray

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mrclam"
DEFAULT_DATA = DEFAULT_DATA / "MRCLAM_Dataset6"
#: a pose NEES above this (3 dof, 99.9 %) counts as an inconsistent instant
BAD_NEES = float(chi2.ppf(0.999, 3))

Stream = tuple[IntArray, FloatArray, IntArray, FloatArray]


def one_pass(data: Path, robot: int, association: str) -> Stream:
    """The NIS stream (stamp of each accepted update, its d2) and the NEES series (Vicon stamp
    [ns], NEES) of one EKF pass with the monitor's actions off."""
    config = run_configuration(
        data,
        robot,
        association={"policy": association},
        backends=["ekf"],
        batch=False,
        ekf={"lost": {"actions": False}},
    )
    recording = load_recording(config)
    result = run_config(config, recording=recording, progress=False)
    run = result.estimators["ekf"]
    stamps, d2 = [], []
    for report in run.reports:
        for o in report.outcomes:
            if o.decision is not Decision.REJECTED and o.mahalanobis_sq is not None:
                stamps.append(report.stamp_ns)
                d2.append(float(o.mahalanobis_sq))
    trajectory = evaluate(result).estimators["ekf"].trajectory
    assert trajectory is not None
    nees_ns = np.round(np.asarray(trajectory.stamps_s) * 1e9).astype(np.int64)
    return (
        np.array(stamps, dtype=np.int64),
        np.array(d2),
        nees_ns,
        np.asarray(trajectory.nees, dtype=np.float64),
    )


def replay(stream: Stream, config: ConsistencyConfig) -> list[tuple[int, int]]:
    """The episodes ``(start_ns, end_ns)`` the monitor opens on the stream (one still open at
    the end runs to the last NEES stamp)."""
    stamps, d2, nees_ns, _ = stream
    monitor = ConsistencyMonitor(config)
    cuts = np.flatnonzero(np.diff(stamps)) + 1
    for idx in np.split(np.arange(len(stamps)), cuts):
        if len(idx):
            monitor.add(int(stamps[idx[0]]), [(float(v), 2) for v in d2[idx]])
    end = int(nees_ns[-1]) if len(nees_ns) else 0
    return [(e.start_ns, e.end_ns if e.end_ns is not None else end) for e in monitor.episodes]


def scores(stream: Stream, episodes: Sequence[tuple[int, int]]) -> tuple[int, int, int, float]:
    """``(bad stamps, bad stamps inside an episode, good stamps inside one, episode time [s])``."""
    _, _, nees_ns, nees = stream
    inside = np.zeros(len(nees_ns), dtype=bool)
    for start, end in episodes:
        inside |= (nees_ns >= start) & (nees_ns <= end)
    bad = np.isfinite(nees) & (nees > BAD_NEES)
    good = np.isfinite(nees) & ~bad
    span = sum(end - start for start, end in episodes) / 1e9
    return int(bad.sum()), int((bad & inside).sum()), int((good & inside).sum()), span


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--robots", type=int, nargs="*", default=[1, 2, 3, 4, 5])
    parser.add_argument("--associations", nargs="*", default=["known", "jcbb"])
    parser.add_argument("--windows", type=float, nargs="*", default=[5.0, 10.0, 20.0])
    parser.add_argument("--confidences", type=float, nargs="*", default=[0.99, 0.999, 0.9999])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    if not args.data.is_dir():
        print(f"no dataset at {args.data}", file=sys.stderr)
        return 2
    passes = [(n, a) for a in args.associations for n in args.robots]
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=spawn) as pool:
        futures = [pool.submit(one_pass, args.data, n, a) for n, a in passes]
        streams = [f.result() for f in futures]
    shipped = ConsistencyConfig()
    print(f"== monitor settings replayed on {len(passes)} EKF passes of {args.data.name} "
          f"(NEES bad above {BAD_NEES:.1f}); shipped: window {shipped.window_s:g} s, "
          f"confidence {shipped.confidence:g}, min_updates {shipped.min_updates}")
    print(f"{'window s':>8} {'confidence':>10} {'episodes':>8} {'in episode s':>12} "
          f"{'detected %':>10} {'false %':>8}")
    for window in args.windows:
        for confidence in args.confidences:
            config = ConsistencyConfig(
                window_s=window, confidence=confidence, min_updates=shipped.min_updates
            )
            bad = hit = false = 0
            count, span = 0, 0.0
            for stream in streams:
                episodes = replay(stream, config)
                b, h, f, s = scores(stream, episodes)
                bad, hit, false, span = bad + b, hit + h, false + f, span + s
                count += len(episodes)
            inside = hit + false
            print(f"{window:8g} {confidence:10g} {count:8d} {span:12.1f} "
                  f"{100 * hit / bad if bad else float('nan'):10.1f} "
                  f"{100 * false / inside if inside else float('nan'):8.1f}")
    print()
    print(f"{'robot':>5} {'association':>11} {'NEES mean':>9} {'bad %':>6} {'max ratio':>9} "
          f"{'episodes (shipped)':>18}")
    for (n, a), stream in zip(passes, streams, strict=True):
        nees = stream[3][np.isfinite(stream[3])]
        monitor = ConsistencyMonitor(shipped)
        episodes = replay(stream, shipped)
        ratio = _max_ratio(stream, shipped, monitor)
        print(f"{n:5d} {a:>11} {float(np.mean(nees)):9.2f} "
              f"{100 * float(np.mean(nees > BAD_NEES)):6.1f} {ratio:9.2f} {len(episodes):18d}")
    return 0


def _max_ratio(stream: Stream, config: ConsistencyConfig, monitor: ConsistencyMonitor) -> float:
    stamps, d2, _, _ = stream
    cuts = np.flatnonzero(np.diff(stamps)) + 1
    for idx in np.split(np.arange(len(stamps)), cuts):
        if len(idx):
            monitor.add(int(stamps[idx[0]]), [(float(v), 2) for v in d2[idx]])
    ratio = monitor.record().max_ratio
    return float("nan") if ratio is None else ratio


if __name__ == "__main__":
    sys.exit(main())

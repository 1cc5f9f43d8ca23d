"""What the study machinery costs and what two workers gain, measured in one process.

The same N runs (seeds 0 .. N-1 of one world, lidar cylinders, Mahalanobis association, no
figures) three ways:

- ``plain``: a loop of :func:`twinslam.compare.results.execute` in a process of its own (one
  per round; its start and imports not counted), each run into its own result folder: what a
  user's own serial loop costs;
- ``study, 1 worker``: :func:`twinslam.compare.study.run_study` on a LocalCluster of one worker
  process (cluster start, task submission, ``series.npz``, the table; no report): the per-run
  overhead of the study machinery is ``(study_1 - plain) / N`` against ``plain / N``;
- ``study, 2 workers``: the same on two worker processes: the speed-up is ``plain / study_2``.

The three are interleaved in one invocation, so that they see the same machine: the N runs are
split into ``--rounds`` blocks (runs ``i, i + R, i + 2R, ...``), and each round runs its block
the three ways, in an order that rotates from round to round, so that a machine that gets
slower or faster during the bench, or a first line that warms the caches, favours none of them.
The two clusters are started once, before the first round, and stopped after the last; their
start and stop are timed and added to their lines, as a study of all N runs would pay them
once.  The line's figures are the sums over the rounds; the ratios are also printed per round
(lowest to highest), which shows how far the machine moved them.  Beside the wall time, each
line has two CPU times per run, which a machine shared with other work inflates far less than
the wall time:

- ``run CPU``: the CPU time of the runs themselves (the plain loop's process, which runs them
  in one thread; in a study the thread of the worker that ran each run,
  :attr:`RunOutcome.cpu_s <twinslam.compare.study.worker.RunOutcome>`): whether the same run
  costs more inside a worker;
- ``all CPU``: every process of the line: this one (in a study also the client, the scheduler
  and the nannies) and its finished child processes (the workers, counted when they exit):
  what the machinery costs the machine as a whole.

``--settings`` measures instead what the Dask settings of the study's LocalCluster
(:data:`twinslam.compare.study.engine.QUIET_CLUSTER`) save: the same N runs as a study on a
1-worker LocalCluster started with Dask's defaults (the profiler off) and with the study's
settings, alternately, ``--repeat`` times each, through the cluster's scheduler address; printed
per run is the CPU time of the machinery, all CPU minus run CPU (the worker's and the
scheduler's event loops, the cluster's start and stop, the table).

``cores`` is all CPU over wall: the cores the line had on average (at most 1 for the plain
loop, 2 for two workers on two cores).  The load average (1 minute) at the start and end of each
line tells a loaded machine: on two cores, a load above 2 means the runs waited for a core, and
the wall times then say more about the other work than about the study.  Usage::

    python bench/bench_study.py [--runs 40] [--rounds 4] [--world basic] [--duration S]
    python bench/bench_study.py --settings [--repeat 2] [--runs 8] [--duration 25]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

from twinslam.compare.results import execute
from twinslam.compare.study import run_study, study_from_mapping
from twinslam.compare.study.engine import QUIET_CLUSTER

#: Dask's own settings but for the profiler, which the study turned off first
DASK_DEFAULTS: dict[str, Any] = {"distributed.worker.profile.enabled": False}


def _study(runs: int, world: str, duration_s: float | None) -> Any:
    source: dict[str, Any] = {"world": world}
    if duration_s is not None:
        source["duration_s"] = duration_s
    return study_from_mapping(
        {
            "base": {
                "source": source,
                "sensor": "lidar",
                "association": {"policy": "mahalanobis"},
                "backends": ["odometry", "ekf", "graph"],
                "batch": False,
            },
            "seeds": runs,
        },
        where="bench_study",
    )


@dataclass(frozen=True)
class Measured:
    """One line of the bench: wall time, run CPU and all CPU [s], 1-minute load at both ends."""

    wall_s: float
    run_cpu_s: float
    all_cpu_s: float
    load_start: float
    load_end: float


def _children_cpu_s() -> float:
    """User + system CPU time of this process's finished (and waited-for) descendants."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _measure(work: Callable[[], float | None]) -> Measured:
    """Run ``work``, which returns its runs' CPU time, or None when they ran in this process."""
    load = os.getloadavg()[0]
    start, cpu, children = time.perf_counter(), time.process_time(), _children_cpu_s()
    run_cpu = work()
    wall = time.perf_counter() - start
    own = time.process_time() - cpu
    all_cpu = own + _children_cpu_s() - children
    return Measured(wall, own if run_cpu is None else run_cpu, all_cpu, load, os.getloadavg()[0])


def _print_line(what: str, m: Measured, n: int) -> None:
    print(
        f"{what:26s}{m.wall_s / n:8.2f}{m.run_cpu_s / n:10.2f}{m.all_cpu_s / n:10.2f}"
        f"{m.wall_s:9.1f}{m.all_cpu_s / m.wall_s:7.2f}   {m.load_start:4.1f} -> {m.load_end:4.1f}",
        flush=True,
    )


def _percent(a: float, b: float) -> str:
    return f"{100 * (a - b) / b:+.1f} %"


def _with_settings(study: Any, out: Path, settings: dict[str, Any]) -> float:
    """The study on a 1-worker LocalCluster started with ``settings``; its runs' CPU time."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(settings):
        cluster = LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
    try:
        r = run_study(study, out, scheduler=cluster.scheduler_address, progress=False, report=False)
    finally:
        cluster.close()
    assert r.failed == 0, "a run failed"
    return r.run_cpu_s


def _compare_settings(study: Any, repeat: int) -> None:
    n = len(study)
    print(f"machinery CPU = all CPU - run CPU, 1 worker; {repeat} x each, alternately")
    with tempfile.TemporaryDirectory(prefix="bench_study.") as tmp:
        for i in range(repeat):
            for name, settings in (("Dask defaults", DASK_DEFAULTS), ("study", QUIET_CLUSTER)):
                out = Path(tmp) / f"{i}-{len(settings)}"
                m = _measure(partial(_with_settings, study, out, settings))
                machinery = (m.all_cpu_s - m.run_cpu_s) / n
                print(
                    f"{name + ' settings:':24s} machinery CPU {machinery:6.3f} s per run, "
                    f"run CPU {m.run_cpu_s / n:6.2f} s per run, wall {m.wall_s:6.1f} s,"
                    f" load {m.load_start:.1f} -> {m.load_end:.1f}",
                    flush=True,
                )


def _tree_cpu_s() -> float:
    """User + system CPU time of this process and every descendant, alive or finished."""
    import psutil  # type: ignore[import-untyped]

    total = time.process_time() + _children_cpu_s()
    for child in psutil.Process().children(recursive=True):
        try:
            t = child.cpu_times()
        except psutil.Error:  # exited since the listing
            continue
        total += t.user + t.system
    return total


def _measure_tree(work: Callable[[], float]) -> Measured:
    """Run ``work`` (it returns its runs' CPU time) with the CPU of the whole process tree."""
    load = os.getloadavg()[0]
    start, cpu = time.perf_counter(), _tree_cpu_s()
    run_cpu = work()
    wall = time.perf_counter() - start
    return Measured(wall, run_cpu, _tree_cpu_s() - cpu, load, os.getloadavg()[0])


def _plain_loop(block: Any, root: Path) -> tuple[float, float]:
    """The plain loop over ``block`` in this thread: its wall and CPU time [s]."""
    start, cpu = time.perf_counter(), time.thread_time()
    for spec in block.runs:
        execute(spec.config(), root / spec.id, progress=False, figures=False)
    return time.perf_counter() - start, time.thread_time() - cpu


def _plain(args: argparse.Namespace, block: int, root: Path) -> Measured:
    """The plain loop over round ``block``'s runs in a fresh process of its own, as a user's
    loop runs: the clusters' event loops live in this process and would take the GIL from a
    loop run here.  Its wall and CPU are the loop's alone (the process's start and imports, a
    cost the study's workers pay in the clusters' start, are left out)."""
    command = [
        sys.executable, __file__, "--plain-block", str(block), "--rounds", str(args.rounds),
        "--runs", str(args.runs), "--world", args.world, "--out", str(root),
    ]
    if args.duration is not None:
        command += ["--duration", str(args.duration)]
    load = os.getloadavg()[0]
    done = subprocess.run(command, check=True, capture_output=True, text=True)
    wall, cpu = json.loads(done.stdout.strip().splitlines()[-1])
    return Measured(wall, cpu, cpu, load, os.getloadavg()[0])


def _blocks(study: Any, rounds: int) -> list[Any]:
    """The study's runs ``i, i + rounds, i + 2 rounds, ...`` for each round ``i`` (non-empty)."""
    blocks = [replace(study, runs=study.runs[i::rounds]) for i in range(rounds)]
    return [b for b in blocks if b.runs]


def _close(cluster: Any) -> float:
    cluster.close()
    return 0.0


def _total(parts: list[Measured]) -> Measured:
    return Measured(
        sum(m.wall_s for m in parts),
        sum(m.run_cpu_s for m in parts),
        sum(m.all_cpu_s for m in parts),
        parts[0].load_start,
        parts[-1].load_end,
    )


def _spread(values: list[float], fmt: str) -> str:
    return " .. ".join(format(v, fmt) for v in (min(values), max(values)))


def _interleaved(study: Any, args: argparse.Namespace) -> None:
    """The three lines over ``rounds`` interleaved blocks (module docstring)."""
    import dask
    from distributed import LocalCluster

    n = len(study)
    blocks = _blocks(study, args.rounds)
    lines: dict[str, list[Measured]] = {"plain": [], "1": [], "2": []}
    clusters: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="bench_study.") as tmp:
        root = Path(tmp)

        def start(workers: int) -> float:
            with dask.config.set(QUIET_CLUSTER):
                clusters[str(workers)] = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True,
                    dashboard_address=":0",
                )
            return 0.0

        for workers in (1, 2):
            lines[str(workers)].append(_measure_tree(partial(start, workers)))
        try:
            order = ["plain", "1", "2"]
            for i, block in enumerate(blocks):
                for name in order[i % 3 :] + order[: i % 3]:
                    out = root / name / str(i)
                    if name == "plain":
                        lines[name].append(_plain(args, i, out))
                        continue
                    address = clusters[name].scheduler_address

                    def on_cluster(
                        block: Any = block, out: Path = out, address: str = address
                    ) -> float:
                        r = run_study(block, out, scheduler=address, progress=False, report=False)
                        assert r.failed == 0, "a run failed"
                        return r.run_cpu_s

                    lines[name].append(_measure_tree(on_cluster))
        finally:
            for name, cluster in clusters.items():
                lines[name].append(_measure_tree(partial(_close, cluster)))
    plain, one, two = _total(lines["plain"]), _total(lines["1"]), _total(lines["2"])
    _print_line("plain serial loop", plain, n)
    _print_line("study, 1 worker", one, n)
    _print_line("study, 2 workers", two, n)
    # per round: the lines' block times without the clusters' start and stop
    p, o, t = lines["plain"], lines["1"][1:-1], lines["2"][1:-1]
    start_stop = [lines[k][0].wall_s + lines[k][-1].wall_s for k in ("1", "2")]
    print(
        f"clusters' start + stop: {start_stop[0]:.1f} s (1 worker), {start_stop[1]:.1f} s "
        f"(2 workers), in the lines above"
    )
    print(
        f"per-run overhead of the study machinery (1 worker against the plain loop; target "
        f"< 5 %): wall {(one.wall_s - plain.wall_s) / n:+.3f} s = "
        f"{_percent(one.wall_s, plain.wall_s)}, run CPU {_percent(one.run_cpu_s, plain.run_cpu_s)}"
        f", all CPU {_percent(one.all_cpu_s, plain.all_cpu_s)}; per round, wall "
        + _spread(
            [100 * (b.wall_s - a.wall_s) / a.wall_s for a, b in zip(p, o, strict=True)], "+.1f"
        )
        + " %"
    )
    print(
        f"speed-up of 2 workers (target >= 1.8x): {plain.wall_s / two.wall_s:.2f}x over the "
        f"plain serial loop, {one.wall_s / two.wall_s:.2f}x over 1 worker; all CPU of 2 workers "
        f"{_percent(two.all_cpu_s, plain.all_cpu_s)} against the plain loop; per round, over "
        "the plain loop "
        + _spread([a.wall_s / b.wall_s for a, b in zip(p, t, strict=True)], ".2f")
        + "x"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument(
        "--rounds", type=int, default=4, help="interleaved blocks the runs are split into"
    )
    parser.add_argument("--world", default="basic")
    parser.add_argument("--plain-block", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--out", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--duration", type=float, default=None, help="seconds of each run")
    parser.add_argument(
        "--settings", action="store_true", help="Dask's default settings against the study's"
    )
    parser.add_argument("--repeat", type=int, default=2, help="with --settings: times each")
    a = parser.parse_args()
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
    study = _study(a.runs, a.world, a.duration)
    if a.plain_block is not None:
        wall, cpu = _plain_loop(_blocks(study, a.rounds)[a.plain_block], Path(a.out))
        print(json.dumps([wall, cpu]))
        return
    n = len(study)
    print(f"{n} runs of {a.world} (lidar, mahalanobis, odometry + ekf + graph, no figures)")
    if a.settings:
        _compare_settings(study, a.repeat)
        return
    print(
        f"{'':26s}{'wall':>8s}{'run CPU':>10s}{'all CPU':>10s}{'wall':>9s}{'cores':>7s}"
        "   load average"
    )
    print(
        f"{'':26s}{'[s/run]':>8s}{'[s/run]':>10s}{'[s/run]':>10s}{'[s]':>9s}{'':7s}"
        "   start -> end"
    )
    _interleaved(study, a)


if __name__ == "__main__":
    main()

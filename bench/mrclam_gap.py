"""Where the unknown-association gap comes from, on MR.CLAM Dataset 6.

With unknown association a back end ends less accurate than with the barcodes.  Two causes can
be told apart on data whose barcodes name every observation's landmark: the observations the
policy gave to the wrong landmark, and the observations it held back (rejected as ambiguous)
that known association uses.  Per robot and back end this script runs four passes of the
report's configuration (``bench/mrclam_report.py``: the shipped parameter file, the graph with
its batch solution):

1. ``known``: known association on every observation (the reference);
2. ``jcbb``: unknown association, as the report runs it;
3. ``kept``: known association on only the observations pass 2 used -- matched or made a
   landmark online and, for the graph, placed by its batch smoother -- each with its barcode's
   landmark;
4. ``kept-right``: as 3, without the observations pass 2 gave to a wrong landmark (one whose
   majority owner is another subject, ``compare.metrics.association_scores``).

Reading the table: ``kept`` close to ``jcbb`` and far above ``known``: the gap is what the
policy held back, not its mistakes.  ``kept`` close to ``known`` while ``jcbb`` is far above:
the wrong assignments did the damage.  ATE is the report's, the one ``metrics.json`` of
``twinslam run`` holds (``compare.metrics.trajectory_errors``: position RMSE against Vicon, no
alignment).

Usage::

    python bench/mrclam_gap.py [--data DIR] [--robots 1 2 3 4 5] [--backends graph ekf]

Runtime: 4.6 minutes for five robots and both back ends on two cores (two passes at a time).
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from mrclam_report import (
    DEFAULT_DATA,
    backend_result,
    pass_config,
    print_table,
)

from twinslam.compare.config import RunConfig
from twinslam.compare.metrics import association_scores
from twinslam.compare.runner import load_recording, run_config
from twinslam.frontend.sources.mrclam import mrclam_robots
from twinslam.frontend.types import Decision, LandmarkSample, Recording


@dataclass(frozen=True)
class Gap:
    """The four ATEs of one robot and back end, and the observation counts behind them."""

    robot: int
    backend: str
    known_m: float
    jcbb_m: float
    kept_m: float
    kept_right_m: float
    observations: int  #: landmark observations in the recording
    kept: int  #: those pass 2 used
    wrong: int  #: of those, given to a wrong landmark


def restricted(recording: Recording, keep: Callable[[int, int], bool]) -> Recording:
    """``recording`` with only the landmark observations ``(stamp_ns, row)`` that ``keep``."""
    samples = []
    for s in recording.samples:
        if isinstance(s, LandmarkSample):
            rows = [i for i in range(len(s.range_m)) if keep(s.stamp_ns, i)]
            if not rows:
                continue
            s = dataclasses.replace(
                s,
                ids=None if s.ids is None else s.ids[rows],
                range_m=s.range_m[rows],
                bearing_rad=s.bearing_rad[rows],
            )
        samples.append(s)
    return dataclasses.replace(recording, samples=tuple(samples))


def gap(data: Path, robot: int, kind: str) -> Gap:
    """The four passes of the module docstring for one robot and back end."""
    known_cfg = pass_config(data, robot, "known", kind)
    rec = load_recording(known_cfg)

    def ate(config: RunConfig, recording: Recording, association: str) -> float:
        result = run_config(config, recording=recording, progress=False)
        return backend_result(kind, association, result, recording, config.metrics).ate_m

    unknown_cfg = pass_config(data, robot, "jcbb", kind)
    result = run_config(unknown_cfg, recording=rec, progress=False)
    jcbb_m = backend_result(kind, "jcbb", result, rec, unknown_cfg.metrics).ate_m
    online = result.estimators[kind]
    scored = result.estimators.get("graph_batch") or online
    scores = association_scores(scored.associations)
    owners = dict(scores.owners) if scores is not None else {}
    true_ids = {s.stamp_ns: s.ids for s in rec.of_type(LandmarkSample)}
    used: dict[tuple[int, int], int] = {}  # (stamp, row) -> landmark id
    for report in online.reports:
        for o in report.outcomes:
            if o.decision is not Decision.REJECTED and o.landmark_id is not None:
                used[(report.stamp_ns, o.index)] = int(o.landmark_id)
    for stamp, index, _ in scored.unmatched:
        del used[(stamp, index)]
    for stamp, index, lid in scored.reassociated:
        used[(stamp, index)] = lid
    wrong = set()
    for (stamp, index), lid in used.items():
        ids = true_ids[stamp]
        if ids is not None and owners.get(lid) != int(ids[index]):
            wrong.add((stamp, index))
    kept = restricted(rec, lambda stamp, i: (stamp, i) in used)
    kept_right = restricted(rec, lambda stamp, i: (stamp, i) in used and (stamp, i) not in wrong)
    return Gap(
        robot=robot,
        backend=kind,
        known_m=ate(known_cfg, rec, "known"),
        jcbb_m=jcbb_m,
        kept_m=ate(known_cfg, kept, "known"),
        kept_right_m=ate(known_cfg, kept_right, "known"),
        observations=sum(len(s.range_m) for s in rec.of_type(LandmarkSample)),
        kept=len(used),
        wrong=len(wrong),
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--robots", type=int, nargs="*", default=None)
    parser.add_argument("--backends", nargs="*", default=["graph", "ekf"])
    args = parser.parse_args(argv)
    if not args.data.is_dir():
        print(f"no dataset at {args.data}", file=sys.stderr)
        return 2
    bad = [b for b in args.backends if b not in ("graph", "ekf")]
    if bad:
        print(f"--backends: expected graph or ekf, got {', '.join(bad)}", file=sys.stderr)
        return 2
    robots = args.robots or mrclam_robots(args.data)
    jobs = [(robot, kind) for kind in args.backends for robot in robots]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=2, mp_context=context) as pool:
        futures = [pool.submit(gap, args.data, robot, kind) for robot, kind in jobs]
        gaps = [f.result() for f in futures]
    rows = [
        [
            g.backend,
            str(g.robot),
            f"{g.known_m:.3f}",
            f"{g.jcbb_m:.3f}",
            f"{g.kept_m:.3f}",
            f"{g.kept_right_m:.3f}",
            f"{g.jcbb_m / g.known_m:.2f}",
            f"{g.kept_m / g.known_m:.2f}",
            f"{g.kept}/{g.observations}",
            str(g.wrong),
        ]
        for g in gaps
    ]
    print("ATE [m] against Vicon, no alignment; ratios to known association")
    print_table(
        [
            "backend",
            "robot",
            "known",
            "jcbb",
            "kept",
            "kept-right",
            "jcbb/known",
            "kept/known",
            "kept obs",
            "wrong",
        ],
        rows,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

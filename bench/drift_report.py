"""How the EKF and the graph handle drift on the shipped drift worlds, per seed.

Usage::

    python bench/drift_report.py [--worlds sparse_hall figure_eight] [--seeds 2 3 4 5 6]
                                 [--lidar | --lidar-only] [--jobs 2]
                                 [--set ekf.jacobians=current ...]

For every world and seed, one pass of the comparison layer (``compare.runner.run_config``, as
``twinslam run --world W --seed S --sensor fake --association known --no-batch`` runs it, with
the default EKF and graph) and, with ``--lidar``, two more passes with the lidar: ``jcbb`` and
known association (``lidar/k``, the baseline of the jcbb pass).
Printed per pass: EKF and graph ATE RMSE (the graph's iSAM2 trajectory, revised as it goes,
and its online ATE: each pose as it was estimated at its time, the figure comparable with a
filter's), EKF and graph pose NEES mean and median (3 dof), innovations each back end rejected
(the known-association gate, ``association.known_gate_d2``), EKF observations relinearised by
the iterated update of close landmarks (``ekf.close_iterations``), and, for lidar + jcbb, the
landmarks mapped, duplicates and spurious ones (``compare.map_metrics.map_errors``).  Then the
drift table of each pass (``compare.drift_table``): landmark-free stretches, the error growth per
metre in them, the pose NEES in them, loop closures and the mean correction at each.

Targets (issue "drift and loop closure", known association): EKF NEES median inside the 95 %
band of chi-square(3) and mean <= 10; EKF ATE <= 2x the graph's.  Each is judged per pass and
printed as pass/fail, against the graph's ATE both as revised and as online.

Targets of the lidar + jcbb passes (loop closure under unknown association): duplicates 0 and
spurious landmarks 0 in both back ends, and the graph's ATE <= 1.2x its ATE with known
association on the same world and seed: the ``lidar/k`` pass, the same detections labelled with
their true cylinders from the ground truth (:mod:`twinslam.compare.truth_labels`), so that the
ratio is the association's alone.  The
merges of landmarks mapped twice (``ekf.merge_gate_d2``, ``graph.merge_gate_d2``) are printed
per back end (``mrg e/g``).

Parameters of the defaults were chosen on seeds 0 and 1; judge on seeds 2-6 (the default).
``--set`` changes one option of every run (a dotted path of the run configuration, a YAML
value), to compare variants.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import yaml

from twinslam.compare.config import config_from_mapping
from twinslam.compare.evaluation import evaluate
from twinslam.compare.metrics import chi2_band
from twinslam.compare.runner import run_config

WORLDS = ("sparse_hall", "figure_eight")
MEAN_NEES_MAX = 10.0
ATE_RATIO_MAX = 2.0
KNOWN_ATE_RATIO_MAX = 1.2


@dataclass(frozen=True)
class Row:
    world: str
    seed: int
    sensor: str
    policy: str
    values: dict[str, Any]

    @property
    def label(self) -> str:
        """``fake``, ``lidar`` (jcbb) or ``lidar/k`` (the lidar with known association)."""
        return self.sensor + ("/k" if self.sensor != "fake" and self.policy == "known" else "")


def _options(sets: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in sets:
        path, _, value = item.partition("=")
        node = out
        keys = path.split(".")
        for key in keys[:-1]:
            node = node.setdefault(key, {})
        node[keys[-1]] = yaml.safe_load(value)
    return out


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def one(world: str, seed: int, sensor: str, policy: str, sets: list[str]) -> Row:
    """One pass and its figures."""
    values = _merge(
        {
            "source": {"world": world},
            "sensor": sensor,
            "association": {"policy": policy},
            "seed": seed,
            "backends": ["ekf", "graph"],
            "batch": False,
        },
        _options(sets),
    )
    config = config_from_mapping(values)
    result = run_config(config, progress=False)
    ev = evaluate(result)
    out: dict[str, Any] = {}
    for name in ("ekf", "graph"):
        e = ev.estimators[name]
        if e.error is not None or e.trajectory is None or e.consistency is None:
            out[name] = {"error": e.error or "no trajectory"}
            continue
        er = e.run
        diag = dict(er.diagnostics) if er is not None else {}
        out[name] = {
            "ate": e.trajectory.ate_rmse_m,
            "online_ate": e.online.ate_rmse_m if e.online is not None else None,
            "nees_mean": e.consistency.nees_mean,
            "nees_median": e.consistency.nees_median,
            "rejected": e.decisions.get("rejected", 0),
            "close_iterated": int(diag.get("close_iterated", 0)),
            "landmarks": e.map.estimated if e.map else None,
            "duplicates": e.map.duplicates if e.map else None,
            "spurious": e.map.spurious if e.map else None,
            "drift": e.drift.summary() if e.drift is not None else None,
            "merges": int(diag.get("merges", 0)),
        }
    return Row(world, seed, sensor, policy, out)


def print_drift_tables(rows: list[Row]) -> None:
    """The drift table of each pass (``compare.drift_table``, online estimates)."""
    print("\ndrift table (online estimates): landmark-free stretches (count, metres), error growth "
          "median [m/m], pose NEES in them, loop closures, mean correction [m]")
    print(f"{'world':<14}{'seed':>5} {'sensor':<7} {'estimator':<6}{'free':>5}{'m':>7}"
          f"{'growth':>9}{'NEES':>7}{'closures':>9}{'corr':>8}")
    for row in rows:
        for name in ("ekf", "graph"):
            d = row.values[name].get("drift")
            if d is None:
                continue
            print(f"{row.world:<14}{row.seed:>5} {row.label:<7} {name:<6}"
                  f"{d['landmark_free_stretches']:>5}{_fmt(d['landmark_free_m'], '.1f'):>7}"
                  f"{_fmt(d['growth_per_m_median'], '.4f'):>9}"
                  f"{_fmt(d['nees_mean_landmark_free'], '.2f'):>7}{d['loop_closures']:>9}"
                  f"{_fmt(d['correction_mean_m'], '.3f'):>8}")


def _fmt(value: Any, spec: str = ".3f") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return format(value, spec)
    return str(value)


def judge(row: Row) -> dict[str, bool] | None:
    """The targets of a known-association pass (``None`` when a back end failed)."""
    ekf, graph = row.values["ekf"], row.values["graph"]
    if "error" in ekf or "error" in graph:
        return None
    lo, hi = chi2_band(3)
    return {
        "median": lo <= ekf["nees_median"] <= hi,
        "mean": ekf["nees_mean"] <= MEAN_NEES_MAX,
        "ate": ekf["ate"] <= ATE_RATIO_MAX * graph["ate"],
        "ate_online": ekf["ate"] <= ATE_RATIO_MAX * graph["online_ate"],
    }


def judge_unknown(row: Row, known: Row | None) -> dict[str, bool] | None:
    """The targets of a lidar + jcbb pass, ``known`` the same world and seed with known
    association (``None``: the ATE target is not judged)."""
    ekf, graph = row.values["ekf"], row.values["graph"]
    if "error" in ekf or "error" in graph:
        return None
    out = {
        "dup": ekf["duplicates"] == 0 and graph["duplicates"] == 0,
        "spur": ekf["spurious"] == 0 and graph["spurious"] == 0,
    }
    if baseline_ok(known):
        assert known is not None
        out["ate_known"] = graph["ate"] <= KNOWN_ATE_RATIO_MAX * known.values["graph"]["ate"]
    return out


def baseline_ok(known: Row | None) -> bool:
    """Whether the known-association pass is a baseline to judge against: its graph finished
    and mapped every landmark where it is (no duplicate, no spurious landmark).  A graph that
    lost its way with known association says nothing about what the association costs."""
    if known is None or "error" in known.values["graph"]:
        return False
    g = known.values["graph"]
    return bool(g["duplicates"] == 0 and g["spurious"] == 0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[2, 3, 4, 5, 6])
    parser.add_argument("--lidar", action="store_true",
                        help="also lidar + jcbb passes, and lidar + known as their baseline")
    parser.add_argument("--lidar-only", action="store_true", help="only the lidar passes")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--set", dest="sets", action="append", default=[],
                        help="PATH=VALUE, an option of every run (e.g. ekf.jacobians=current)")
    args = parser.parse_args(argv)
    lidar = [("lidar", "known"), ("lidar", "jcbb")]
    passes = lidar if args.lidar_only else [("fake", "known"), *lidar] if args.lidar else [
        ("fake", "known")]
    jobs = [(w, s, sensor, policy) for sensor, policy in passes
            for w in args.worlds for s in args.seeds]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(one, *zip(*jobs, strict=True), [args.sets] * len(jobs)))
    lo, hi = chi2_band(3)
    print(f"targets (fake sensor, known association): EKF NEES median in [{lo:.2f}, {hi:.2f}], "
          f"mean <= {MEAN_NEES_MAX:g}; EKF ATE <= {ATE_RATIO_MAX:g}x graph ATE "
          f"(revised / online)")
    if args.sets:
        print("options:", " ".join(args.sets))
    header = (f"{'world':<14}{'seed':>5} {'sensor':<7}"
              f"{'ekf ATE':>9}{'graph ATE':>10}{'g online':>9}"
              f"{'ekf NEES mean/med':>19}{'graph NEES mean/med':>21}"
              f"{'rej e/g':>9}{'iter':>6}{'lm e/g':>8}{'dup e/g':>8}{'spur e/g':>9}"
              f"{'mrg e/g':>9}  targets")
    print(f"targets (lidar + jcbb): duplicates 0 and spurious 0 in both back ends; graph ATE <= "
          f"{KNOWN_ATE_RATIO_MAX:g}x its known-association ATE (lidar/k: the same detections "
          f"labelled from the ground truth)")
    print(header)
    passed: dict[str, int] = {}
    judged = 0
    known_rows = {(r.world, r.seed): r for r in rows if r.label == "lidar/k"}
    passed_u: dict[str, int] = {}
    judged_u = 0
    for row in rows:
        e, g = row.values["ekf"], row.values["graph"]
        if "error" in e or "error" in g:
            print(f"{row.world:<14}{row.seed:>5} {row.label:<7} failed: "
                  f"{e.get('error') or g.get('error')}")
            continue
        verdict = ""
        if row.sensor == "fake":
            marks = judge(row)
            assert marks is not None
            judged += 1
            for k, v in marks.items():
                passed[k] = passed.get(k, 0) + int(v)
            verdict = " ".join(f"{k}:{'pass' if v else 'FAIL'}" for k, v in marks.items())
        elif row.policy == "jcbb":
            known = known_rows.get((row.world, row.seed))
            marks_u = judge_unknown(row, known)
            assert marks_u is not None
            judged_u += 1
            for k, v in marks_u.items():
                passed_u[k] = passed_u.get(k, 0) + int(v)
            verdict = " ".join(f"{k}:{'pass' if v else 'FAIL'}" for k, v in marks_u.items())
            if baseline_ok(known):
                assert known is not None
                verdict += f" (graph ATE / known {g['ate'] / known.values['graph']['ate']:.2f})"
            else:
                verdict += " (ate_known not judged: the known-association graph failed)"
        print(
            f"{row.world:<14}{row.seed:>5} {row.label:<7}"
            f"{_fmt(e['ate']):>9}{_fmt(g['ate']):>10}{_fmt(g['online_ate']):>9}"
            f"{_fmt(e['nees_mean'], '.2f'):>10}/{_fmt(e['nees_median'], '.2f'):<8}"
            f"{_fmt(g['nees_mean'], '.2f'):>12}/{_fmt(g['nees_median'], '.2f'):<8}"
            f"{e['rejected']:>5}/{g['rejected']:<3}{e['close_iterated']:>6}"
            f"{e['landmarks']:>4}/{g['landmarks']:<3}{e['duplicates']:>4}/{g['duplicates']:<3}"
            f"{e['spurious']:>5}/{g['spurious']:<3}{e['merges']:>5}/{g['merges']:<3}  {verdict}"
        )
    if judged:
        print("passes of the targets over", judged, "known-association runs:",
              ", ".join(f"{k} {v}/{judged}" for k, v in passed.items()))
    if judged_u:
        print("passes of the targets over", judged_u, "lidar + jcbb runs:",
              ", ".join(f"{k} {v}/{judged_u}" for k, v in passed_u.items()))
    print_drift_tables(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

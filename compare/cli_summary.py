"""What ``twinslam run`` prints: the table of one run's estimators, the drift and innovation-noise
lines, and the per-robot summary of a ``--robot all`` run (``summary.md``, ``summary.json``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from twinslam.compare.report import Evaluation


def summary(evaluation: Evaluation) -> str:
    """The table of the run's estimators (ATE, final position error, landmarks, NEES, right
    assignments, runtime) and the EKF-graph parity line."""
    m = evaluation.metrics()
    lines = [
        f"{'estimator':<12} {'ATE RMSE [m]':>13} {'final pos [m]':>14} {'landmarks':>10} "
        f"{'NEES mean':>10} {'NEES median':>12} {'right %':>8} {'runtime [s]':>12}"
    ]

    def f(v: Any, spec: str) -> str:
        return "null" if v is None else format(v, spec)

    for name, e in m["estimators"].items():
        if e["error"] == "not run":
            continue
        if e["error"]:
            lines.append(f"{name:<12} failed: {shorten(str(e['error']))}")
            continue
        lines.append(
            f"{name:<12} {f(e['ate_rmse_m'], '.4f'):>13}"
            f" {f(e['final_position_error_m'], '.4f'):>14}"
            f" {f(e['landmarks']['estimated'], 'd'):>10} {f(e['nees_mean'], '.2f'):>10}"
            f" {f(e['nees_median'], '.2f'):>12} {f(_percent(e), '.1f'):>8}"
            f" {f(e['runtime_s'], '.2f'):>12}"
        )
    p = m["parity"]
    if p["a"] is not None:
        lines.append(
            f"parity ekf-graph: final position {f(p['final_position_diff_m'], '.4f')} m, "
            f"heading {f(p['final_heading_diff_rad'], '.4f')} rad, "
            f"landmarks RMS {f(p['landmark_diff_rms_m'], '.4f')} m"
        )
    return "\n".join(lines)


def shorten(text: str, width: int = 160) -> str:
    """One line of at most ``width`` characters (metrics.json keeps the whole message)."""
    line = " ".join(text.split())
    return line if len(line) <= width else line[: width - 3] + "..."


def _percent(e: dict[str, Any]) -> float | None:
    """Assignments to the right landmark in percent (``None`` without true identities)."""
    right = e["association"]["right_fraction"]
    return None if right is None else 100.0 * right


def drift_lines(evaluation: Evaluation) -> list[str]:
    """One line per estimator with landmark-free stretches: the drift table in brief."""
    from twinslam.compare.evaluation import LABELS

    lines = []
    for name, e in evaluation.estimators.items():
        if e.drift is None or not e.drift.stretches:
            continue
        d = e.drift.summary()
        line = (
            f"drift: {LABELS.get(name, name)}: error growth median "
            f"{d['growth_per_m_median']:+.3f} m/m over {d['landmark_free_stretches']} "
            f"landmark-free stretches ({d['landmark_free_m']:.1f} m)"
        )
        if d["nees_mean_landmark_free"] is not None:
            line += f", pose NEES {d['nees_mean_landmark_free']:.2f} in them"
        if d["loop_closures"]:
            line += (
                f"; {d['loop_closures']} loop closures corrected "
                f"{d['correction_mean_m']:+.3f} m on average"
            )
        lines.append(line)
    return lines


def noise_lines(evaluation: Evaluation) -> list[str]:
    """Per back end and landmark kind: the noise its innovations show against the configured."""
    from twinslam.compare.evaluation import LABELS

    lines = []
    for name, e in evaluation.estimators.items():
        if e.run is None:
            continue
        for kind, n in e.run.innovation_noise.items():

            def std(v: float | None, spec: str) -> str:
                return "-" if v is None else format(v, spec)

            lines.append(
                f"noise from innovations: {LABELS.get(name, name)}, {kind} ({n['matches']} "
                f"matches): range σ {std(n['range_std_m'], '.4f')} m (configured "
                f"{n['configured_range_std_m']:.4f}), bearing σ "
                f"{std(n['bearing_std_rad'], '.4f')} rad (configured "
                f"{n['configured_bearing_std_rad']:.4f})"
            )
    return lines



def write_robot_summary(
    evaluations: list[tuple[int | None, Evaluation]],
    where: Path,
    datasets: list[str] | None = None,
) -> None:
    """The per-robot table of a ``--robot all`` run, printed and written (atomically) as
    ``summary.md`` and ``summary.json`` in ``where``; with ``datasets`` (the dataset of each
    evaluation) a dataset column, and the summary over robots per dataset and overall."""
    import json

    rows: list[dict[str, Any]] = []
    names = datasets if datasets is not None else [None] * len(evaluations)
    for dataset, (robot, evaluation) in zip(names, evaluations, strict=True):
        for name, e in evaluation.metrics()["estimators"].items():
            if e["error"] == "not run":
                continue
            rows.append(
                {
                    **({"dataset": dataset} if datasets is not None else {}),
                    "robot": robot,
                    "estimator": name,
                    "ate_rmse_m": e["ate_rmse_m"],
                    "final_position_error_m": e["final_position_error_m"],
                    "landmarks_estimated": e["landmarks"]["estimated"],
                    "landmark_rmse_m": e["landmarks"]["rmse_m"],
                    "nees_mean": e["nees_mean"],
                    "nees_median": e["nees_median"],
                    "right_percent": _percent(e),
                    "runtime_s": e["runtime_s"],
                    "episodes": len(e["episodes"]) if "episodes" in e else None,
                    "error": e["error"],
                }
            )

    def f(v: Any, spec: str) -> str:
        return "—" if v is None else format(v, spec)

    lead = "| dataset " if datasets is not None else ""
    lines = [
        f"{lead}| robot | estimator | ATE RMSE [m] | final position [m] | landmarks "
        "| landmark RMSE [m] | NEES mean | NEES median | right % | episodes | runtime [s] |",
        "|---" * (11 + (datasets is not None)) + "|",
    ]
    for r in rows:
        first = f"| {r['dataset']} " if datasets is not None else ""
        lines.append(
            f"{first}| {r['robot']} | {r['estimator']} | {f(r['ate_rmse_m'], '.3f')} "
            f"| {f(r['final_position_error_m'], '.3f')} | {f(r['landmarks_estimated'], 'd')} "
            f"| {f(r['landmark_rmse_m'], '.3f')} | {f(r['nees_mean'], '.2f')} "
            f"| {f(r['nees_median'], '.2f')} | {f(r['right_percent'], '.1f')} "
            f"| {f(r['episodes'], 'd')} | {f(r['runtime_s'], '.2f')} |"
        )
    if datasets is not None:
        for dataset in dict.fromkeys(datasets):
            mine = [r for r in rows if r["dataset"] == dataset]
            lines += ["", f"{dataset}:", *over_robots(mine)]
        lines += ["", "every dataset:"]
    lines += ["", *over_robots(rows)]
    table = "\n".join(lines) + "\n"
    print(table, end="")
    where.mkdir(parents=True, exist_ok=True)
    for name, text in (("summary.md", table), ("summary.json", json.dumps(rows, indent=1))):
        tmp = where / f".{name}.tmp"
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(where / name)
    print(f"summary: {(where / 'summary.md').resolve()}")


def over_robots(rows: list[dict[str, Any]]) -> list[str]:
    """The summary over robots per estimator (Markdown): the median and worst ATE, the range of
    the landmark counts and of the median NEES, the median and worst share of right
    assignments."""
    from statistics import median

    def finite(key: str, mine: list[dict[str, Any]]) -> list[float]:
        return [float(r[key]) for r in mine if r[key] is not None]

    def spread(values: list[float], spec: str) -> str:
        return f"{format(min(values), spec)}-{format(max(values), spec)}" if values else "—"

    out = [
        "| estimator | robots | ATE RMSE [m] median / worst | landmarks | NEES median "
        "| right % median / worst |",
        "|---|---|---|---|---|---|",
    ]
    for name in dict.fromkeys(r["estimator"] for r in rows):
        mine = [r for r in rows if r["estimator"] == name and r["error"] is None]
        if not mine:
            continue
        ate, right = finite("ate_rmse_m", mine), finite("right_percent", mine)
        ate_s = f"{median(ate):.3f} / {max(ate):.3f}" if ate else "—"
        right_s = f"{median(right):.1f} / {min(right):.1f}" if right else "—"
        counts = spread(finite("landmarks_estimated", mine), ".0f")
        nees = spread(finite("nees_median", mine), ".2f")
        out.append(f"| {name} | {len(mine)} | {ate_s} | {counts} | {nees} | {right_s} |")
    return out

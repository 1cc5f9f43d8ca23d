"""The three-way ablation on one recording: propagation only, + landmark updates, + landmark
and structural-compass updates, for the EKF and the graph (online and batch).

One simulated recording (a world, a seed) is passed through the front end twice, with the
corner and door-edge landmarks (:mod:`twinslam.frontend.corners`) and without and with the
structural compass (:class:`~twinslam.frontend.lines.StructuralCompass`); the dead reckoning of
either pass is *propagation only*: an EKF or a graph that never gets a measurement gives the
same mean and covariance.  The table (:class:`AblationRow`) gives per variant and estimator the
ATE, the final position error, the heading RMSE, the landmarks mapped against the true corners
and door edges (matched, duplicates, spurious, missed) and the *corner angles of the map*: at
every wall vertex whose two neighbours along the wall are mapped too, the angle the map makes
there minus the true one (90 or 270 degrees in a Manhattan building), its largest magnitude
and RMS.  Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005, sec. 10.2 (EKF SLAM), and the
structural compass of a Manhattan world (Coughlan & Yuille, ICCV 1999).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from twinslam.compare.config import RunConfig, SourceConfig, config_for
from twinslam.compare.evaluation import Evaluation, evaluate
from twinslam.compare.outcome import RunResult
from twinslam.compare.runner import run_config
from twinslam.ekf.linearisation import JacobianChoice
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.lines import CompassConfig
from twinslam.frontend.types import Estimate, FloatArray, Recording
from twinslam.sim.run import simulate
from twinslam.sim.scenario import LidarConfig, Scenario, load_scenario

Scanner = Literal["360", "sick180"]

#: The variants in the order of the table, with their labels.
VARIANTS: dict[str, str] = {
    "propagation": "propagation only",
    "landmarks": "+ landmark updates",
    "compass": "+ landmarks and compass",
}
#: The estimators of a landmark variant, with their labels.
ESTIMATORS: dict[str, str] = {"ekf": "EKF", "graph": "graph (iSAM2)", "graph_batch": "graph batch"}


def sick_lms200(range_max_m: float) -> LidarConfig:
    """A SICK LMS200-like scanner: 180 degrees ahead at 0.5 degree steps (361 beams), 5 Hz."""
    return LidarConfig(
        beams=361,
        angle_min_rad=-0.5 * math.pi,
        angle_increment_rad=math.radians(0.5),
        range_min_m=0.1,
        range_max_m=range_max_m,
        rate_hz=5.0,
    )


def ablation_scenario(world: str, scanner: Scanner) -> Scenario:
    """The world's scenario with the scanner asked for (``360``: the world's own)."""
    scenario = load_scenario(world)
    if scanner == "sick180":
        scenario = replace(scenario, lidar=sick_lms200(scenario.lidar.range_max_m))
    return scenario


@dataclass(frozen=True)
class AblationRow:
    """One line of the table (module docstring); ``None`` where a figure cannot be known."""

    variant: str
    estimator: str
    ate_m: float | None
    final_error_m: float | None
    heading_rmse_rad: float | None
    mapped: int
    true: int
    matched: int
    duplicates: int
    spurious: int
    missed: int
    corner_angle_max_deg: float | None
    corner_angle_rms_deg: float | None
    corner_angles: int


@dataclass(frozen=True)
class Ablation:
    """The passes, their evaluations and the table of one ablation."""

    world: str
    seed: int
    scanner: Scanner
    recording: Recording
    configs: Mapping[str, RunConfig]
    runs: Mapping[str, RunResult]
    evaluations: Mapping[str, Evaluation]
    rows: tuple[AblationRow, ...]
    rings: tuple[FloatArray, ...]
    scenario: Scenario


def variant_configs(
    source: SourceConfig, seed: int, ekf_jacobians: JacobianChoice = "current"
) -> dict[str, RunConfig]:
    """The run configuration of each landmark variant: corners and door edges, Mahalanobis
    gating, odometry + EKF (its Jacobians ``ekf_jacobians``, :class:`EkfConfig`) + graph with
    its batch solution; the compass referenced to the simulator's map axes."""
    base = config_for(
        source,
        sensor="corners",
        association={"policy": "mahalanobis"},
        seed=seed,
        ekf={"jacobians": ekf_jacobians},
    )
    return {
        "landmarks": base,
        "compass": replace(base, compass=CompassConfig(reference_rad=0.0)),
    }


def run_ablation(
    world: str,
    seed: int,
    *,
    scanner: Scanner = "360",
    duration_s: float | None = None,
    source_world: str | None = None,
    ekf_jacobians: JacobianChoice = "current",
    progress: bool | None = None,
) -> Ablation:
    """Simulate ``world`` once and run every variant on that recording.

    ``source_world`` is what the saved configurations name as their source (a scenario file
    written beside the results when the scanner is not the world's own); ``ekf_jacobians``
    chooses the EKF's linearisation (:class:`~twinslam.ekf.config.EkfConfig`)."""
    scenario = ablation_scenario(world, scanner)
    recording = simulate(scenario, seed, duration_s=duration_s)
    source = SourceConfig(world=source_world or world, duration_s=duration_s)
    configs = variant_configs(source, seed, ekf_jacobians)
    runs = {name: run_config(cfg, recording=recording, progress=progress)
            for name, cfg in configs.items()}
    evaluations = {name: evaluate(run, configs[name].metrics)
                   for name, run in runs.items()}
    rings = tuple(scenario.world.walls.polygons()) or (_arena_ring(scenario),)
    rows = _table(evaluations, rings)
    return Ablation(
        world, seed, scanner, recording, configs, runs, evaluations, rows, rings, scenario
    )


def _arena_ring(scenario: Scenario) -> FloatArray:
    x0, x1, y0, y1 = scenario.world.arena.bounds
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _table(evaluations: Mapping[str, Evaluation], rings: tuple[FloatArray, ...]
           ) -> tuple[AblationRow, ...]:
    rows = [_row("propagation", "odometry", evaluations["landmarks"], rings)]
    for variant in ("landmarks", "compass"):
        rows += [_row(variant, name, evaluations[variant], rings) for name in ESTIMATORS]
    return tuple(rows)


def _row(variant: str, name: str, evaluation: Evaluation, rings: tuple[FloatArray, ...]
         ) -> AblationRow:
    e = evaluation.estimators.get(name)
    t = e.trajectory if e is not None else None
    m = e.map if e is not None else None
    final = e.run.final if e is not None and e.run is not None else None
    truth = evaluation.run.scored_truth
    heading = None
    if t is not None and len(t.error_xyt):
        heading = float(np.sqrt(np.mean(np.square(t.error_xyt[:, 2]))))
    angles = (
        corner_angle_errors_deg(final, m.pairs, truth, rings)
        if final is not None and m is not None and truth is not None
        else np.zeros(0)
    )
    return AblationRow(
        variant=variant,
        estimator=name,
        ate_m=t.ate_rmse_m if t is not None else None,
        final_error_m=t.final_position_error_m if t is not None else None,
        heading_rmse_rad=heading,
        mapped=m.estimated if m is not None else 0,
        true=m.true if m is not None else (len(truth.ids) if truth is not None else 0),
        matched=m.matched if m is not None else 0,
        duplicates=m.duplicates if m is not None else 0,
        spurious=m.spurious if m is not None else 0,
        missed=m.missed if m is not None else (len(truth.ids) if truth is not None else 0),
        corner_angle_max_deg=float(np.max(np.abs(angles))) if len(angles) else None,
        corner_angle_rms_deg=float(np.sqrt(np.mean(angles**2))) if len(angles) else None,
        corner_angles=len(angles),
    )


def corner_angle_errors_deg(
    estimate: Estimate,
    pairs: tuple[tuple[int, int], ...],
    truth: TrueLandmarks,
    rings: tuple[FloatArray, ...],
) -> FloatArray:
    """At every ring vertex mapped together with its two neighbours along the ring, the map's
    angle ``angle(m_prev - m_v, m_next - m_v)`` minus the true one, wrapped, in degrees."""
    mapped_at: dict[int, FloatArray] = {}
    for i, j in pairs:
        mapped_at[j] = estimate.landmarks[i]
    out: list[float] = []
    for ring in rings:
        idx = [_true_index(truth, v) for v in ring]
        k = len(ring)
        for v in range(k):
            a, b, c = idx[v - 1], idx[v], idx[(v + 1) % k]
            if a is None or b is None or c is None:
                continue
            if a not in mapped_at or b not in mapped_at or c not in mapped_at:
                continue
            true = _angle(ring[v - 1] - ring[v], ring[(v + 1) % k] - ring[v])
            got = _angle(mapped_at[a] - mapped_at[b], mapped_at[c] - mapped_at[b])
            out.append(math.degrees(math.remainder(got - true, 2.0 * math.pi)))
    return np.array(out, dtype=np.float64)


def _true_index(truth: TrueLandmarks, vertex: FloatArray) -> int | None:
    d = np.hypot(*(truth.positions - vertex).T)
    return int(np.argmin(d)) if len(d) and float(np.min(d)) < 1e-9 else None


def _angle(u: FloatArray, v: FloatArray) -> float:
    """The angle from ``u`` to ``v`` counter-clockwise, in ``[0, 2 pi)``."""
    return math.atan2(float(u[0] * v[1] - u[1] * v[0]), float(u @ v)) % (2.0 * math.pi)


def table_dict(ablation: Ablation) -> dict[str, object]:
    """The table as JSON-ready data (``ablation.json``)."""
    return {
        "world": ablation.world,
        "seed": ablation.seed,
        "scanner": ablation.scanner,
        "variants": dict(VARIANTS),
        "rows": [vars(r) for r in ablation.rows],
    }

"""Reader of the UTIAS Multi-Robot Cooperative Localization and Mapping (MR.CLAM) dataset.

Leung, Halpern, Barfoot, Liu: "The UTIAS Multi-Robot Cooperative Localization and Mapping
Dataset", IJRR 30(8), 2011.  One dataset folder holds, per robot ``N``:

``RobotN_Odometry.dat``     time [s], forward velocity v [m/s], angular velocity w [rad/s]
``RobotN_Measurement.dat``  time [s], barcode #, range [m], bearing [rad] (body frame)
``RobotN_Groundtruth.dat``  time [s], x [m], y [m], theta [rad] (Vicon, world frame; optional:
                            Datasets 1, 2 and 4 publish none)

and, shared by all robots, ``Landmark_Groundtruth.dat`` (subject #, x, y, x std, y std) and
``Barcodes.dat`` (subject #, barcode #).  Subjects 1..5 are the robots, the subjects listed in
``Landmark_Groundtruth.dat`` (6..20) are the landmarks.

:func:`read_mrclam` turns one robot's files into a :class:`Recording`:

- ``VelocitySample(stamp, v, w)`` per odometry line; each command holds until the next, so
  logging gaps (up to ~1 s in Dataset 6) are bridged by holding the last command;
- ``LandmarkSample`` per camera frame (measurements at most ``FRAME_TOLERANCE_NS`` after the
  one before), with the barcodes mapped to landmark *subject numbers*
  (the ids); measurements of other robots and of barcodes that map to no landmark are skipped and
  counted in ``metadata["counts"]``;
- ``TruthSample`` per Vicon line;
- ``true_landmarks``: the landmark subjects and positions (radii unknown: NaN);
- ``initial_pose``: the first ground-truth pose.  The recording starts at the first ground-truth
  stamp; samples before it are dropped (the odometry command in force then is carried to that
  stamp).  Without ground truth the run starts with the first odometry command, at the
  origin.  ``metadata["truth_span_ns"]`` is the span over which the run is to be evaluated
  (ground truth may stop before the odometry does).

Times stay absolute (the files' Unix times), as integer nanoseconds: the files resolve 1 ms, so a
time is rounded to the microsecond in float64 (exact at this magnitude) and then scaled to ns.

:class:`MrclamSource` is the source adapter: it loads a robot and recommends a run-configuration
overlay (``mrclam.yaml`` beside this module, :func:`recommended_parameters`): the camera's
systematic range error and the odometry latency (``conditioning``, applied by
:func:`twinslam.frontend.conditioning.prepare`), the fitted noise models, the start prior, the
association gates (known association gated against misread barcodes) and careful rules, and the
back-end options.  All of them are ordinary options of the run configuration, saved with a run.

Every data line is checked: a missing or extra column, text in a number field, a non-finite
number, a non-integer id, or a time going backwards raises one :class:`SourceError` naming the
file, the line number and what was wrong.  Parsing is done by ``numpy.loadtxt``; only when it
refuses a file is the file scanned line by line (hand-written, to name the offending line, which
``loadtxt`` reports only as a row index of its input).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.resources import as_file, files
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from twinslam.frontend.config import load_parameters
from twinslam.frontend.errors import SourceError
from twinslam.frontend.landmarks import TrueLandmarks
from twinslam.frontend.robot_description import RobotDescription
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import (
    FloatArray,
    IntArray,
    LandmarkSample,
    Recording,
    Sample,
    TruthSample,
    VelocitySample,
)

log = logging.getLogger(__name__)

#: Subjects 1..5 of every MR.CLAM dataset are the robots themselves.
ROBOT_SUBJECTS = frozenset(range(1, 6))

#: A gap between two ground-truth samples longer than this is reported (and skipped by metrics).
TRUTH_GAP_S = 0.5

#: The iRobot Create: 258 mm between the drive wheels, ~340 mm body diameter.  The camera's
#: measurements are given in the robot's body frame, so the sensor mount is the identity.  The
#: wheel radius and encoder resolution are not used (the dataset logs velocities, not ticks).
CREATE_ROBOT = RobotDescription(
    track_width_m=0.258, collision_radius_m=0.17, lidar_mount=Pose2.identity()
)

_ODOMETRY = ("time [s]", "forward velocity [m/s]", "angular velocity [rad/s]")
_MEASUREMENT = ("time [s]", "barcode #", "range [m]", "bearing [rad]")
_GROUNDTRUTH = ("time [s]", "x [m]", "y [m]", "orientation [rad]")
_LANDMARKS = ("subject #", "x [m]", "y [m]", "x std-dev [m]", "y std-dev [m]")
_BARCODES = ("subject #", "barcode #")

_REQUIRED_KINDS = ("Odometry", "Measurement")
_ROBOT_FILE = re.compile(r"^Robot(\d+)_(?:Odometry|Measurement|Groundtruth)\.dat$")


@dataclass(frozen=True, slots=True)
class _Table:
    """A parsed data file: ``values (n, k)`` and the 1-based file line of each row."""

    path: Path
    values: FloatArray
    lines: IntArray

    def line_of(self, row: int) -> int:
        return int(self.lines[row])


#: Measurements this close to the one before belong to the same camera frame: in Dataset 6 the
#: detections of one image are logged 0-3 ms apart and images at least 149 ms apart, so a frame
#: is one LandmarkSample (one-to-one association, the joint tests and the side-by-side rule need
#: it), stamped at its first detection.
FRAME_TOLERANCE_NS = 20_000_000


def _stamps_ns(t_s: FloatArray) -> IntArray:
    """Unix times [s] (1 ms resolution) to integer ns, via exact microseconds."""
    us = np.round(t_s * 1e6).astype(np.int64)
    out: IntArray = us * 1000
    return out


def _diagnose(path: Path, rows: Sequence[str], lines: Sequence[int], names: Sequence[str]) -> None:
    """Find the first row that is not ``len(names)`` numbers and raise a SourceError naming it."""
    for text, line in zip(rows, lines, strict=True):
        tokens = text.split()
        if len(tokens) < len(names):
            missing = ", ".join(repr(n) for n in names[len(tokens) :])
            raise SourceError(
                f"{path}: line {line}: missing column {missing} "
                f"(found {len(tokens)} of {len(names)} columns)"
            )
        if len(tokens) > len(names):
            raise SourceError(
                f"{path}: line {line}: {len(tokens)} columns, expected {len(names)} "
                f"({', '.join(names)})"
            )
        for token, name in zip(tokens, names, strict=True):
            try:
                float(token)
            except ValueError:
                raise SourceError(
                    f"{path}: line {line}: {token!r} in number field {name!r} is not a number"
                ) from None


def _read_table(
    path: Path,
    names: Sequence[str],
    *,
    integer_columns: Sequence[int] = (),
    monotonic_column: int | None = None,
) -> _Table:
    """Parse a whitespace-separated numeric file whose comment lines start with ``#``."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SourceError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SourceError(f"{path}: cannot read ({exc})") from exc
    rows: list[str] = []
    lines: list[int] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if stripped and not stripped.startswith("#"):
            rows.append(stripped)
            lines.append(number)
    if not rows:
        raise SourceError(f"{path}: no data lines")
    try:
        values = np.loadtxt(rows, dtype=np.float64, ndmin=2, comments=None)
    except ValueError as exc:
        _diagnose(path, rows, lines, names)
        raise SourceError(f"{path}: cannot parse ({exc})") from exc
    if values.shape[1] != len(names):
        _diagnose(path, rows, lines, names)
        raise SourceError(f"{path}: {values.shape[1]} columns, expected {len(names)}")
    table = _Table(path, values, np.asarray(lines, dtype=np.int64))
    finite = np.isfinite(values)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise SourceError(
            f"{path}: line {table.line_of(int(row))}: {names[col]!r} is {float(values[row, col])}, "
            "expected a finite number"
        )
    for col in integer_columns:
        bad = np.flatnonzero(values[:, col] != np.round(values[:, col]))
        if bad.size:
            row = int(bad[0])
            raise SourceError(
                f"{path}: line {table.line_of(row)}: {names[col]!r} is {float(values[row, col])}, "
                "expected an integer"
            )
    if monotonic_column is not None:
        t = values[:, monotonic_column]
        back = np.flatnonzero(np.diff(t) < 0)
        if back.size:
            row = int(back[0]) + 1
            raise SourceError(
                f"{path}: line {table.line_of(row)}: time goes backwards "
                f"({t[row]:.3f} s after {t[row - 1]:.3f} s on line {table.line_of(row - 1)})"
            )
    return table


def _robot_path(directory: Path, robot: int, kind: str) -> Path:
    return directory / f"Robot{robot}_{kind}.dat"


def mrclam_robots(directory: Path | str) -> list[int]:
    """The robot numbers of ``directory``: every robot with any ``RobotN_*.dat`` file, each of
    which must have its odometry and measurement files, or a SourceError names the file that is
    missing (a robot is never dropped silently); ground truth is optional (Datasets 1, 2 and 4
    have none)."""
    d = Path(directory)
    if not d.is_dir():
        raise SourceError(f"{d}: not a directory (expected an MR.CLAM dataset folder)")
    robots = sorted(
        {int(m.group(1)) for entry in d.iterdir() if (m := _ROBOT_FILE.match(entry.name))}
    )
    if not robots:
        raise SourceError(f"{d}: no RobotN_Odometry.dat / RobotN_Measurement.dat files")
    for n in robots:
        for kind in _REQUIRED_KINDS:
            path = _robot_path(d, n, kind)
            if not path.is_file():
                raise SourceError(f"{path}: no such file (robot {n} has other files)")
    return robots


def read_barcodes(directory: Path | str) -> dict[int, int]:
    """``Barcodes.dat`` as a mapping barcode -> subject."""
    table = _read_table(Path(directory) / "Barcodes.dat", _BARCODES, integer_columns=(0, 1))
    mapping: dict[int, int] = {}
    for row, (subject, barcode) in enumerate(table.values.astype(np.int64)):
        if int(barcode) in mapping:
            raise SourceError(
                f"{table.path}: line {table.line_of(row)}: barcode {barcode} given twice"
            )
        mapping[int(barcode)] = int(subject)
    return mapping


def read_landmarks(directory: Path | str) -> TrueLandmarks:
    """``Landmark_Groundtruth.dat``: subject ids and positions; radii unknown (NaN)."""
    table = _read_table(
        Path(directory) / "Landmark_Groundtruth.dat", _LANDMARKS, integer_columns=(0,)
    )
    ids = table.values[:, 0].astype(np.int64)
    _, first, counts = np.unique(ids, return_index=True, return_counts=True)
    if (counts > 1).any():
        row = int(np.flatnonzero(ids == ids[first[counts > 1][0]])[1])
        raise SourceError(f"{table.path}: line {table.line_of(row)}: subject {ids[row]} repeated")
    positions = np.ascontiguousarray(table.values[:, 1:3])
    return TrueLandmarks(ids, positions, np.full(len(ids), np.nan))


def _truth_gaps(t_ns: IntArray) -> list[tuple[int, int]]:
    gap = np.flatnonzero(np.diff(t_ns) > TRUTH_GAP_S * 1e9)
    return [(int(t_ns[i]), int(t_ns[i + 1])) for i in gap]


def read_mrclam(directory: Path | str, robot: int) -> Recording:
    """One robot of an MR.CLAM dataset as a :class:`Recording` (see the module docstring)."""
    d = Path(directory)
    if not d.is_dir():
        raise SourceError(f"{d}: not a directory (expected an MR.CLAM dataset folder)")
    barcodes = read_barcodes(d)
    landmarks = read_landmarks(d)
    landmark_subjects = {int(i) for i in landmarks.ids}

    odo = _read_table(_robot_path(d, robot, "Odometry"), _ODOMETRY, monotonic_column=0)
    meas = _read_table(
        _robot_path(d, robot, "Measurement"),
        _MEASUREMENT,
        integer_columns=(1,),
        monotonic_column=0,
    )
    gt_path = _robot_path(d, robot, "Groundtruth")
    gt = _read_table(gt_path, _GROUNDTRUTH, monotonic_column=0) if gt_path.is_file() else None
    odo_ns = _stamps_ns(odo.values[:, 0])

    samples: list[tuple[int, int, Sample]] = []  # (stamp, kind order, sample)
    if gt is not None:
        gt_ns = _stamps_ns(gt.values[:, 0])
        start_ns, end_ns = int(gt_ns[0]), int(gt_ns[-1])
        for stamp, (x, y, th) in zip(gt_ns.tolist(), gt.values[:, 1:4].tolist(), strict=True):
            samples.append((stamp, 2, TruthSample(stamp, Pose2(x, y, th))))
    else:  # no Vicon: the run starts with the first command, at the origin
        gt_ns = np.zeros(0, dtype=np.int64)
        start_ns, end_ns = int(odo_ns[0]), int(odo_ns[-1])

    # --- odometry: commands before the truth start are dropped, the one in force is carried
    first = int(np.searchsorted(odo_ns, start_ns, side="left"))
    odo_dropped = first
    odo_lines = odo.lines[first:]
    if first > 0 and (first == len(odo_ns) or odo_ns[first] > start_ns):
        v, w = odo.values[first - 1, 1:3]
        samples.append((start_ns, 0, VelocitySample(start_ns, float(v), float(w))))
        odo_lines = odo.lines[first - 1 :]
    for stamp, (v, w) in zip(
        odo_ns[first:].tolist(), odo.values[first:, 1:3].tolist(), strict=True
    ):
        samples.append((stamp, 0, VelocitySample(stamp, v, w)))
    odo_gaps = np.diff(odo_ns[first:]) if len(odo_ns) - first > 1 else np.zeros(0, np.int64)

    # --- measurements: barcode -> subject; robots and unknown barcodes skipped
    meas_ns = _stamps_ns(meas.values[:, 0])
    codes = meas.values[:, 1].astype(np.int64)
    subjects = np.array([barcodes.get(int(c), -1) for c in codes], dtype=np.int64)
    is_robot = np.isin(subjects, list(ROBOT_SUBJECTS))
    is_landmark = np.isin(subjects, list(landmark_subjects))
    before = meas_ns < start_ns
    keep = is_landmark & ~before
    unknown_codes = sorted({int(c) for c in codes[~is_robot & ~is_landmark]})
    kept_idx = np.flatnonzero(keep)
    # one camera frame's detections are logged up to a few ms apart: one sample per frame
    gaps = np.diff(meas_ns[kept_idx])
    groups = np.split(kept_idx, np.flatnonzero(gaps > FRAME_TOLERANCE_NS) + 1)
    n_landmark_samples = 0
    meas_lines: list[int] = []
    for g in groups:
        if g.size == 0:
            continue
        meas_lines.append(meas.line_of(int(g[0])))
        stamp = int(meas_ns[g[0]])
        sample = LandmarkSample(
            stamp,
            subjects[g].copy(),
            np.ascontiguousarray(meas.values[g, 2]),
            np.ascontiguousarray(meas.values[g, 3]),
        )
        samples.append((stamp, 1, sample))
        n_landmark_samples += 1

    samples.sort(key=lambda item: (item[0], item[1]))

    counts: dict[str, int] = {
        "odometry_lines": len(odo_ns),
        "odometry_before_truth": odo_dropped,
        "velocity_samples": sum(1 for s in samples if isinstance(s[2], VelocitySample)),
        "measurement_lines": len(meas_ns),
        "measurements_of_robots": int(is_robot.sum()),
        "measurements_of_unknown_barcodes": int((~is_robot & ~is_landmark).sum()),
        "measurements_before_truth": int((before & is_landmark).sum()),
        "landmark_measurements": int(keep.sum()),
        "landmark_samples": n_landmark_samples,
        "truth_samples": len(gt_ns),
    }
    warnings: list[str] = []
    if gt is None:
        warnings.append(
            f"no {gt_path.name}: the run starts at the origin; the map is scored after a "
            "rigid 2-D fit to the landmark truth and the trajectory is not scored"
        )
    truth_gaps = _truth_gaps(gt_ns)
    if truth_gaps:
        longest = max(b - a for a, b in truth_gaps) / 1e9
        warnings.append(
            f"ground truth has {len(truth_gaps)} gap(s) longer than {TRUTH_GAP_S} s "
            f"(longest {longest:.2f} s); metrics skip them"
        )
    odo_end = int(odo_ns[-1])
    if gt is not None and odo_end > end_ns:
        warnings.append(
            f"odometry goes on {(odo_end - end_ns) / 1e9:.1f} s past the end of the ground truth; "
            "evaluate over truth_span_ns only"
        )
    max_gap_s = float(odo_gaps.max()) / 1e9 if odo_gaps.size else 0.0
    if max_gap_s > 0.1:
        warnings.append(
            f"odometry logging gaps up to {max_gap_s:.2f} s "
            f"({int((odo_gaps > 1e8).sum())} over 0.1 s): the last command is held"
        )
    if unknown_codes:
        warnings.append(
            f"{counts['measurements_of_unknown_barcodes']} measurement(s) of barcodes that map to "
            f"no landmark skipped: {', '.join(map(str, unknown_codes))}"
        )
    if counts["measurements_of_robots"]:
        n_robots = counts["measurements_of_robots"]
        warnings.append(f"{n_robots} measurement(s) of other robots skipped")
    for w in warnings:
        log.info("%s robot %d: %s", d.name, robot, w)

    metadata: dict[str, Any] = {
        "dataset": d.name,
        "directory": str(d),
        "robot": robot,
        "truth_span_ns": (start_ns, end_ns) if gt is not None else None,
        "truth_gaps_ns": truth_gaps,
        "odometry_max_gap_s": max_gap_s,
        "unknown_barcodes": unknown_codes,
        "counts": counts,
        "warnings": warnings,
        # the file and line of each sample, in the order of ``Recording.of_type``
        "origins": {
            "VelocitySample": (str(odo.path), tuple(odo_lines.tolist())),
            "LandmarkSample": (str(meas.path), tuple(meas_lines)),
            **({"TruthSample": (str(gt.path), tuple(gt.lines.tolist()))} if gt else {}),
        },
    }
    x0, y0, th0 = gt.values[0, 1:4] if gt is not None else (0.0, 0.0, 0.0)
    return Recording(
        name=f"{d.name}-robot{robot}",
        robot=CREATE_ROBOT,
        samples=tuple(s for _, _, s in samples),
        initial_pose=Pose2(float(x0), float(y0), float(th0)),
        true_landmarks=landmarks,
        metadata=metadata,
    )


# --------------------------------------------------------------------------------------------
# the source adapter
# --------------------------------------------------------------------------------------------

#: The run-configuration overlay recommended for MR.CLAM, shipped beside this module.
RECOMMENDED_FILE = "mrclam.yaml"


def recommended_parameters() -> dict[str, Any]:
    """The run-configuration overlay this source recommends (``mrclam.yaml`` beside this module,
    node ``twinslam``, in the run configuration's own layout): the camera's range correction and
    window and the odometry latency (``conditioning``), the fitted motion and measurement noise
    (``noise``), the start prior (``initial_std``), the association gates and careful rules
    (``association``) and the back-end options (``ekf``, ``graph``, ``keyframes``).  Every value
    is an ordinary option: a run's saved ``config.yaml`` holds them all."""
    with as_file(files(__package__) / RECOMMENDED_FILE) as path:
        return load_parameters(path, "twinslam")


@dataclass(frozen=True, slots=True)
class MrclamSource:
    """One robot of an MR.CLAM dataset folder as a data source."""

    directory: str
    robot: int
    duration_s: float | None = None

    #: the map frame's wall directions are not known to this source
    compass_reference_rad: ClassVar[float | None] = None

    @staticmethod
    def recommended() -> dict[str, Any]:
        return recommended_parameters()

    def load(self) -> Recording:
        return read_mrclam(self.directory, self.robot).first(self.duration_s)

    @property
    def run_name(self) -> str:
        return f"{Path(self.directory).name}-robot{self.robot}"

    @property
    def description(self) -> str:
        return f"MR.CLAM {self.directory} robot {self.robot}"

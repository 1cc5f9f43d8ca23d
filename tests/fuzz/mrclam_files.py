"""A small MR.CLAM dataset folder written from a known motion, to damage and read back.

One or two robots drive a circle of radius 1 m at 0.1 m/s among five landmarks for
``duration_s`` seconds; odometry at 20 Hz, camera frames at 4 Hz with the landmarks within 3 m
in front, ground truth at 50 Hz.  The files follow the dataset's layout and number formats
(Leung et al., IJRR 2011), so the reader sees what it sees in the real folders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HEADER = "# synthetic MR.CLAM-format data for the tests\n# Time [s] ...\n"
T0 = 1_248_444_000.0  # a Unix time of the dataset's era

#: landmark subject -> (x, y); barcodes are subject + 50
LANDMARKS = {6: (0.0, 0.0), 7: (1.8, 0.2), 8: (-1.7, 0.4), 9: (0.3, 1.9), 10: (-0.2, -1.8)}
ROBOT_BARCODES = {1: 5, 2: 14}


@dataclass(frozen=True)
class Files:
    """The folder and the rows of each file (without the header), so that a test can damage
    one row and write the file again."""

    folder: Path
    rows: dict[str, list[str]]

    def write(self, name: str, rows: list[str] | None = None) -> Path:
        path = self.folder / name
        body = self.rows[name] if rows is None else rows
        path.write_text(HEADER + "".join(r + "\n" for r in body), encoding="utf-8")
        return path


def _robot_rows(robot: int, duration_s: float) -> dict[str, list[str]]:
    v, w = 0.1, 0.1  # a circle of radius 1 m about (0, 0) ... started at (1, 0) heading +y
    phase = 0.5 * (robot - 1)
    t_odo = np.arange(0.0, duration_s, 0.05)
    odometry = [f"{T0 + t:.3f} {v:.3f} {w:.3f}" for t in t_odo]
    t_gt = np.arange(0.0, duration_s, 0.02)

    def pose(t: float) -> tuple[float, float, float]:
        a = phase + w * t
        return math.cos(a), math.sin(a), a + math.pi / 2

    truth = [f"{T0 + t:.3f} {x:.5f} {y:.5f} {th:.5f}" for t in t_gt for x, y, th in [pose(t)]]
    rng = np.random.default_rng(robot)
    measurements = []
    for t in np.arange(0.25, duration_s, 0.25):
        x, y, th = pose(float(t))
        for subject, (lx, ly) in LANDMARKS.items():
            r = math.hypot(lx - x, ly - y)
            b = math.atan2(ly - y, lx - x) - th
            b = math.atan2(math.sin(b), math.cos(b))
            if r < 3.0 and abs(b) < 0.8:
                rr, bb = r + rng.normal(0, 0.02), b + rng.normal(0, 0.01)
                measurements.append(f"{T0 + t:.3f} {subject + 50} {rr:.3f} {bb:.3f}")
    return {
        f"Robot{robot}_Odometry.dat": odometry,
        f"Robot{robot}_Measurement.dat": measurements,
        f"Robot{robot}_Groundtruth.dat": truth,
    }


def write_dataset(folder: Path, *, robots: int = 1, duration_s: float = 30.0) -> Files:
    """Write a valid dataset into ``folder`` (created) and return its rows."""
    folder.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list[str]] = {
        "Barcodes.dat": [f"{s} {c}" for s, c in ROBOT_BARCODES.items()]
        + [f"{s} {s + 50}" for s in LANDMARKS],
        "Landmark_Groundtruth.dat": [
            f"{s} {x:.5f} {y:.5f} 0.0001 0.0001" for s, (x, y) in LANDMARKS.items()
        ],
    }
    for robot in range(1, robots + 1):
        rows.update(_robot_rows(robot, duration_s))
    files = Files(folder, rows)
    for name in rows:
        files.write(name)
    return files

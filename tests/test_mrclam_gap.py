"""bench/mrclam_gap.py's recording filter (the passes themselves need the dataset: make slow
runs none of them; the script is run by hand)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from twinslam.frontend.types import LandmarkSample
from twinslam.sim.run import simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from mrclam_gap import restricted


def test_restricted_keeps_the_chosen_rows_and_drops_emptied_frames() -> None:
    rec = simulate("landmark_field", seed=1, duration_s=10.0)
    frames = rec.of_type(LandmarkSample)
    assert len(frames) > 5
    assert all(len(s.range_m) >= 2 for s in frames[:5])
    first = frames[0].stamp_ns
    # the first frame loses everything; the others keep their row 1 only
    out = restricted(rec, lambda stamp, i: stamp != first and i == 1)
    kept = out.of_type(LandmarkSample)
    assert [s.stamp_ns for s in kept] == [s.stamp_ns for s in frames[1:] if len(s.range_m) > 1]
    for s, orig in zip(kept, [f for f in frames[1:] if len(f.range_m) > 1], strict=True):
        assert s.ids is not None
        assert orig.ids is not None
        assert s.ids.tolist() == [int(orig.ids[1])]
        assert np.array_equal(s.range_m, orig.range_m[[1]])
        assert np.array_equal(s.bearing_rad, orig.bearing_rad[[1]])
    # every other sample is untouched
    others = [s for s in rec.samples if not isinstance(s, LandmarkSample)]
    assert [s for s in out.samples if not isinstance(s, LandmarkSample)] == others

"""Per-case figures: one heat map and one histogram per case with tips; mixed sizes skip the heat map."""

from __future__ import annotations

import numpy as np
from matplotlib.image import imread

from scopepilot.clinical.figures import write_case_figures
from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.statistics import pool


def test_one_file_pair_per_case_with_tips(tmp_path):
    frames = [(0, [(10.0, 10.0, 0)]), (1, [(300.0, 200.0, 0), (310.0, 210.0, 0)]), (2, [])]
    rec = TipRecords.from_frames("v", 320, 240, ["a"], frames)
    written = write_case_figures(pool([rec]), tmp_path)
    assert sorted(p.name for p in written) == sorted([
        "positions_cumulative.png", "distance_cumulative.png", "positions_1-instrument.png",
        "distance_1-instrument.png", "positions_2-instruments.png", "distance_2-instruments.png"])
    img = imread(tmp_path / "positions_1-instrument.png")
    assert img.ndim == 3 and img.shape[1] > img.shape[0]  # 320x240 image: landscape plot


def test_mixed_sizes_skip_heat_map(tmp_path):
    a = TipRecords.from_frames("a", 320, 240, ["a"], [(0, [(1.0, 1.0, 0)])])
    b = TipRecords.from_frames("b", 640, 480, ["a"], [(0, [(1.0, 1.0, 0)])])
    names = sorted(p.name for p in write_case_figures(pool([a, b]), tmp_path))
    assert names == ["distance_1-instrument.png", "distance_cumulative.png"]
    assert np.isfinite(imread(tmp_path / "distance_cumulative.png")).all()

"""Percentiles against numpy on generated data, and the split by instrument count."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.statistics import compute_table

CLASSES = ["forceps", "scissors", "suction"]

tip = st.tuples(st.floats(0, 640), st.floats(0, 480), st.integers(0, len(CLASSES) - 1))
frames_st = st.lists(st.lists(tip, min_size=0, max_size=5), min_size=1, max_size=40)


def _records(frames, name="v", w=640, h=480):
    return TipRecords.from_frames(name, w, h, CLASSES, list(enumerate(frames)))


@settings(max_examples=60, deadline=None)
@given(frames_st)
def test_table_matches_numpy_per_case_and_class(frames):
    table = compute_table([_records(frames)])
    centre, diag = np.array([320.0, 240.0]), math.hypot(320, 240)
    # independent flat lists: (distance, class, tips in frame)
    flat = [(math.hypot(u - 320, v - 240), CLASSES[c], len(f)) for f in frames for u, v, c in f]
    del centre
    expected_rows = 0
    for case, k in [("Cumulative case", None), ("One-instrument case", 1), ("Two-instruments case", 2),
                    ("Three-instruments case", 3), ("Four-instruments case", 4)]:
        in_case = [t for t in flat if k is None or t[2] == k]
        if not in_case:
            assert case not in table.cases()
            continue
        groups = {c: [d for d, cc, _ in in_case if cc == c] for c in CLASSES}
        groups["Total" if k is None else "Sub-total"] = [d for d, _, _ in in_case]
        for inst, ds in groups.items():
            if not ds:
                assert inst not in table.instruments(case)
                continue
            expected_rows += 2
            want = list(np.percentile(ds, [2, 25, 50, 75, 98])) + [np.mean(ds)]
            px = table.row(case, inst, "px")
            ratio = table.row(case, inst, "ratio")
            assert px.n == ratio.n == len(ds)
            np.testing.assert_allclose(px.values(), want, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(ratio.values(), np.array(want) / diag, rtol=1e-12, atol=1e-12)
    assert len(table.rows) == expected_rows


def test_split_by_instrument_count_puts_each_frame_in_its_case():
    # frame with 1 tip far away, frames with 2 tips at the centre, frame with 5 tips
    frames = [[(620.0, 240.0, 0)],
              [(320.0, 240.0, 0), (320.0, 240.0, 1)],
              [(320.0, 240.0, 2), (320.0, 240.0, 1)],
              [(330.0, 240.0, 0)] * 5,
              []]
    rec = _records(frames)
    assert rec.frames_by_count == {1: 1, 2: 2, 5: 1, 0: 1}
    t = compute_table([rec])
    assert t.cases() == ["Cumulative case", "One-instrument case", "Two-instruments case"]
    assert t.row("One-instrument case", "Sub-total", "px").values() == (300.0,) * 6
    assert t.row("Two-instruments case", "Sub-total", "px").values() == (0.0,) * 6
    assert t.row("Two-instruments case", "Sub-total", "px").n == 4
    assert t.instruments("Two-instruments case") == ["forceps", "scissors", "suction", "Sub-total"]
    total = t.row("Cumulative case", "Total", "px")
    assert total.n == 1 + 4 + 5  # >4 instruments: in the cumulative case only
    assert total.mean == pytest.approx((300 + 5 * 10) / 10)


def test_videos_of_different_sizes_use_their_own_half_diagonal():
    a = _records([[(0.0, 0.0, 0)]], "a", 640, 480)  # corner: ratio 1
    b = _records([[(960.0, 540.0, 0)]], "b", 1920, 1080)  # centre: ratio 0
    t = compute_table([a, b])
    assert t.width is None and t.height is None
    r = t.row("Cumulative case", "Total", "ratio")
    assert (r.p2, r.p98) == (pytest.approx(0.02), pytest.approx(0.98))
    assert r.mean == pytest.approx(0.5)

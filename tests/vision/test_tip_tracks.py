"""Tip tracks: a tip missed for a moment is held, and the tracking point stops jumping."""

import doctest

import numpy as np
import pytest

from scopepilot.vision import tip_tracks
from scopepilot.vision.tip_tracks import TipTrackConfig, TipTracks, greedy_match


def test_module_examples_hold():
    assert doctest.testmod(tip_tracks).failed == 0


def test_hold_and_merge_zero_are_the_seeds_per_frame_tips():
    rng = np.random.default_rng(3)
    tracks = TipTracks(TipTrackConfig(hold_s=0.0, merge_px=0.0))
    for k in range(50):
        uv = rng.uniform(0, 640, size=(rng.integers(0, 4), 2))
        out = tracks.update(k / 30, uv, np.ones(len(uv)))
        assert out.held == 0
        assert sorted(map(tuple, out.uv)) == sorted(map(tuple, uv))


def test_a_missed_tip_follows_the_common_motion_then_is_dropped():
    tracks = TipTracks(TipTrackConfig(hold_s=0.1))
    a, b = np.array([100.0, 100.0]), np.array([400.0, 300.0])
    pan = np.array([6.0, -4.0])  # px per frame, as a moving camera shifts every tip
    for k in (0, 1):
        tracks.update(k / 30, np.array([a + k * pan, b + k * pan]), np.array([0.9, 0.7]))
    for k in (2, 3, 4):  # b missed for 0.1 s: held where the pan takes it
        out = tracks.update(k / 30, np.array([a + k * pan]), np.array([0.9]))
        assert out.count == 2 and out.held == 1
        np.testing.assert_allclose(out.uv[1], b + k * pan)
        np.testing.assert_allclose(out.held_uv, [b + k * pan])
        assert out.confidence[1] == 0.7
    out = tracks.update(5 / 30, np.array([a + 5 * pan]), np.array([0.9]))
    assert out.count == 1 and out.held == 0


def test_a_fast_pan_keeps_the_tracks():
    """The camera speeds up to 70 px a frame, beyond the gate; the prediction by the last
    frame's common motion follows it, and a tip missed then is held where the pan takes it."""
    tracks = TipTracks(TipTrackConfig(hold_s=0.3, gate_px=20.0))
    tips = np.array([[100.0, 100.0], [200.0, 150.0]])
    offset = np.cumsum([[10.0 * k, 0.0] for k in range(8)], axis=0)  # 10 px/frame more each frame
    for k in range(6):
        out = tracks.update(k / 30, tips + offset[k], np.ones(2))
        assert out.count == 2 and out.held == 0
    for k in (6, 7):
        out = tracks.update(k / 30, tips[:1] + offset[k], np.ones(1))
        assert out.count == 2 and out.held == 1
        np.testing.assert_allclose(out.uv[1], tips[1] + offset[k])


def test_a_one_frame_false_detection_is_not_held():
    tracks = TipTracks(TipTrackConfig(hold_s=0.3))
    tip = np.array([[300.0, 200.0]])
    tracks.update(0.0, tip, np.ones(1))
    assert tracks.update(1 / 30, np.vstack([tip, [[50.0, 400.0]]]), np.ones(2)).count == 2
    out = tracks.update(2 / 30, tip, np.ones(1))
    assert out.count == 1 and out.held == 0


def test_nothing_found_means_nothing_held():
    tracks = TipTracks(TipTrackConfig(hold_s=0.3))
    for k in range(3):
        tracks.update(k / 30, np.array([[300.0, 200.0], [100.0, 100.0]]), np.ones(2))
    assert tracks.update(3 / 30, np.zeros((0, 2)), np.zeros(0)).count == 0
    assert tracks.update(4 / 30, np.array([[300.0, 200.0]]), np.ones(1)).count == 2  # back within hold_s


def test_a_held_tip_needs_a_continued_track_to_anchor_it():
    """Tips found, but none continues a track (a cut, a jump): nothing is held, the new tips start over."""
    tracks = TipTracks(TipTrackConfig(hold_s=0.3))
    for k in range(3):
        tracks.update(k / 30, np.array([[300.0, 200.0], [100.0, 100.0]]), np.ones(2))
    out = tracks.update(3 / 30, np.array([[600.0, 450.0]]), np.ones(1))
    assert out.count == 1 and out.held == 0
    np.testing.assert_allclose(out.found_uv, [[600.0, 450.0]])


def test_a_detection_continues_the_nearest_track_within_the_gate():
    tracks = TipTracks(TipTrackConfig(hold_s=1.0, gate_px=40.0))
    for t in (0.0, 0.05):
        tracks.update(t, np.array([[100.0, 100.0], [200.0, 100.0]]), np.ones(2))
    out = tracks.update(0.1, np.array([[130.0, 100.0], [500.0, 300.0]]), np.ones(2))
    # 130 continues the first (30 px), the second is held, 500 starts a track
    assert out.count == 3 and out.held == 1
    np.testing.assert_allclose(out.uv[0], [130.0, 100.0])
    np.testing.assert_allclose(out.uv[1], [500.0, 300.0])
    np.testing.assert_allclose(out.uv[2], [230.0, 100.0])  # moved with the only found tip's correction


def test_holding_removes_the_barycenter_jump_of_a_flickering_detection():
    """Three tips, the third missed every other frame: the seed's barycenter jumps by a third of
    the third tip's offset from the other two's mean each frame; with the hold it stays put."""
    tips = np.array([[200.0, 200.0], [260.0, 220.0], [380.0, 330.0]])
    paths = {}
    for hold in (0.0, 0.3):
        tracks = TipTracks(TipTrackConfig(hold_s=hold))
        centres = []
        for k in range(30):
            seen = tips if k < 2 or k % 2 == 0 else tips[:2]
            out = tracks.update(k / 30, seen, np.ones(len(seen)))
            centres.append(out.uv.mean(axis=0))
        paths[hold] = np.sum(np.linalg.norm(np.diff(centres, axis=0), axis=1))
    jump = np.linalg.norm(tips.mean(axis=0) - tips[:2].mean(axis=0))
    assert paths[0.0] == pytest.approx(27 * jump)
    assert paths[0.3] == pytest.approx(0.0, abs=1e-9)


def test_one_tip_found_twice_counts_once_and_leaves_no_ghost():
    """Two boxes on the blades of one open jaw give two tips 6 px apart; the more confident stays."""
    tracks = TipTracks(TipTrackConfig(hold_s=0.3, merge_px=15.0))
    twice = np.array([[300.0, 100.0], [294.0, 101.0], [100.0, 200.0]])
    for k in range(3):
        out = tracks.update(k / 30, twice, np.array([0.6, 0.8, 0.9]))
        assert out.count == 2
        np.testing.assert_allclose(out.uv[0], [294.0, 101.0])
    out = tracks.update(3 / 30, twice[[0, 2]], np.array([0.6, 0.9]))  # the other box only: same tip
    assert out.count == 2 and out.held == 0


def test_greedy_match_pairs_nearest_first_once_each():
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    b = np.array([[9.0, 0.0], [1.0, 0.0], [50.0, 0.0]])
    assert greedy_match(a, b, 5.0) == [(0, 1, 1.0), (1, 0, 1.0)]
    assert greedy_match(a, b[2:], 5.0) == []
    true = np.array([[100.0, 100.0], [200.0, 200.0]])  # as the vision loop scores true tips
    found = np.array([[203.0, 204.0], [400.0, 400.0], [101.0, 100.0]])
    assert greedy_match(true, found, 10.0) == [(0, 2, 1.0), (1, 0, 5.0)]


@pytest.mark.parametrize("uv, conf, t, message", [
    ([[1.0, np.nan]], [0.9], 1.0, "NaN"),
    ([[1.0, 2.0]], [0.9, 0.8], 1.0, "1 tips but 2 confidences"),
    ([[1.0, 2.0]], [0.9], -1.0, "before the last one"),
])
def test_bad_input_is_named(uv, conf, t, message):
    tracks = TipTracks()
    tracks.update(0.0, np.array([[5.0, 5.0]]), np.ones(1))
    with pytest.raises(ValueError, match=message):
        tracks.update(t, np.array(uv), np.array(conf))


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="tracks.hold_s"):
        TipTrackConfig(hold_s=-0.1)
    with pytest.raises(ValueError, match="tracks.gate_px"):
        TipTrackConfig(gate_px=0.0)
    with pytest.raises(ValueError, match="tracks.merge_px"):
        TipTrackConfig(merge_px=50.0, gate_px=40.0)
    with pytest.raises(ValueError, match="tracks.confirm_frames"):
        TipTrackConfig(confirm_frames=0)
    with pytest.raises(ValueError, match="tracks.confirm_frames: must be a whole number"):
        TipTrackConfig(confirm_frames=2.5)
    with pytest.raises(ValueError, match="tracks.gate_px: must be a number, got '40'"):
        TipTrackConfig(gate_px="40")  # a quoted YAML value

"""Bootstrap intervals of the detect-eval figures: their width against theory, blocks, pairing."""

import numpy as np
import pytest

from scopepilot.vision.bootstrap import (FIGURES, EvalFrames, block_indices, block_interval, difference_intervals,
                                         eval_intervals, figures, percentile_interval, resample_indices)
from scopepilot.vision.evaluation import FrameMatches, _match, metrics_of_frames
from scopepilot.vision.tip_metrics import FrameCounts, summed


def test_block_indices_are_runs_of_consecutive_frames():
    rng = np.random.default_rng(0)
    idx = block_indices(95, 10, rng)
    assert len(idx) == 95 and idx.min() >= 0 and idx.max() <= 94
    runs = idx[:90].reshape(9, 10)
    assert (np.diff(runs, axis=1) == 1).all()  # each block is 10 frames in a row
    assert (block_indices(5, 10, rng) == np.arange(5)).all()  # a block longer than the split is the split
    assert len(block_indices(0, 10, rng)) == 0


def test_same_seed_same_resamples():
    a, b = resample_indices(50, 20, 5, seed=3), resample_indices(50, 20, 5, seed=3)
    assert all((x == y).all() for x, y in zip(a, b))
    assert any((x != y).any() for x, y in zip(a, resample_indices(50, 20, 5, seed=4)))


def test_independent_frames_give_the_binomial_interval():
    # 400 independent frames, each a hit with p = 0.7: the 95 % interval is p̂ ± 1.96 √(p̂(1 − p̂)/n)
    hits = (np.random.default_rng(1).random(400) < 0.7).astype(float)
    p = hits.mean()
    iv = block_interval(lambda idx: hits[idx].mean(), len(hits), resamples=2000, block=1, seed=2)
    half = 1.96 * np.sqrt(p * (1 - p) / len(hits))
    assert iv.low == pytest.approx(p - half, abs=0.01) and iv.high == pytest.approx(p + half, abs=0.01)


def test_blocks_widen_the_interval_of_correlated_frames():
    # runs of 20 identical frames (a scene held for 20 s): 20 pieces of evidence, not 400
    runs = (np.random.default_rng(5).random(20) < 0.7).astype(float)
    hits = np.repeat(runs, 20)
    single = block_interval(lambda idx: hits[idx].mean(), len(hits), resamples=1000, block=1)
    blocked = block_interval(lambda idx: hits[idx].mean(), len(hits), resamples=1000, block=20)
    assert (blocked.high - blocked.low) > 3 * (single.high - single.low)
    # the binomial width of 20 independent runs, within 30 %
    p = runs.mean()
    assert blocked.high - blocked.low == pytest.approx(2 * 1.96 * np.sqrt(p * (1 - p) / 20), rel=0.3)


def test_nan_resamples_are_left_out_and_bad_settings_are_one_line():
    assert percentile_interval([np.nan, 0.5, 0.5]).as_list() == [0.5, 0.5]
    assert percentile_interval([np.nan]).as_list() == [None, None]
    with pytest.raises(ValueError, match="level must lie between 0 and 1"):
        percentile_interval([0.5], level=95)
    with pytest.raises(ValueError, match="resamples ≥ 1"):
        resample_indices(10, 0)


BOX = np.array([[10.0, 10.0, 50.0, 50.0]])
FALSE_BOX = np.array([[200.0, 200.0, 240.0, 240.0]])


def _matched(pred: np.ndarray, gt: np.ndarray, rng: np.random.Generator) -> FrameMatches:
    conf = rng.uniform(0.3, 0.9, len(pred))
    cls = np.zeros(len(pred), int)
    return FrameMatches(_match(pred, cls, conf, gt, np.zeros(len(gt), int)), conf, cls, np.zeros(len(gt), int))


def _frames(hit_boxes: np.ndarray, seed: int = 0) -> EvalFrames:
    """Frames of one box each: the detector finds frame i's box where ``hit_boxes[i]``, and one false box every frame.

    Class-agnostically it finds every box (a box it names wrongly is still found), so the two APs differ.
    """
    rng = np.random.default_rng(seed)
    matches, agnostic, counts = [], [], []
    for hit in hit_boxes:
        matches.append(_matched(np.vstack([BOX, FALSE_BOX]) if hit else FALSE_BOX, BOX, rng))
        agnostic.append(_matched(np.vstack([BOX, FALSE_BOX]), BOX, rng))
        counts.append(FrameCounts(boxes=1, tips=2 if hit else 1, boxes_with_tip=int(hit), tips_in_box=int(hit),
                                  fused_compared=True, fused_nearer=bool(hit)))
    return EvalFrames(matches, agnostic, counts)


def test_figures_are_those_of_the_whole_split():
    hits = np.random.default_rng(2).random(60) < 0.6
    frames = _frames(hits)
    f, tips = figures(frames), summed(frames.counts)
    assert f["mAP50"] == pytest.approx(metrics_of_frames(frames.matches).map50)
    assert f["class_agnostic_AP50"] == pytest.approx(metrics_of_frames(frames.agnostic).map50)
    assert f["class_agnostic_AP50"] > f["mAP50"] + 0.1  # the agnostic matches are scored, not the class-wise ones
    assert f["instrument_recall"] == pytest.approx(hits.mean()) == tips.instrument_recall
    assert f["false_tips_per_frame"] == pytest.approx(1.0)  # the false box of every frame
    iv = eval_intervals(frames, resamples=300)
    assert set(iv.intervals) == set(FIGURES)
    for k in FIGURES:
        assert iv[k].low <= f[k] + 1e-9 and f[k] <= iv[k].high + 1e-9, k
    assert iv["false_tips_per_frame"].as_list() == [1.0, 1.0]  # the same in every resample
    d = iv.as_dict()
    assert d["resamples"] == 300 and d["block_frames"] == 10 and d["level"] == 0.95


def test_paired_difference_is_narrower_than_either_interval():
    # model B finds what A finds but misses 6 of A's 120 boxes: a small, consistent difference
    hits = np.random.default_rng(4).random(120) < 0.6
    b_hits = hits.copy()
    b_hits[np.flatnonzero(hits)[::10][:6]] = False
    a, b = _frames(hits), _frames(b_hits)
    gap = difference_intervals(a, b, resamples=1000)
    own = eval_intervals(a, resamples=1000)["instrument_recall"]
    diff = gap["instrument_recall"]
    assert diff.low > 0  # 6 boxes of 120 are a real difference on these frames...
    assert diff.high - diff.low < (own.high - own.low) / 2  # ...that A's own interval, 0.06 either side, would hide
    assert diff.low <= 6 / 120 <= diff.high
    same = difference_intervals(a, a, resamples=100)
    assert all(same[k].as_list() == [0.0, 0.0] for k in FIGURES)


def test_a_resample_without_a_box_has_no_ap():
    # frame 0 holds a box that is found, frame 1 nothing at all; of the resamples of single
    # frames, those of frame 1 alone have nothing to find: no AP, rather than an AP of 0
    rng = np.random.default_rng(0)
    found = _matched(BOX, BOX, rng)
    empty = FrameMatches(np.zeros((0, 10), bool), np.zeros(0), np.zeros(0, int), np.zeros(0, int))
    counts = [FrameCounts(1, 1, 1, 1, True, True), FrameCounts(0, 0, 0, 0, False, False)]
    frames = EvalFrames([found, empty], [found, empty], counts)
    iv = eval_intervals(frames, resamples=200, block=1)
    assert iv["mAP50"].as_list() == [pytest.approx(0.995, abs=1e-3)] * 2
    assert iv["instrument_recall"].as_list() == [1.0, 1.0]  # also undefined, and also left out, there
    assert figures(EvalFrames([empty], [empty], counts[1:]))["mAP50"] != figures(frames)["mAP50"]  # NaN: nothing to score


def test_frames_must_agree():
    a = _frames(np.ones(10, bool))
    with pytest.raises(ValueError, match="the same frames"):
        EvalFrames(a.matches, a.matches[:9], a.counts)
    with pytest.raises(ValueError, match="scored on 10 and 9 frames"):
        difference_intervals(a, _frames(np.ones(9, bool)))

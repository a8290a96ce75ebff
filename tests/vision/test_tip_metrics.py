"""The pipeline figures against instrument boxes, on hand-built frames whose answer is known."""

import json
import math

import numpy as np
import pytest

from scopepilot.vision.tip_metrics import (
    FrameTips, TipMetrics, count_frame, fused_point_nearer, match_tips_to_boxes, tip_metrics, tips_inside,
)

CENTRE = (320.0, 240.0)  # image centre of a 640×480 frame (px)
A = [0.0, 0.0, 100.0, 100.0]  # centre (50, 50)
B = [200.0, 0.0, 300.0, 100.0]  # centre (250, 50)
C = [400.0, 0.0, 500.0, 100.0]  # centre (450, 50)


def frame(tips, boxes, fused=None, centre=CENTRE) -> FrameTips:
    return FrameTips(np.array(tips, float).reshape(-1, 2), None if fused is None else np.array(fused, float),
                     np.array(boxes, float).reshape(-1, 4), centre)


def test_three_boxes_four_tips_one_outside_one_box_holding_two():
    f = frame([[50, 50], [60, 60], [250, 50], [700, 50]], [A, B, C])
    # A takes its nearest tip (at its centre), B its own; A's second tip is on an instrument but
    # A counts once; C holds no tip; the fourth tip is in no box
    assert match_tips_to_boxes(f.tips_uv, f.boxes_xyxy) == [(0, 0), (2, 1)]
    m = tip_metrics([f])
    assert (m.boxes_with_tip, m.boxes, m.tips_in_box, m.tips, m.false_tips) == (2, 3, 3, 4, 1)
    assert m.instrument_recall == pytest.approx(2 / 3)
    assert m.tip_precision == pytest.approx(3 / 4)
    assert m.false_tips_per_frame == 1.0
    assert m.frames_with_instruments_no_tip == 0


def test_greedy_nearest_centre_first_is_no_maximum_matching():
    overlap = [80.0, 0.0, 180.0, 100.0]  # overlaps A over u in [80, 100]; centre (130, 50)
    # tip 0 lies in A and in the overlapping box, 35 px from A's centre, 45 px from the other's;
    # tip 1 lies in A only, 45 px from its centre; tip 2 is alone in C
    tips = [[85, 50], [5, 50], [450, 50]]
    pairs = match_tips_to_boxes(np.array(tips, float), np.array([A, overlap, C]))
    # nearest first: (2, C) at 0 px, (0, A) at 35 px; then (0, overlap) and (1, A) find their
    # tip or box taken. A maximum matching would pair 0 with the overlapping box: 3 of 3
    assert pairs == [(2, 2), (0, 0)]
    m = tip_metrics([frame(tips, [A, overlap, C])])
    assert (m.boxes_with_tip, m.boxes, m.instrument_recall, m.tip_precision) == (2, 3, pytest.approx(2 / 3), 1.0)
    # the same boxes with tip 1 nearer A's centre (10 px) than tip 0 is: it takes A first and
    # tip 0 goes on to the overlapping box, 3 of 3
    tips[1] = [40, 50]
    assert match_tips_to_boxes(np.array(tips, float), np.array([A, overlap, C])) == [(2, 2), (1, 0), (0, 1)]
    assert tip_metrics([frame(tips, [A, overlap, C])]).instrument_recall == 1.0


def test_equal_distances_go_in_tip_order_then_box_order():
    half = [50.0, 0.0, 150.0, 100.0]  # centre (100, 50)
    # one tip 25 px from both centres: the first box in label order takes it
    assert match_tips_to_boxes(np.array([[75.0, 50.0]]), np.array([A, half])) == [(0, 0)]
    assert match_tips_to_boxes(np.array([[75.0, 50.0]]), np.array([half, A])) == [(0, 0)]
    # two tips 10 px from A's centre: the first tip in the frame's order takes A
    assert match_tips_to_boxes(np.array([[40.0, 50.0], [60.0, 50.0]]), np.array([A])) == [(0, 0)]
    assert match_tips_to_boxes(np.array([[60.0, 50.0], [40.0, 50.0]]), np.array([A])) == [(0, 0)]


def test_a_tip_on_an_edge_or_a_corner_is_inside():
    tips = np.array([[100.0, 50.0], [100.0, 100.0], [0.0, 0.0], [100.0 + 1e-9, 50.0], [50.0, -1e-9]])
    assert tips_inside(tips, np.array([A]))[:, 0].tolist() == [True, True, True, False, False]
    m = tip_metrics([frame(tips, [A])])
    assert (m.tips_in_box, m.false_tips, m.boxes_with_tip) == (3, 2, 1)


def test_a_frame_without_ground_truth_makes_its_tips_false():
    empty = frame([[50, 50], [300, 300]], [], fused=[175, 175])
    c = count_frame(empty)
    assert (c.boxes, c.tips, c.tips_in_box, c.boxes_with_tip, c.fused_compared) == (0, 2, 0, 0, False)
    m = tip_metrics([empty])
    assert m.false_tips == 2 and m.tip_precision == 0.0
    assert math.isnan(m.instrument_recall)  # no box: nothing to recall, not a recall of 0
    assert m.frames_with_instruments == 0 and math.isnan(m.frames_with_instruments_no_tip_share)
    assert math.isnan(m.fused_nearer_share)
    # with a frame of instruments beside it, the false tips are spread over both frames
    both = tip_metrics([empty, frame([[50, 50]], [A], fused=[50, 50])])
    assert (both.frames, both.false_tips, both.false_tips_per_frame) == (2, 2, 1.0)
    assert (both.boxes_with_tip, both.boxes, both.tips_in_box, both.tips) == (1, 1, 1, 3)


def test_frames_with_instruments_but_no_tip():
    frames = [
        frame([], [A, B]),  # instruments, no tip at all
        frame([[700, 50]], [A]),  # instruments, a tip, but not on them
        frame([[50, 50]], [A]),  # found
        frame([], []),  # nothing to find: no instrument frame
    ]
    m = tip_metrics(frames)
    assert (m.frames, m.frames_with_instruments) == (4, 3)
    assert m.frames_with_instruments_no_tip == 1
    assert m.frames_with_instruments_no_tip_share == pytest.approx(1 / 3)
    assert m.frames_with_instruments_no_tip_on_instrument == 2
    assert m.frames_with_instruments_no_tip_on_instrument_share == pytest.approx(2 / 3)
    assert (m.boxes_with_tip, m.boxes, m.false_tips, m.false_tips_per_frame) == (1, 4, 1, 0.25)


def test_fused_point_against_the_image_centre():
    boxes = np.array([A, B])  # instruments' centre (150, 50), 254.95 px from the image centre
    assert fused_point_nearer(np.array([150.0, 50.0]), CENTRE, boxes)
    assert fused_point_nearer(np.array([300.0, 230.0]), CENTRE, boxes)  # 234.3 px
    assert not fused_point_nearer(np.array([330.0, 250.0]), CENTRE, boxes)  # 269.1 px
    # the image centre mirrored through the instruments' centre: exactly as far, so not nearer
    assert not fused_point_nearer(np.array([-20.0, -140.0]), CENTRE, boxes)
    with pytest.raises(ValueError, match="no instrument box"):
        fused_point_nearer(np.array([0.0, 0.0]), CENTRE, np.zeros((0, 4)))
    # the share is over the frames with instruments and a fused point
    frames = [
        frame([[50, 50]], [A, B], fused=[150, 50]),  # nearer
        frame([[50, 50]], [A, B], fused=[-20, -140]),  # tie: not nearer
        frame([], [A, B]),  # no fused point: left out
        frame([[50, 50]], [], fused=[50, 50]),  # no instrument: left out
        frame([[60, 50]], [A], fused=[60, 50], centre=(40.0, 50.0)),  # another size: its own centre, 10 px = 10 px
    ]
    m = tip_metrics(frames)
    assert (m.frames_fused_nearer, m.frames_fused_compared, m.fused_nearer_share) == (1, 3, pytest.approx(1 / 3))


def test_as_dict_is_json_with_null_for_an_empty_share():
    d = TipMetrics().as_dict()
    assert d["instrument_recall"] is None and d["frames"] == 0 and d["false_tips"] == 0
    text = json.dumps(tip_metrics([frame([[50, 50], [700, 0]], [A], fused=[50, 50])]).as_dict(), allow_nan=False)
    back = json.loads(text)
    assert (back["instrument_recall"], back["tip_precision"], back["false_tips_per_frame"], back["fused_nearer_share"]) \
        == (1.0, 0.5, 1.0, 1.0)

"""Eq. 14 [R]: the tracking point is the confidence × class-weight mean of the tips."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from scopepilot.vision.algorithm_b import TipEstimate
from scopepilot.vision.detection import Detection
from scopepilot.vision.fusion import FusionConfig, fuse


def tip(u, v, conf, name="grasper", low=False):
    return TipEstimate(Detection(u, v, 20, 20, conf, 0 if name == "grasper" else 1, name), u, v, low, 0.0 if low else 100.0)


def test_weights_are_confidence_times_class_weight():
    cfg = FusionConfig(class_weights={"grasper": 1.0, "scissors": 3.0}, confidence_floor=0.0)
    tp = fuse([tip(0, 0, 0.5, "grasper"), tip(100, 40, 0.5, "scissors")], cfg)
    assert tp.weights == pytest.approx((0.5, 1.5))
    assert (tp.u, tp.v) == pytest.approx((75.0, 30.0))


def test_confidence_floor_drops_tips_and_none_when_all_dropped():
    cfg = FusionConfig(confidence_floor=0.4)
    tp = fuse([tip(10, 10, 0.39), tip(50, 70, 0.9)], cfg)
    assert tp.weights[0] == 0 and tp.n_used == 1 and (tp.u, tp.v) == (50, 70)
    assert fuse([tip(10, 10, 0.39)], cfg) is None
    assert fuse([], cfg) is None


def test_zero_class_weight_and_low_quality_exclusion():
    cfg = FusionConfig(class_weights={"scissors": 0.0}, include_low_quality=False)
    tp = fuse([tip(0, 0, 0.9, "scissors"), tip(10, 0, 0.9, low=True), tip(30, 60, 0.6)], cfg)
    assert tp.n_used == 1 and (tp.u, tp.v) == (30, 60)


def test_negative_class_weight_is_rejected():
    with pytest.raises(ValueError, match="class weights"):
        FusionConfig(class_weights={"grasper": -1.0})


pts = st.tuples(st.floats(0, 640), st.floats(0, 480), st.floats(0.3, 1.0))


@given(st.lists(pts, min_size=1, max_size=6))
def test_fused_point_lies_in_the_bounding_box_of_the_tips(ps):
    tp = fuse([tip(u, v, c) for u, v, c in ps])
    us, vs = [p[0] for p in ps], [p[1] for p in ps]
    assert min(us) - 1e-9 <= tp.u <= max(us) + 1e-9
    assert min(vs) - 1e-9 <= tp.v <= max(vs) + 1e-9
    assert math.isclose(sum(tp.weights), sum(c for *_, c in ps))


@pytest.mark.parametrize("field", ["u", "v", "w", "confidence"])
def test_nan_detection_is_rejected_with_a_clear_message(field):
    kw = dict(u=10.0, v=10.0, w=5.0, h=5.0, confidence=0.5, class_id=0, class_name="grasper")
    kw[field] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        Detection(**kw)

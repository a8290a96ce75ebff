"""Algorithm B on generated images with known tip barycenters (DESIGN.md §4)."""

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from scopepilot.vision.algorithm_b import AlgorithmBConfig, locate_tip
from scopepilot.vision.detection import Detection
from scopepilot.vision.synthetic import render_frame


def _truth_pairs(seeds, **kw):
    for s in seeds:
        frame = render_frame(s, **kw)
        for t in frame.instruments:
            if t.clean:  # a box that holds another instrument's metal has another barycenter
                yield frame.image, Detection(*t.box, 0.9, t.class_id, t.class_name), t


def test_barycenter_within_one_pixel_of_truth():
    errors = [
        np.hypot(e.u - t.tip_uv[0], e.v - t.tip_uv[1])
        for img, det, t in _truth_pairs(range(40), gain=1.0)
        for e in [locate_tip(img, det)]
    ]
    assert len(errors) > 50
    assert max(errors) <= 1.0


def test_fixed_threshold_fails_in_dim_light_and_otsu_recovers():
    fixed, otsu = AlgorithmBConfig(), AlgorithmBConfig(threshold="otsu")
    pairs = list(_truth_pairs(range(15), gain=0.6))
    res_fixed = [locate_tip(img, det, fixed) for img, det, _ in pairs]
    res_otsu = [locate_tip(img, det, otsu) for img, det, _ in pairs]
    # dim metal falls under tr_min: most tips fall back to the ROI centre...
    assert np.mean([r.low_quality for r in res_fixed]) > 0.5
    # ...while Otsu adapts the threshold per ROI and stays within a pixel
    assert not any(r.low_quality for r in res_otsu)
    assert max(np.hypot(r.u - t.tip_uv[0], r.v - t.tip_uv[1]) for r, (_, _, t) in zip(res_otsu, pairs)) <= 1.0


def test_barycenter_is_centroid_of_kept_region_in_full_image_pixels():
    img = np.zeros((100, 120, 3), np.uint8)
    img[40:50, 60:80] = 200  # 10×20 bright block, centroid (69.5, 44.5) in pixel indices
    det = Detection(u=70, v=45, w=40, h=30, confidence=0.8, class_id=0, class_name="grasper")
    e = locate_tip(img, det, AlgorithmBConfig(k_size=1))
    assert not e.low_quality
    assert e.u == pytest.approx(69.5) and e.v == pytest.approx(44.5)
    assert e.area_px == pytest.approx(200)


def test_min_rgb_channel_keeps_grey_metal_and_drops_yellow_fat():
    # red tissue, a yellow fat patch as bright as metal in luma, a grey jaw: BGR
    img = np.full((80, 80, 3), (60, 60, 180), np.uint8)
    img[10:40, 50:75] = (60, 200, 220)  # fat: luma ≈ 190 > tr_min, smallest channel 60
    img[45:60, 20:40] = (200, 200, 200)  # metal, centroid (29.5, 52)
    det = Detection(40, 40, 80, 80, 0.9, 0, "grasper")
    luma = locate_tip(img, det, AlgorithmBConfig(k_size=1))
    assert luma.u > 40  # the fat pulled the barycenter towards it
    for cfg in (AlgorithmBConfig(k_size=1, channel="min_rgb"), AlgorithmBConfig.rendered()):
        e = locate_tip(img, det, cfg)
        assert (e.u, e.v) == (pytest.approx(29.5, abs=0.5), pytest.approx(52.0, abs=0.5))


def test_threshold_is_inclusive():
    img = np.full((60, 60, 3), 10, np.uint8)
    img[20:40, 20:40] = 125
    det = Detection(30, 30, 40, 40, 0.9, 0, "grasper")
    assert not locate_tip(img, det, AlgorithmBConfig(k_size=1, tr_min=125, tr_max=125)).low_quality
    assert locate_tip(img, det, AlgorithmBConfig(k_size=1, tr_min=126, tr_max=255)).low_quality


def test_area_ratio_filter_rejects_small_and_large_regions():
    img = np.zeros((100, 100, 3), np.uint8)
    img[10:13, 10:13] = 255  # speck: ratio ≈ 4/2500 < ra_min
    img[60:80, 60:80] = 255  # tip: ratio ≈ 361/2500
    det = Detection(50, 50, 50, 50, 0.9, 1, "scissors")
    cfg = AlgorithmBConfig(k_size=1, ra_min=0.05, ra_max=0.5)
    e = locate_tip(img, det, cfg)  # crop 25..75 holds only part of the big block: 60..74
    assert e.u == pytest.approx(67.0) and e.v == pytest.approx(67.0)
    # the whole crop bright: ratio ≈ 1 ≥ ra_max → nothing passes → fallback at the ROI centre
    full = np.full((100, 100, 3), 255, np.uint8)
    f = locate_tip(full, det, cfg)
    assert f.low_quality and (f.u, f.v) == (50, 50) and f.area_px == 0


def test_crop_is_clipped_to_the_image():
    img = np.zeros((50, 50, 3), np.uint8)
    img[0:10, 0:10] = 255
    det = Detection(2, 2, 30, 30, 0.9, 0, "grasper")  # box half outside the top-left corner
    e = locate_tip(img, det, AlgorithmBConfig(k_size=1))
    assert e.u == pytest.approx(4.5) and e.v == pytest.approx(4.5)
    outside = Detection(-40, -40, 10, 10, 0.9, 0, "grasper")
    assert locate_tip(img, outside).low_quality


@pytest.mark.parametrize(
    "kwargs, message",
    [({"k_size": 4}, "odd"), ({"tr_min": 200, "tr_max": 100}, "tr_min"), ({"ra_min": 0.5, "ra_max": 0.4}, "ra_min")],
)
def test_config_rejects_bad_parameters(kwargs, message):
    with pytest.raises(ValidationError, match=message):
        AlgorithmBConfig(**kwargs)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_FRAME = render_frame(11, n_instruments=1, gain=1.0)
_T = _FRAME.instruments[0]
_DET = Detection(*_T.box, 0.9, _T.class_id, _T.class_name)


@settings(max_examples=25, deadline=None)
@given(dx=st.integers(-40, 40), dy=st.integers(-40, 40))
def test_barycenter_moves_with_the_image(dx, dy):
    """Shifting image and box by whole pixels shifts the barycenter by the same amount."""
    h, w = _FRAME.image.shape[:2]
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    shifted = cv2.warpAffine(_FRAME.image, m, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    det = Detection(_DET.u + dx, _DET.v + dy, _DET.w, _DET.h, 0.9, _DET.class_id, _DET.class_name)
    a, b = locate_tip(_FRAME.image, _DET), locate_tip(shifted, det)
    assert (b.u - a.u, b.v - a.v) == pytest.approx((dx, dy), abs=1e-9)


def test_barycenter_mirrors_with_the_image():
    w = _FRAME.image.shape[1]
    mirrored = np.ascontiguousarray(_FRAME.image[:, ::-1])
    det = Detection(w - _DET.u, _DET.v, _DET.w, _DET.h, 0.9, _DET.class_id, _DET.class_name)
    a, b = locate_tip(_FRAME.image, _DET), locate_tip(mirrored, det)
    assert b.u == pytest.approx(w - 1 - a.u, abs=1e-9) and b.v == pytest.approx(a.v, abs=1e-9)


def test_metal_channel_keeps_a_jaw_blade_in_shadow_that_min_rgb_loses():
    # open jaws on red tissue, 40 % of the box: one blade lit, one facing away from the light.
    # In min_rgb the shaded blade (100) is nearer the tissue (60) than the lit one (210), and
    # Otsu's threshold puts it with the tissue: the barycenter lands on the lit blade alone.
    # The metal channel takes the tissue's chroma off, and the shaded blade joins the lit one.
    img = np.full((60, 80, 3), (60, 60, 190), np.uint8)  # BGR red tissue
    img[6:54, 10:30] = (210, 210, 210)  # lit blade, centroid (19.5, 29.5)
    img[6:54, 50:70] = (100, 102, 105)  # blade in shadow, centroid (59.5, 29.5)
    det = Detection(40, 30, 80, 60, 0.9, 0, "grasper")
    lit_only = locate_tip(img, det, AlgorithmBConfig(k_size=1, threshold="otsu", channel="min_rgb"))
    assert lit_only.u == pytest.approx(19.5, abs=0.5)
    for cfg in (AlgorithmBConfig(k_size=1, threshold="otsu", channel="metal"), AlgorithmBConfig.rendered()):
        both = locate_tip(img, det, cfg)
        assert (both.u, both.v) == (pytest.approx(39.5, abs=0.5), pytest.approx(29.5, abs=0.5))
        assert both.area_px == pytest.approx(2 * 48 * 20, rel=0.05)


def test_metal_channel_spans_0_to_255_and_ranks_grey_above_saturated_colour():
    from scopepilot.vision.algorithm_b import gray_image

    px = np.array([[[0, 0, 255], [255, 255, 255], [0, 0, 0], [70, 70, 70], [60, 60, 190]]], np.uint8)
    g = gray_image(px, "metal")[0]
    assert g[0] == 0 and g[1] == 255  # pure red, the most saturated, and white: the ends of the range
    assert g[3] > g[4] > g[0]  # dark grey above red tissue, though its min channel is barely higher
    assert gray_image(px, "min_rgb")[0].tolist() == [0, 255, 0, 70, 60]

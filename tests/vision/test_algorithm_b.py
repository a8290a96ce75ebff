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


# --- specular-glint rejection (issue 16): real jaws are grey metal on red tissue, with glints ---

TISSUE_BGR = (60, 60, 180)  # red tissue: HSV S = 170, V = 180
JAW_BGR = (118, 120, 126)  # grey metal: S ≈ 16
#: a setting with the glint rejection on, written out so these tests do not move with a refit
GLINT_CFG = AlgorithmBConfig(channel="achroma", threshold="fixed", tr_min=192, k_size=3, ra_max=1.0,
                             glint_reject=True, glint_v_min=235, glint_s_max=50, glint_dilate=2,
                             max_glint_share=0.6, min_share=0.05)


def _tissue(h=120, w=160, seed=0):
    """Red tissue with a little texture (gray levels ±8), H×W×3 BGR."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = TISSUE_BGR
    return np.clip(img.astype(int) + rng.integers(-8, 9, (h, w, 1)), 0, 255).astype(np.uint8)


def _glint(img, centre, radius):
    """A specular highlight: a white disc with a pale pink fringe 2 px wide (BGR, in place)."""
    cv2.circle(img, centre, radius + 2, (200, 205, 250), -1)
    cv2.circle(img, centre, radius, (252, 252, 252), -1)


def _jaw_frame(with_glint=True):
    img = _tissue()
    img[40:80, 30:110] = JAW_BGR  # jaw 80×40 px, centroid (69.5, 59.5)
    if with_glint:
        _glint(img, (50, 55), 6)  # on the jaw, off its centre: removing it must not move the barycenter
    return img


JAW_BOX = Detection(70, 60, 120, 70, 0.9, 0, "Grasper")


@pytest.mark.parametrize("cfg", [GLINT_CFG, AlgorithmBConfig.real()], ids=["written-out", "real"])
def test_grey_jaw_with_a_glint_keeps_its_tip_on_the_jaw(cfg):
    img = _jaw_frame()
    e = locate_tip(img, JAW_BOX, cfg)
    assert not e.rejected and e.reason == "" and not e.low_quality
    # the removed glint leaves a hole that the filled contour closes: the centroid stays the jaw's
    assert (e.u, e.v) == (pytest.approx(69.5, abs=1.5), pytest.approx(59.5, abs=1.5))
    assert 40 <= round(e.v) < 80 and 30 <= round(e.u) < 110  # on jaw pixels
    assert e.glint_share > 0  # the glint was seen and removed


@pytest.mark.parametrize("cfg", [GLINT_CFG, AlgorithmBConfig.real()], ids=["written-out", "real"])
def test_a_glint_alone_on_tissue_gives_no_tip(cfg):
    img = _tissue(seed=1)
    _glint(img, (80, 60), 14)
    box = Detection(80, 60, 60, 60, 0.9, 0, "Grasper")
    # the seed's setting takes the glint for metal: its tip sits on the glint
    seed = locate_tip(img, box)
    assert not seed.rejected and np.hypot(seed.u - 80, seed.v - 60) < 2
    e = locate_tip(img, box, cfg)
    assert e.rejected and e.reason in ("specular", "no_instrument")


def test_rejection_reasons():
    img = _tissue(seed=2)
    _glint(img, (80, 60), 14)
    box = Detection(80, 60, 60, 60, 0.9, 0, "Grasper")
    only_glints = GLINT_CFG.model_copy(update={"min_share": 0.0})  # only the specular rule can reject
    e = locate_tip(img, box, only_glints)
    assert e.rejected and e.reason == "specular" and e.glint_share > 0.6
    bare = locate_tip(_tissue(seed=3), box, GLINT_CFG)  # nothing segmented at all
    assert bare.rejected and bare.reason == "no_instrument" and bare.share == 0
    outside = locate_tip(img, Detection(-50, -50, 10, 10, 0.9, 0, "Grasper"), GLINT_CFG)
    assert outside.rejected and outside.reason == "no_instrument"


def test_otsu_leaves_specular_pixels_out_of_its_histogram():
    # a dim jaw on dark tissue with a large glint: Otsu over all pixels splits glint from the
    # rest and the tip lands on the glint; over the non-specular pixels it splits jaw from tissue
    img = _tissue()
    img[:] = (40, 40, 110)
    img[40:80, 30:110] = (90, 90, 95)
    _glint(img, (70, 60), 9)
    plain = AlgorithmBConfig(channel="min_rgb", threshold="otsu", k_size=1)
    on_glint = locate_tip(img, JAW_BOX, plain)
    assert np.hypot(on_glint.u - 70, on_glint.v - 60) < 2 and on_glint.area_px < 400
    e = locate_tip(img, JAW_BOX, plain.model_copy(update={"glint_reject": True}))
    assert e.area_px == pytest.approx(80 * 40, rel=0.02)  # the whole jaw, its glint hole filled
    assert (e.u, e.v) == (pytest.approx(69.5, abs=0.5), pytest.approx(59.5, abs=0.5))


def test_pipeline_drops_rejected_tips_and_keeps_the_seed_fallback_by_default():
    from scopepilot.vision.pipeline import PerceptionConfig, TipPipeline

    img = _jaw_frame()
    _glint(img, (135, 20), 8)  # a glint on tissue, boxed by the detector as a tip
    glint_box = Detection(135, 20, 40, 36, 0.8, 0, "Grasper")

    class TwoBoxes:
        def detect(self, image):
            return [JAW_BOX, glint_box]

    real = TipPipeline(TwoBoxes(), PerceptionConfig(algorithm_b=GLINT_CFG)).process(img)
    assert len(real.detections) == 2 and len(real.tips) == 1
    assert real.tips[0].detection == JAW_BOX
    assert real.tracking_point.u == pytest.approx(real.tips[0].u)  # Eq. 14 over the jaw alone
    seed = TipPipeline(TwoBoxes(), PerceptionConfig()).process(img)
    assert len(seed.tips) == 2 and not any(t.rejected for t in seed.tips)


def _seed_algorithm_b(image, det, k_size, tr_min, tr_max, ra_min, ra_max, otsu, channel):
    """Algorithm B as it was before the glint rejection, written out: the defaults must give this."""
    from scopepilot.vision.algorithm_b import gray_image

    x1, y1, x2, y2 = det.xyxy
    h, w = image.shape[:2]
    x0, y0 = int(np.clip(np.floor(x1), 0, w)), int(np.clip(np.floor(y1), 0, h))
    xe, ye = int(np.clip(np.ceil(x2), 0, w)), int(np.clip(np.ceil(y2), 0, h))
    gray = gray_image(image[y0:ye, x0:xe], channel)
    f = cv2.medianBlur(gray, k_size) if k_size > 1 else gray
    mask = cv2.threshold(f, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)[1] if otsu else cv2.inRange(f, tr_min, tr_max)
    cs, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    kept = [c for c in cs if ra_min < cv2.contourArea(c) / (det.w * det.h) < ra_max]
    if not kept:
        return det.u, det.v, True
    region = np.zeros_like(mask)
    cv2.drawContours(region, kept, -1, 255, thickness=cv2.FILLED)
    m = cv2.moments(region, binaryImage=True)
    return x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"], False


def test_defaults_and_rendered_setting_give_the_seed_tips():
    d, r = AlgorithmBConfig(), AlgorithmBConfig.rendered()
    assert not d.glint_reject and d.min_share == 0 and not r.glint_reject and r.min_share == 0
    img = _jaw_frame()
    _glint(img, (135, 20), 8)
    cases = [(fr.image, Detection(*t.box, 0.9, t.class_id, t.class_name)) for s in range(8)
             for fr in [render_frame(s, gain=0.8)] for t in fr.instruments]
    cases += [(img, JAW_BOX), (img, Detection(135, 20, 40, 36, 0.8, 0, "Grasper")), (img, Detection(5, 5, 30, 30, 0.8, 0, "g"))]
    for image, det in cases:
        for cfg, otsu, channel in ((d, False, "luma"), (r, True, "metal")):
            e = locate_tip(image, det, cfg)
            u, v, low = _seed_algorithm_b(image, det, cfg.k_size, cfg.tr_min, cfg.tr_max, cfg.ra_min, cfg.ra_max, otsu, channel)
            assert not e.rejected and e.low_quality == low and (e.u, e.v) == (pytest.approx(u, abs=1e-9), pytest.approx(v, abs=1e-9))


def test_achroma_channel_marks_grey_and_black_metal_not_tissue_nor_vignette():
    from scopepilot.vision.algorithm_b import gray_image

    px = np.array([[TISSUE_BGR, JAW_BGR, (40, 38, 36), (252, 252, 252), (3, 2, 9), (60, 190, 220)]], np.uint8)
    g = gray_image(px, "achroma")[0]
    assert g[1] > 230 and g[2] > 200 and g[3] > 250  # grey, dark grey-black, white
    assert g[0] < 100 and g[5] < 100  # red tissue, yellow fat
    assert g[4] == 0  # the scope's black vignette (V < dark_v): no metal


@pytest.mark.parametrize("confidence, kept", [(0.59, False), (0.6, True), (0.95, True)])
def test_keep_conf_keeps_a_confident_detection_that_the_glint_test_rejects(confidence, kept):
    img = _tissue(seed=2)
    _glint(img, (80, 60), 14)
    box = Detection(80, 60, 60, 60, confidence, 0, "Grasper")
    e = locate_tip(img, box, GLINT_CFG.model_copy(update={"keep_conf": 0.6}))
    assert e.rejected is not kept
    if kept:  # the detector is trusted; the estimate is what the pixels give (its shares say why it was doubtful)
        assert e.reason == "" and e.glint_share > 0.6 and np.hypot(e.u - 80, e.v - 60) <= 30 * np.sqrt(2)
    else:
        assert e.reason in ("specular", "no_instrument")
    assert locate_tip(img, box, GLINT_CFG).rejected  # without keep_conf the tests decide alone, at any confidence


@pytest.mark.parametrize("kwargs", [{"glint_v_min": 256}, {"glint_dilate": 16}, {"max_glint_share": 1.5},
                                    {"min_share": -0.1}, {"channel": "hsv"}, {"min_share": float("nan")},
                                    {"keep_conf": 1.5}, {"keep_conf": float("nan")}, {"keep_conf": -0.1}])
def test_config_rejects_bad_glint_parameters(kwargs):
    with pytest.raises(ValidationError):
        AlgorithmBConfig(**kwargs)


def test_real_setting_is_a_valid_perception_config():
    from scopepilot.vision.pipeline import PerceptionConfig

    real = AlgorithmBConfig.real()
    assert real.glint_reject and real.min_share > 0
    assert PerceptionConfig.model_validate({"algorithm_b": real.model_dump(mode="json")}).algorithm_b == real

"""The shipped detector's three files: same weights, same classes, each finds the rendered tips; int8 as float."""

import numpy as np
import pytest

from render_testkit import initial_base_T_cam, ivd, tips_at
from scopepilot.render.labels import VISIBLE, tip_labels
from scopepilot.render.renderer import EndoscopeRenderer
from scopepilot.render.scene import EndoscopeScene
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.vision import FAST_MODEL, FLOAT_MODEL, SHIPPED_MODEL, OnnxDetector
from scopepilot.vision.tip_tracks import greedy_match

VIEWS = [(0.0, 0.0), (6.0, 1.5), (-6.0, 3.0), (10.0, 4.5)]  # (tilt about the RCM in degrees, time in s)


@pytest.fixture(scope="module")
def views():
    """IV-D's three instruments in four views: the frames and the centroids of their visible jaws."""
    sc = ivd()
    scene = EndoscopeScene(sc)
    cam = ClosedLoopSimulator(sc).camera
    out = []
    with EndoscopeRenderer(scene, cam) as r:
        for tilt, t in VIEWS:
            T = initial_base_T_cam(sc, tilt_deg=tilt)
            tips = tips_at(sc, t)
            scene.pose(T, tips, t)
            frame = r.render()
            seen = [lab.centroid for lab in tip_labels(frame, scene, cam, T, tips)
                    if lab.visibility == VISIBLE and lab.box is not None]
            out.append((frame.bgr, np.array(seen, float).reshape(-1, 2)))
    return out


@pytest.mark.parametrize("path, input_hw", [(SHIPPED_MODEL, (384, 512)), (FAST_MODEL, (320, 416)),
                                            (FLOAT_MODEL, (384, 512))])
def test_each_export_finds_the_rendered_tips(views, path, input_hw):
    det = OnnxDetector(path, conf=0.25)
    assert det.input_hw == input_hw
    assert list(det.class_names) == ["grasper", "scissors"]
    visible = found = 0
    for image, centroids in views:
        uv = np.array([[d.u, d.v] for d in det.detect(image)]).reshape(-1, 2)
        visible += len(centroids)
        found += len(greedy_match(centroids, uv, 12.0))  # a box centre on the jaws, not beside them
    assert visible >= 9  # most of the three instruments are in view in the four views
    assert found >= 0.8 * visible


def test_the_int8_default_boxes_what_its_float_original_boxes(views):
    """The default is FLOAT_MODEL quantized: on rendered views its boxes sit on the float file's."""
    onnx = pytest.importorskip("onnx")
    def meta(path):
        return {p.key: p.value for p in onnx.load(str(path)).metadata_props}

    assert meta(SHIPPED_MODEL)["quantization"].startswith("int8")
    assert meta(FAST_MODEL)["quantization"].startswith("int8") and "quantization" not in meta(FLOAT_MODEL)
    int8, ref = OnnxDetector(SHIPPED_MODEL, conf=0.25), OnnxDetector(FLOAT_MODEL, conf=0.25)
    n_ref = n_both = 0
    shifts = []
    for image, _ in views:
        a, b = ref.detect(image), int8.detect(image)
        n_ref += len(a)
        for d in a:
            near = [np.abs(np.subtract(d.xyxy, e.xyxy)).max() for e in b if e.class_id == d.class_id]
            if near and min(near) < 8.0:
                n_both += 1
                shifts.append(min(near))
    assert n_ref >= 9 and n_both >= 0.9 * n_ref  # the same tips found, with the same class
    assert np.median(shifts) <= 2.0  # box edges in 640x480 pixels

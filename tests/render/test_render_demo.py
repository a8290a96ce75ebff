"""The demo: one scenario on geometric truth and through the rendered view, one page comparing them."""

import json
import re

import cv2
import numpy as np
import pytest

from render_testkit import ivd
from scopepilot.sim.demo import run_demo
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.vision.onnx_detector import ModelLoadError


def _short(sc, duration):
    return type(sc).model_validate({**sc.model_dump(), "duration": duration})


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    return out, run_demo(_short(ivd(), 1.0), out, robot="ur3")


def _frames(path):
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    return n


def test_demo_writes_both_runs_the_video_and_one_page(demo):
    out, res = demo
    assert not res.failed
    vis = json.loads((out / "vision" / "metrics.json").read_text())
    geo = json.loads((out / "geometric" / "metrics.json").read_text())
    assert vis["perception"] == "detector" and vis["frames_rendered"] == 30
    # one annotated video frame per rendered frame, in both containers
    assert _frames(out / "vision" / "endoscope.mp4") == 30
    assert _frames(out / "vision" / "endoscope.webm") == 30
    page = (out / "report.html").read_text()
    assert '<video src="vision/endoscope.webm"' in page and 'href="vision/endoscope.mp4"' in page
    # the metrics table shows each run's own numbers side by side
    row = re.search(r"<tr><th>mean distance of the tips from the image centre \(px\)</th><td>([^<]+)</td><td>([^<]+)</td>",
                    page)
    assert row is not None
    assert float(row.group(1)) == pytest.approx(geo["pixel_error_mean_px"], abs=0.05)
    assert float(row.group(2)) == pytest.approx(vis["pixel_error_mean_px"], abs=0.05)
    for png in ("pixel_distance.png", "image_paths.png"):
        assert f"geometric/{png}" in page and (out / "geometric" / png).exists()
        assert f"vision/{png}" in page and (out / "vision" / png).exists()


def test_demo_geometric_run_is_the_plain_simulation(demo):
    _, res = demo
    plain = ClosedLoopSimulator(_short(ivd(), 1.0), robot="ur3").run()
    assert res.geometric.metrics["pixel_error_mean_px"] == pytest.approx(plain.metrics["pixel_error_mean_px"], rel=1e-12)


def test_demo_with_a_missing_model_names_the_file(tmp_path):
    with pytest.raises(ModelLoadError, match="no_such_model.onnx"):
        run_demo(_short(ivd(), 0.5), tmp_path / "d", model=tmp_path / "no_such_model.onnx")


def test_annotation_marks_held_tips_and_puts_the_tracking_point_at_the_mean_of_all():
    from scopepilot.camera.pinhole import PinholeCamera
    from scopepilot.render.annotate import annotate

    cam = PinholeCamera.from_hfov(640, 480, np.radians(70.0))
    blank = np.zeros((480, 640, 3), np.uint8)
    found, held = np.array([[100.0, 100.0]]), np.array([[300.0, 300.0]])
    img = annotate(blank, cam, 60, 200, np.zeros((0, 4)), found, np.zeros((0, 2)), None, 0.0, False, held_uv=held)
    assert tuple(img[300, 300]) == (0, 140, 255)  # orange cross on the held tip
    assert tuple(img[100, 100]) == (0, 255, 0)  # green cross on the found one
    assert tuple(img[200, 200]) == (0, 255, 255)  # the yellow tracking point between them

"""The shipped detector's two exports: same weights, same classes, the same tips on rendered views."""

import numpy as np

from render_testkit import initial_base_T_cam, ivd, tips_at
from scopepilot.render.renderer import EndoscopeRenderer
from scopepilot.render.scene import EndoscopeScene
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.vision import FAST_MODEL, SHIPPED_MODEL, OnnxDetector
from scopepilot.vision.tip_tracks import greedy_match


def test_the_fast_export_finds_the_tips_the_default_finds():
    sc = ivd()
    default, fast = OnnxDetector(SHIPPED_MODEL, conf=0.25), OnnxDetector(FAST_MODEL, conf=0.25)
    assert list(fast.class_names) == list(default.class_names) == ["grasper", "scissors"]
    scene = EndoscopeScene(sc)
    cam = ClosedLoopSimulator(sc).camera
    found = agreed = 0
    with EndoscopeRenderer(scene, cam) as r:
        for k, (tilt, t) in enumerate([(0.0, 0.0), (6.0, 1.5), (-6.0, 3.0), (10.0, 4.5)]):
            scene.pose(initial_base_T_cam(sc, tilt_deg=tilt), tips_at(sc, t), t)
            image = r.render(segmentation=False).bgr
            a = np.array([[d.u, d.v] for d in default.detect(image)]).reshape(-1, 2)
            b = np.array([[d.u, d.v] for d in fast.detect(image)]).reshape(-1, 2)
            found += len(a)
            agreed += len(greedy_match(a, b, 8.0))
    assert found >= 8  # three instruments in four views: the default finds most of them
    assert agreed >= 0.8 * found

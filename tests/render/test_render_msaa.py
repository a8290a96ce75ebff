"""Anti-aliasing (``SceneConfig.msaa_samples``): it changes the colour pass's edges, never the truth."""

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter

from render_testkit import initial_base_T_cam, ivd, tips_at
from scopepilot.render.renderer import EndoscopeRenderer
from scopepilot.render.scene import EndoscopeScene, SceneConfig


def _frame(msaa: int):
    sc = ivd()
    scene = EndoscopeScene(sc, SceneConfig(msaa_samples=msaa))
    with EndoscopeRenderer(scene) as r:
        scene.pose(initial_base_T_cam(sc), tips_at(sc, 0.9), 0.9)
        return r.render()


def test_without_anti_aliasing_the_labels_are_the_same_and_only_edges_differ():
    """Depth and segmentation (where every label comes from) are identical with 0 and 4 samples;
    the colour differs only at the edges of objects: little on average, and not inside a region
    of one geom away from its border."""
    a, b = _frame(4), _frame(0)
    np.testing.assert_array_equal(a.geom, b.geom)
    np.testing.assert_array_equal(a.depth, b.depth)
    diff = np.abs(a.bgr.astype(int) - b.bgr.astype(int)).max(axis=2)
    assert 0 < diff.mean() < 1.0
    # pixels whose 5×5 neighbourhood shows one geom only: anti-aliasing has nothing to blend there
    same = maximum_filter(a.geom, 5, mode="nearest") == minimum_filter(a.geom, 5, mode="nearest")
    edges = ~same
    assert diff[edges].mean() > 5 * diff[same].mean()
    assert np.percentile(diff[same], 99) <= 2


def test_the_vision_loop_renders_without_anti_aliasing_unless_told():
    from scopepilot.sim.vision_loop import VisionLoopSimulator, make_perception

    sc = ivd()
    assert VisionLoopSimulator(sc, make_perception("mask")).scene.config.msaa_samples == 0
    told = VisionLoopSimulator(sc, make_perception("mask"), scene=SceneConfig(msaa_samples=4))
    assert told.scene.config.msaa_samples == 4
    assert SceneConfig().msaa_samples == 4  # data sets keep what the shipped detector was trained on

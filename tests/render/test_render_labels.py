"""Tip labels: keypoints on the rendered tips, visibility 0/1/2 under occlusion."""

import numpy as np
import pytest

from render_testkit import far_tips, initial_base_T_cam, ivd, tips_at
from scopepilot.render.labels import HIDDEN, OUTSIDE, VISIBLE, tip_labels
from scopepilot.render.renderer import EndoscopeRenderer
from scopepilot.render.scene import EndoscopeScene


@pytest.fixture(scope="module")
def rig():
    sc = ivd()
    scene = EndoscopeScene(sc)
    r = EndoscopeRenderer(scene)
    yield sc, scene, r, sc.camera.pinhole(), initial_base_T_cam(sc)
    r.close()


def _render(rig, tips, jaws=None):
    sc, scene, r, cam, T = rig
    scene.pose(T, tips, 0.0, jaw_openings=np.zeros(len(tips)) if jaws is None else jaws)
    f = r.render(color=False)
    return f, tip_labels(f, scene, cam, T, tips)


@pytest.mark.parametrize("t", [0.0, 0.9, 1.7])
def test_keypoint_is_the_centre_of_the_rendered_jaws(rig, t):
    """One instrument alone, jaws closed: the keypoint lies on its jaws, which reach half a jaw
    length beyond it (to the apex) and half a jaw length back (to the hinge)."""
    sc, scene, r, cam, T = rig
    tips = far_tips(sc)
    half = 0.5 * scene.config.jaw_length
    for i in range(len(sc.instruments)):
        tips_i = tips.copy()
        tips_i[i] = tips_at(sc, t)[i]
        f, labels = _render(rig, tips_i)
        lab = labels[i]
        assert lab.visibility == VISIBLE
        rows, cols = np.nonzero((f.instrument == i) & f.tip_region)
        pix = np.column_stack([cols, rows]).astype(float)
        kp = np.array(lab.uv)
        assert np.min(np.linalg.norm(pix - kp, axis=1)) < 1.5
        axis = scene.instruments[i].base_p_trocar - tips_i[i]
        axis /= np.linalg.norm(axis)
        ends = np.array([tips_i[i] - half * axis, tips_i[i], tips_i[i] + half * axis])  # apex, tip, hinge
        cam_ends = (ends - T[:3, 3]) @ T[:3, :3]
        apex, _, hinge = cam.project(cam_ends)
        back = (hinge - apex) / np.linalg.norm(hinge - apex)
        along = (pix - apex) @ back  # jaw pixels from the apex (0) back to the hinge
        length = float((hinge - apex) @ back)
        # the jaws' cross-section (1.9 mm from the axis at most) spreads pixels past both ends
        margin = 2.0 + cam.fu * 0.0019 / float(cam_ends[:, 2].min())
        assert np.mean(along < -margin) < 0.01, "jaw pixels lie beyond the apex"
        assert np.mean(along > length + margin) < 0.01, "jaw pixels lie behind the hinge"
        # seen from the lens, the wider collar hides the jaws' root: they show from the apex past the centre
        assert np.min(along) < 3.0 and np.max(along) > 0.6 * length, "the jaws do not reach from the apex past the tip"
        kp_along = float((kp - apex) @ back)
        assert 0.25 * length < kp_along < 0.75 * length
        u, v, w, h = lab.box
        assert u - w / 2 - 1 <= kp[0] <= u + w / 2 + 1 and v - h / 2 - 1 <= kp[1] <= v + h / 2 + 1


def test_tip_under_the_tissue_is_hidden(rig):
    sc, *_ = rig
    tips = far_tips(sc)
    tips[0] = tips_at(sc, 0.0)[0]
    tips[0, 2] = -0.27  # 20 mm under the tissue plane z = −0.25 m: the jaws are under it too
    f, labels = _render(rig, tips)
    assert labels[0].visibility == HIDDEN
    assert labels[1].visibility == OUTSIDE and labels[2].visibility == OUTSIDE


def test_instrument_in_front_hides_the_other(rig):
    sc, scene, r, cam, T = rig
    tips = far_tips(sc)
    tips[1] = tips_at(sc, 0.0)[1]
    # instrument 0's shaft 20 mm nearer the lens, across the line of sight to tip 1
    ray = tips[1] - T[:3, 3]
    on_ray = T[:3, 3] + ray * (1 - 0.02 / np.linalg.norm(ray))
    to_trocar = scene.instruments[0].base_p_trocar - on_ray
    tips[0] = on_ray - 0.03 * to_trocar / np.linalg.norm(to_trocar)  # its shaft then crosses the ray at on_ray
    f, labels = _render(rig, tips)
    assert labels[1].visibility == HIDDEN
    assert labels[0].visibility == VISIBLE
    # and without the occluder it is visible
    tips[0] = far_tips(sc)[0]
    assert _render(rig, tips)[1][1].visibility == VISIBLE


def test_tip_outside_the_image(rig):
    sc, *_ = rig
    f, labels = _render(rig, far_tips(sc))
    assert [lab.visibility for lab in labels] == [OUTSIDE] * 3
    assert all(lab.box is None for lab in labels)


def test_centroid_is_the_mean_of_the_visible_jaw_pixels_near_the_keypoint(rig):
    sc, scene, r, cam, T = rig
    tips = far_tips(sc)
    tips[0] = tips_at(sc, 0.0)[0]
    f, labels = _render(rig, tips)
    lab = labels[0]
    rows, cols = np.nonzero((f.instrument == 0) & f.tip_region)
    assert lab.pixels == len(rows)
    assert lab.centroid == pytest.approx((cols.mean(), rows.mean()))
    u, v, w, h = lab.box
    cu, cv = lab.centroid
    assert abs(cu - u) <= w / 2 and abs(cv - v) <= h / 2
    # the 2-D centroid is not the image of the 3-D centre (perspective), but near it
    assert np.hypot(cu - lab.uv[0], cv - lab.uv[1]) < 0.25 * max(w, h)

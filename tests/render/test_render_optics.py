"""Optical effects: defocus grows with |1/d − 1/d_foc|; the others are switchable and seeded."""

import numpy as np
import pytest

from render_testkit import far_tips, initial_base_T_cam, ivd
from scopepilot.render.optics import OpticsConfig, apply_optics, defocus
from scopepilot.render.renderer import EndoscopeRenderer
from scopepilot.render.scene import EndoscopeScene
from scopepilot.vision.sharpness import laplacian_variance


@pytest.fixture(scope="module")
def tissue_frame():
    sc = ivd()
    scene = EndoscopeScene(sc)
    T = initial_base_T_cam(sc)
    scene.pose(T, far_tips(sc))
    with EndoscopeRenderer(scene) as r:
        f = r.render()
    return f, sc.camera.pinhole()


def test_defocus_sharpness_falls_monotonically_with_defocus(tissue_frame):
    f, cam = tissue_frame
    d = float(np.median(f.depth[np.isfinite(f.depth)]))  # the tissue, ~0.10 m away
    d_focs = [d, d * 0.9, d * 0.75, d * 0.6, d * 0.45, d * 0.3]  # |1/d − 1/d_foc| increasing
    gaps = [abs(1 / d - 1 / x) for x in d_focs]
    assert np.all(np.diff(gaps) > 0)
    roi = (200, 150, 240, 180)
    sharp = [laplacian_variance(defocus(f.bgr, f.depth, x, strength=0.25), roi) for x in d_focs]
    assert np.all(np.diff(sharp) < 0), sharp
    assert sharp[-1] < 0.3 * sharp[0]
    # focused on the tissue itself the image is (nearly) untouched
    assert np.abs(defocus(f.bgr, f.depth, d, 0.25).astype(int) - f.bgr).mean() < 1.0


def test_defocus_is_symmetric_in_inverse_distance(tissue_frame):
    """Equal |1/d − 1/d_foc| before and behind the surface gives equal blur."""
    f, cam = tissue_frame
    flat = np.full(f.depth.shape, 0.1, np.float32)
    near = defocus(f.bgr, flat, 1 / (1 / 0.1 + 4.0), 0.5)
    far = defocus(f.bgr, flat, 1 / (1 / 0.1 - 4.0), 0.5)
    roi = (100, 100, 400, 280)
    assert laplacian_variance(near, roi) == pytest.approx(laplacian_variance(far, roi), rel=1e-3)


def test_effects_are_switchable_and_seeded(tissue_frame):
    f, cam = tissue_frame
    off = OpticsConfig(specular=False)
    assert np.array_equal(apply_optics(f.bgr, f.depth, off, np.random.default_rng(0)), f.bgr)
    for key in ("smoke", "noise", "motion_blur"):
        cfg = OpticsConfig(**{"specular": False, key: True}, motion_px=(12.0, 4.0))
        a = apply_optics(f.bgr, f.depth, cfg, np.random.default_rng(1))
        b = apply_optics(f.bgr, f.depth, cfg, np.random.default_rng(1))
        assert np.array_equal(a, b), key
        assert np.abs(a.astype(int) - f.bgr).mean() > 0.5, key
    blurred = apply_optics(f.bgr, f.depth, OpticsConfig(specular=False, motion_blur=True, motion_px=(12.0, 4.0)), None)
    assert laplacian_variance(blurred) < 0.7 * laplacian_variance(f.bgr)
    smoky = apply_optics(f.bgr, f.depth, OpticsConfig(specular=False, smoke=True, smoke_density=20.0), np.random.default_rng(1))
    assert smoky.std() < f.bgr.std()  # the veil lowers the contrast
    # specular highlights: bright glints where the tissue faces the lens, seeded, and refused without intrinsics
    glossy = apply_optics(f.bgr, f.depth, OpticsConfig(), np.random.default_rng(2), camera=cam)
    assert np.array_equal(glossy, apply_optics(f.bgr, f.depth, OpticsConfig(), np.random.default_rng(2), camera=cam))
    brighter = glossy.astype(int).sum(axis=2) - f.bgr.astype(int).sum(axis=2)
    assert (brighter > 150).sum() > 100 and (brighter >= 0).all()
    with pytest.raises(ValueError, match="camera intrinsics"):
        apply_optics(f.bgr, f.depth, OpticsConfig(), None)

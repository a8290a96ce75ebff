import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from scopepilot.camera import PinholeCamera

CAM = PinholeCamera.from_hfov(640, 480, math.radians(70))


def test_focal_length_from_field_of_view():
    # 70° across 640 px: f = 320 / tan(35°)
    assert CAM.fu == pytest.approx(320 / math.tan(math.radians(35)))
    assert CAM.half_diagonal == pytest.approx(400.0)


@given(st.floats(-300, 300), st.floats(-220, 220), st.floats(0.01, 1.0))
def test_backprojection_inverts_projection(du, dv, depth):
    uv = np.array([CAM.u0 + du, CAM.v0 + dv])
    p = CAM.backproject(uv, depth)
    assert p[2] == pytest.approx(depth)
    np.testing.assert_allclose(CAM.project(p), uv, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(CAM.bearing(uv)), 1.0)


def test_points_behind_the_lens_have_no_image():
    uv = CAM.project(np.array([[0.0, 0.0, -0.1], [0.01, 0.0, 0.0]]))
    assert np.all(np.isnan(uv))
    assert not CAM.in_image(uv).any()


def test_in_image_border():
    assert CAM.in_image(np.array([0.0, 0.0])) and CAM.in_image(np.array([640.0, 480.0]))
    assert not CAM.in_image(np.array([641.0, 10.0]))
    assert not CAM.in_image(np.array([10.0, 10.0]), margin=20)


def test_invalid_camera_is_rejected():
    with pytest.raises(ValueError, match="field of view"):
        PinholeCamera.from_hfov(640, 480, 4.0)
    with pytest.raises(ValueError, match="image size"):
        PinholeCamera(width=0, height=480, fu=1, fv=1, u0=0, v0=0)

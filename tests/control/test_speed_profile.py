import numpy as np
import pytest
from hypothesis import given, strategies as st
from pydantic import ValidationError

from scopepilot.control import SpeedProfile

profiles = st.builds(
    SpeedProfile,
    kind=st.sampled_from(["exponential", "linear", "smoothstep"]),
    r_px=st.floats(5, 150),
    R_px=st.floats(160, 400),
    v_max=st.floats(0.01, 0.3),
    K=st.floats(0.05, 9.9),
)


@given(profiles)
def test_dead_zone_and_saturation(p):
    assert p.speed(0.0) == 0.0 and p.speed(p.r_px) == 0.0
    assert p.speed(p.R_px) == pytest.approx(p.v_max) and p.speed(10 * p.R_px) == p.v_max


@given(profiles)
def test_continuous_and_strictly_increasing_between_r_and_R(p):
    d = np.linspace(p.r_px, p.R_px, 2001)
    v = np.array([p.speed(x) for x in d])
    assert np.all(np.diff(v) > 0)
    # continuity: no jump larger than the steepest slope allows (the exponential is steepest at r)
    slope = p.v_max / (p.R_px - p.r_px) * max(3.0, p.K / (1 - np.exp(-p.K)))
    assert np.max(np.diff(v)) <= slope * (d[1] - d[0]) * 1.01
    np.testing.assert_allclose(p.speeds(d), v, rtol=1e-12, atol=1e-15)


def test_small_K_tends_to_the_linear_profile():
    exp = SpeedProfile(kind="exponential", r_px=50, R_px=150, v_max=0.1, K=1e-4)
    lin = SpeedProfile(kind="linear", r_px=50, R_px=150, v_max=0.1)
    for d in (60, 100, 140):
        assert exp.speed(d) == pytest.approx(lin.speed(d), rel=1e-3)


def test_radii_must_be_ordered():
    with pytest.raises(ValidationError, match="R_px .* must be larger than r_px"):
        SpeedProfile(r_px=200, R_px=100)
    with pytest.raises(ValidationError, match="K"):
        SpeedProfile(K=12)

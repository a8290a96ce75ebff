"""The direction D.2, the weights, and Theorem 1 (DESIGN.md §9) through the discrete closed loop."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from scenario_helpers import scenario_dict, static_instrument
from scopepilot.camera import PinholeCamera
from scopepilot.control import SpeedProfile, direction, directions, image_tracking_velocity, tracking_velocity
from scopepilot.control import SpaceVectorParams, tracking_weights
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.sim.scenario import scenario_from_dict

points = st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(0.01, 0.2)).map(np.array)


@given(points)
def test_direction_is_unit_perpendicular_and_equals_c2(p):
    n = direction(p)
    if np.hypot(p[0], p[1]) < 1e-9:
        return
    assert np.linalg.norm(n) == pytest.approx(1.0)
    assert n @ p == pytest.approx(0.0, abs=1e-12)
    c2 = np.cross(np.cross([0, 0, 1.0], p), p)
    np.testing.assert_allclose(n, c2 / np.linalg.norm(c2), atol=1e-12)
    assert n[2] <= 0  # D.2's minus sign: the lens also backs off a little
    np.testing.assert_allclose(directions(p[None])[0], n, atol=1e-15)


def test_direction_is_zero_on_the_optical_axis():
    np.testing.assert_array_equal(direction(np.array([0.0, 0.0, 0.1])), np.zeros(3))


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=5), st.lists(st.floats(0.0, 5.0), min_size=5, max_size=5))
def test_weights_are_non_negative_and_sum_to_one(conf, prio):
    n = len(conf)
    for mode in ("equal", "priority"):
        g = tracking_weights(np.array(prio[:n]), np.array(conf), n, mode)
        assert np.all(g >= 0) and g.sum() == pytest.approx(1.0)


def test_priority_weights_are_proportional():
    g = tracking_weights(np.array([2.0, 1.0]), np.array([0.5, 0.5]), 2, "priority")
    np.testing.assert_allclose(g, [2 / 3, 1 / 3])


def test_weighted_sum_of_instruments():
    prof = SpeedProfile(r_px=10, R_px=20, v_max=0.1)
    p = np.array([[0.02, 0.0, 0.05], [-0.01, 0.03, 0.08]])
    v = tracking_velocity(p, np.array([100.0, 100.0]), np.array([0.25, 0.75]), prof)
    np.testing.assert_allclose(v, 0.1 * (0.25 * direction(p[0]) + 0.75 * direction(p[1])), atol=1e-15)


def test_vision_law_needs_no_depth_and_rejects_nan():
    cam = PinholeCamera.from_hfov(640, 480, math.radians(70))
    params = SpaceVectorParams(profile=SpeedProfile(r_px=30, R_px=150, v_max=0.1))
    uv = np.array([[500.0, 100.0]])
    p = cam.backproject(uv, 0.07)
    v_px = image_tracking_velocity(cam, uv, np.array([1.0]), params)
    v_3d = tracking_velocity(p, cam.distance_from_centre(uv), np.array([1.0]), params.profile)
    np.testing.assert_allclose(v_px, v_3d, atol=1e-15)
    with pytest.raises(ValueError, match="NaN"):
        image_tracking_velocity(cam, np.array([[np.nan, 1.0]]), np.array([1.0]), params)


# ---------------------------------------------------------------------------- Theorem 1
def _world_point(uv, depth):
    """Base-frame position that the IV-C starting camera sees at pixel uv and depth."""
    from scopepilot.robot.rcm import RcmGeometry

    geom = RcmGeometry(p_rcm=np.array([0.25, -0.25, -0.061]), L=0.2)
    T = np.array([[0, -1, 0, 0.25], [-1, 0, 0, -0.25], [0, 0, -1, 0.05], [0, 0, 0, 1.0]])
    cam = PinholeCamera.from_hfov(640, 480, math.radians(70))
    T_cam = geom.lens_state(T).base_T_cam
    return T_cam[:3, :3] @ cam.backproject(np.asarray(uv, float), depth) + T_cam[:3, 3]


def _tracking_only(instruments, duration, dt, v_max=0.1):
    ctrl = {"kind": "space-vector", "tracking": {"profile": {"r_px": 60, "R_px": 200, "v_max": v_max, "K": 3}},
            "depth": {"enabled": False}}
    return scenario_from_dict(scenario_dict(instruments=instruments, controller=ctrl, duration=duration, dt=dt))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(0, 2 * math.pi), st.floats(65, 235), st.floats(0.05, 0.12))
def test_theorem1_static_tip_outside_r_gets_closer_monotonically(angle, d0, depth):
    uv = (320 + d0 * math.cos(angle), 240 + d0 * math.sin(angle))
    sc = _tracking_only([static_instrument("tip", _world_point(uv, depth))], duration=0.6, dt=0.002)
    res = ClosedLoopSimulator(sc).run()
    d = res.timeseries["tip_d"][:, 0]
    r = 60.0
    outside = d[:-1] > r
    assert np.all(np.diff(d)[outside] < 1e-9), "the distance grew while the tip was outside r"
    assert d[0] == pytest.approx(d0, abs=1e-6)
    assert d[-1] <= r + 0.5 * (d0 - r), "the excess over r did not even halve in 0.6 s"
    assert d[-1] >= r - 1e-6, "the camera overshot into the dead zone"
    assert not res.timeseries["speed_limited"].any() and not res.timeseries["unreachable"].any()


def test_static_tip_inside_r_leaves_the_camera_still():
    sc = _tracking_only([static_instrument("tip", _world_point((350, 260), 0.08))], duration=0.3, dt=0.002)
    res = ClosedLoopSimulator(sc).run()
    p = res.timeseries["p_cam"]
    assert np.max(np.abs(p - p[0])) < 1e-12


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(0, 2 * math.pi), st.floats(0, 190), st.floats(0.07, 0.11),
       st.lists(st.tuples(st.floats(0.002, 0.02), st.floats(0.5, 8.0), st.floats(0, 2 * math.pi)),
                min_size=3, max_size=3),
       st.floats(0.3, 0.9))
def test_theorem1_tip_slower_than_vmax_cannot_escape_R(angle, d0, depth, axes, speed_share):
    v_max = 0.1
    uv = (320 + d0 * math.cos(angle), 240 + d0 * math.sin(angle))
    start = _world_point(uv, depth)
    # scale the sinusoids so that the tip's speed bound Σ|A·ω| (all axes combined) is speed_share·V_max
    raw = math.sqrt(sum((a * w) ** 2 for a, w, _ in axes))
    k = speed_share * v_max / raw
    traj = {"kind": "sinusoids"}
    for ax, (a, w, ph), s in zip("xyz", axes, start):
        # offset chosen so that the tip starts exactly at `start` (sin(ph) at t = 0)
        traj[ax] = {"offset": float(s - k * a * math.sin(ph)), "terms": [{"amplitude": k * a, "omega": w, "phase": ph}]}
    sc = _tracking_only([{"name": "tip", "trajectory": traj}], duration=1.0, dt=0.0005, v_max=v_max)
    assert sc.instruments[0].trajectory.max_speed() <= v_max * 0.9 + 1e-12
    res = ClosedLoopSimulator(sc).run()
    d = res.timeseries["tip_d"][:, 0]
    # one control step can carry the tip past R by at most its image speed × dt (< 1 px here)
    assert np.nanmax(d) <= 200.0 + 1.0

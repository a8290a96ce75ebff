"""The one control loop: the controller runs every period, with or without tips; one observation for all.

The three defects of the two old loops, each tested: (a) with no detection the depth band
and the insertion safety still act; (b) ``d_obj`` is the same weighted mean on geometric
truth and through the rendered view; (c) class priority reaches the controller through the
rendered view.
"""

from __future__ import annotations

import numpy as np
import pytest

from test_runtime_loop_kit import Blind, Rig, ivd, weighted_depth
from scopepilot.runtime.loop import Controller
from scopepilot.runtime.sources import NO_TIPS, Observation
from scopepilot.runtime.states import Cause, MotionMode, State
from scopepilot.sim.loop import ClosedLoopSimulator

# where each controller's depth control brings a lens that is too shallow (m)
BAND_LOW = {"space-vector": 0.05,  # L_1 of IV-D, the lower edge of the Theorem 2 band
            "aehr": 0.04}  # d_safe_min of IV-D's AEHR alternative


# ---------------------------------------------------------------- (a) no detection, the depth control still acts
@pytest.mark.parametrize("controller", ["space-vector", "aehr"])
def test_with_no_detection_for_1_s_the_vision_loop_brings_the_lens_back_into_the_band(controller):
    pytest.importorskip("mujoco")
    from scopepilot.sim.vision_loop import VisionLoopSimulator

    sc = ivd(insertion=0.022, duration=1.0)  # 22 mm: below L_1 (50 mm) and d_safe_min (40 mm)
    res = VisionLoopSimulator(sc, Blind(), controller=controller).run()
    ts = res.timeseries
    assert res.metrics["status"] == "ok" and res.metrics["frames_rendered"] == 30
    assert ts["held"].all()  # not one tip reached the controller in the whole second
    ins = ts["insertion"]
    assert ins[0] == pytest.approx(0.022, abs=1e-9)
    assert np.all(np.diff(ins) >= -1e-12)  # the depth control only advances it
    assert ins[-1] >= BAND_LOW[controller] - 1e-3  # back at the band's edge within the second
    assert np.isnan(ts["track_uv"]).all()  # and nothing was tracked: the lateral command stayed zero
    assert np.abs(ts["v_track_cam"]).max() == 0.0


@pytest.mark.parametrize("controller", ["space-vector", "aehr"])
def test_in_holding_the_tracking_stops_and_the_depth_band_and_insertion_safety_act(controller):
    # slow depth control, so that the lens is still outside the band once the tips are lost
    rig = Rig(ivd(insertion=0.022, depth_v_max=0.005, safe_v_max=0.005), controller=controller)
    rig.run(0.2)  # tips seen: tracking
    rig.source.faults.stall()  # the camera delivers nothing more
    periods = rig.run(1.2)
    holding = [p for p in periods if p.state is State.HOLDING]
    assert holding and rig.log.events[-1].cause is Cause.STALE_FRAME
    assert 0.36 <= holding[0].t <= 0.41  # the last frame (taken by 0.2 s) passed stale_frame_s = 0.2 s of age
    for p in holding:
        assert p.mode is MotionMode.HOLD and p.controller_input is NO_TIPS
        assert p.command is not None and np.all(p.command.v_track_cam == 0.0)
        assert p.command.axial_speed > 0.0  # advancing towards the band
    ins = [p.measured.scope.insertion for p in holding]
    assert ins[-1] - ins[0] > 0.004  # 5 mm/s (10 mm/s for AEHR's η_safe·v) over the ~1 s held
    assert ins[-1] < BAND_LOW[controller]  # still short of it: it was the hold that moved it


def test_the_controller_runs_every_period_that_may_move():
    calls = []
    rig = Rig(ivd(duration=0.5))
    law = rig.loop.controller.law
    rig.loop.controller.law = lambda *a: calls.append(a[0].count) or law(*a)
    periods = rig.run(0.3)
    assert len(calls) == len(periods)  # before the first frame (hold) and after it (track)
    assert calls[0] == 0 and max(calls) == 3
    assert periods[0].mode is MotionMode.HOLD and periods[-1].mode is MotionMode.TRACK


# ---------------------------------------------------------------- (b) d_obj: one weighted mean
def test_d_obj_is_the_same_weighted_mean_on_geometric_truth_and_through_the_rendered_view():
    pytest.importorskip("mujoco")
    from scopepilot.sim.vision_loop import VisionLoopSimulator, make_perception

    priorities = np.array([2.0, 4.0, 0.5])
    sc = ivd(duration=0.2, priorities=priorities, weighting="priority")
    geo = ClosedLoopSimulator(sc).run().timeseries
    vis = VisionLoopSimulator(sc, make_perception("mask")).run().timeseries
    for ts in (geo, vis):
        want = [weighted_depth(z, priorities) for z in ts["tip_depth"]]
        np.testing.assert_allclose(ts["d_obj"], want, rtol=0, atol=1e-15)
    assert vis["d_obj"][0] == geo["d_obj"][0]  # same lens, same tips, same number
    plain = float(np.mean(geo["tip_depth"][0]))
    assert abs(geo["d_obj"][0] - plain) > 5e-4  # the weights matter here: a plain mean differs by > 0.5 mm


def test_the_observation_is_built_once_with_the_controllers_weights():
    from scopepilot.camera.pinhole import PinholeCamera

    cam = PinholeCamera.from_hfov(640, 480, np.radians(70))
    uv = np.array([[420.0, 240.0], [320.0, 340.0]])
    obs = Observation.build(cam, 1.5, uv, "priority", confidence=np.array([0.5, 1.0]), priority=np.array([2.0, 1.0]),
                            cam_p=np.array([[0.01, 0.0, 0.08], [0.0, 0.01, 0.06]]))
    np.testing.assert_allclose(obs.weights, [0.5, 0.5])
    np.testing.assert_allclose(obs.fused_uv, [370.0, 290.0])
    assert obs.d_obj == pytest.approx(0.07)
    np.testing.assert_allclose(obs.d_px, [100.0, 100.0])
    np.testing.assert_allclose(obs.bearings[:, 2], 1.0)
    assert obs.bearings is obs.bearings  # computed once
    assert obs.tips.priority is not None and obs.capture_time == 1.5


# ---------------------------------------------------------------- (c) priority through the rendered view
def test_class_priority_reaches_the_controller_through_the_rendered_view():
    pytest.importorskip("mujoco")
    from scopepilot.sim.vision_loop import VisionLoopSimulator, make_perception

    priorities = [2.0, 4.0, 0.5]
    sim = VisionLoopSimulator(ivd(duration=0.3, priorities=priorities, weighting="priority"), make_perception("mask"))
    seen = []
    law = sim.law
    sim.law = lambda obs, *a: seen.append(obs.priority) or law(obs, *a)
    assert sim.run().metrics["status"] == "ok"
    with_tips = [p for p in seen if p is not None and len(p)]
    assert len(with_tips) > 50
    assert all(set(p.tolist()) <= set(priorities) for p in with_tips)  # never the default 1.0 of an unknown tip
    assert any(sorted(p.tolist()) == sorted(priorities) for p in with_tips)


def test_a_controller_keeps_its_memory_between_periods():
    rig = Rig(ivd(duration=0.1))
    c = rig.loop.controller
    assert isinstance(c, Controller)
    rig.run(0.1)
    assert c.memory is rig.log.periods[-1].command.memory

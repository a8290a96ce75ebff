"""The closed loop through rendered frames and perception."""

import numpy as np
import pytest
from typer.testing import CliRunner

from render_testkit import ivd
from scopepilot.cli import app
from scopepilot.render.perception import PerceivedTips
from scopepilot.sim.vision_loop import VisionLoopConfig, VisionLoopSimulator, make_perception


def _short(sc, duration):
    return type(sc).model_validate({**sc.model_dump(), "duration": duration})


def test_vision_loop_keeps_tips_inside_R():
    sc = _short(ivd(), 2.0)
    res = VisionLoopSimulator(sc, make_perception("mask"), config=VisionLoopConfig(camera_rate=30.0)).run()
    m = res.metrics
    assert m["status"] == "ok"
    assert m["inside_R_fraction"] >= 0.95
    assert m["frames_rendered"] == 60
    assert 0.6 <= m["detection_recall"] <= 1.0
    assert m["tip_error_median_px"] < 25.0
    assert m["perception_latency_ms"] == pytest.approx(50.0)
    assert m["rcm_error_max_m"] < 1e-9


class _Blind:
    """Sees nothing for the first 0.5 s, then reports one tip far right of the centre."""

    name = "scripted"

    def __init__(self):
        self.calls = 0

    def __call__(self, frame):
        self.calls += 1
        if self.calls <= 15:
            return PerceivedTips(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 4)))
        return PerceivedTips(np.array([[600.0, 240.0]]), np.array([0.9]), np.array([[600.0, 240.0, 20, 20]]))


def test_lens_holds_still_without_detection_and_latency_delays_the_reaction():
    sc = _short(ivd(), 1.0)
    res = VisionLoopSimulator(sc, _Blind(), config=VisionLoopConfig(camera_rate=30.0, latency=0.1)).run()
    ts = res.timeseries
    p = ts["p_cam"]
    first_seen = 15 / 30.0  # frame 15 is the first with a tip
    react = first_seen + 0.1
    before = ts["t"] < react - 1e-9
    assert ts["held"][before].all() and not ts["held"][~before].any()
    assert np.ptp(p[before], axis=0).max() < 1e-9  # not a micrometre of motion while blind
    assert np.linalg.norm(p[-1] - p[0]) > 1e-3  # then it moves towards the tip


def test_cli_vision_rejects_unknown_perception(tmp_path):
    res = CliRunner().invoke(app, ["simulate", "--vision", "--perception", "psychic", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "unknown perception 'psychic'" in " ".join(res.output.split())


def test_vision_loop_brings_tips_that_start_outside_R_back_inside():
    """Instruments shifted 30 mm along base y start beyond R, in the image (a still camera would leave them there)."""
    raw = ivd().model_dump()
    raw["duration"] = 2.5
    for inst in raw["instruments"]:
        inst["trajectory"]["y"]["offset"] += 0.03
    sc = type(ivd()).model_validate(raw)
    res = VisionLoopSimulator(sc, make_perception("mask")).run()
    ts, R = res.timeseries, res.metrics["R_px"]
    assert np.nanmin(ts["tip_d"][0]) > R  # every tip starts outside R
    late = ts["t"] >= 1.0
    inside = np.all(ts["tip_d"][late] <= R, axis=1)
    assert inside.mean() >= 0.95
    assert res.metrics["inside_R_fraction"] > 0.5


class _NoPerception:
    name = "none"
    needs_segmentation = False

    def __call__(self, frame):
        return PerceivedTips(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 4)))


def test_shipped_detector_closes_the_loop_where_a_frozen_camera_loses_the_tip():
    """IV-A's instrument leaves R within 3 s if the camera does not follow; with the shipped
    detector and Algorithm B on the rendered colour image alone, the loop keeps it inside."""
    from scopepilot.sim.scenario import builtin_scenario

    sc = _short(builtin_scenario("IV-A"), 3.0)
    frozen = VisionLoopSimulator(sc, _NoPerception()).run().metrics
    assert frozen["inside_R_fraction"] < 0.6
    m = VisionLoopSimulator(sc, make_perception("detector")).run().metrics
    assert m["status"] == "ok" and m["perception"] == "detector"
    assert m["inside_R_fraction"] >= 0.95
    assert m["detection_recall"] >= 0.6
    assert m["barycenter_error_median_px"] <= 3.0
    assert m["frames_evaluated"] == 30 and m["frames_rendered"] == 90


class _Flicker:
    """The mask perception, but the right-most tip is missed on every other frame after the second."""

    name = "flicker"
    needs_segmentation = True

    def __init__(self):
        self.inner = make_perception("mask")
        self.calls = 0

    def __call__(self, frame):
        p = self.inner(frame)
        self.calls += 1
        if self.calls > 2 and self.calls % 2 == 0 and p.count:
            keep = np.arange(p.count) != np.argmax(p.uv[:, 0])
            p = PerceivedTips(p.uv[keep], p.confidence[keep], p.boxes[keep])
        return p


@pytest.mark.parametrize("hold, seen_on_missed_frames", [(0.0, 2), (0.3, 3)])
def test_a_tip_missed_every_other_frame_is_held_for_the_controller(hold, seen_on_missed_frames):
    from scopepilot.vision.tip_tracks import TipTrackConfig

    sc = _short(ivd(), 0.5)
    cfg = VisionLoopConfig(camera_rate=30.0, latency=0.0, tracks=TipTrackConfig(hold_s=hold))
    ts = VisionLoopSimulator(sc, _Flicker(), config=cfg).run().timeseries
    late = ts["t"] > 3 / 30.0
    frame = np.floor(ts["t"][late] * 30.0 + 1e-9).astype(int)
    missed = frame % 2 == 1  # the loop's 4th, 6th, ... perception call: frames 3, 5, ...
    assert np.all(ts["detections"][late][missed] == 2)
    assert np.all(ts["detections"][late][missed] + ts["tips_held"][late][missed] == seen_on_missed_frames)
    assert np.all(ts["tips_held"][late][~missed] == 0)

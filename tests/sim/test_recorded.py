"""Replaying real EndoVis'15 tip motion in a scenario's geometry."""

import json
import math

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.robot.registry import get_robot
from scopepilot.sim.loop import ClosedLoopSimulator, initial_joints
from scopepilot.sim.recorded import endovis_track, replay_scenario, track_to_waypoints
from scopepilot.sim.scenario import builtin_scenario, scenario_from_dict


@pytest.fixture(scope="module")
def train1(shared_dir):
    path = shared_dir / "data" / "endovis15-pose" / "train_labels" / "train1_labels.json"
    if not path.is_file():
        pytest.skip(f"EndoVis'15 labels not found at {path} (CI has ../shared beside the clone)")
    return path


def test_track_is_every_labelled_headpoint_of_the_tool(train1):
    track, w, h = endovis_track(train1, "tool1")
    assert (w, h) == (720, 576)
    expected = []
    for entry in json.loads(train1.read_text()):
        pts = [a for a in entry["annotations"] if a.get("class") == "HeadPoint" and a.get("id") == "tool1"]
        if pts:
            expected.append((pts[0]["x"], pts[0]["y"]))
    np.testing.assert_allclose(track[:, 1:], expected)
    steps = np.diff(track[:, 0]) * 25
    np.testing.assert_allclose(steps, np.round(steps))  # whole frames at 25 frames/s
    assert track[0, 0] == 0.0


def test_waypoints_reproduce_the_recorded_pixel_path_in_the_initial_camera(train1):
    sc = builtin_scenario("IV-C")
    track, w, h = endovis_track(train1, "tool2")
    pts = track_to_waypoints(track, w, h, sc, depth=0.07)
    arm = get_robot("ur3")
    T = sc.geometry().lens_state(arm.fkine(initial_joints(sc, arm))).base_T_cam
    cam = sc.camera.pinhole()
    uv = cam.project((pts[:, 1:] - T[:3, 3]) @ T[:3, :3])
    scale = 640 / 720  # same field of view, other image width
    np.testing.assert_allclose(uv[:, 0] - 320, (track[:, 1] - 360) * scale, atol=1e-9)
    np.testing.assert_allclose(uv[:, 1] - 240, (track[:, 2] - 288) * scale, atol=1e-9)


def test_space_vector_law_keeps_the_real_tip_in_view(train1):
    sc = builtin_scenario("IV-C")
    track, w, h = endovis_track(train1, "tool1")
    short = track[track[:, 0] <= 12.0]
    raw = replay_scenario(sc, {"tool1": track_to_waypoints(short, w, h, sc, 0.07)}, "replay", "test")
    res = ClosedLoopSimulator(scenario_from_dict(raw)).run()
    assert res.metrics["inside_R_fraction"] >= 0.95 and res.metrics["rcm_error_max_m"] < 1e-12


def test_cli_writes_a_valid_scenario_and_names_a_missing_tool(train1, tmp_path):
    runner = CliRunner()
    out = tmp_path / "replay.yaml"
    r = runner.invoke(app, ["scenario", "from-endovis", str(train1), "--tool", "tool2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    raw = yaml.safe_load(out.read_text())
    assert raw["instruments"][0]["trajectory"]["kind"] == "waypoints"
    assert scenario_from_dict(raw).duration == pytest.approx(raw["instruments"][0]["trajectory"]["points"][-1][0])
    r = runner.invoke(app, ["scenario", "from-endovis", str(train1), "--tool", "tool4", "--out", str(out)])
    assert r.exit_code == 2 and "tool4" in r.output

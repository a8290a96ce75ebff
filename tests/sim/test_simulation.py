"""Closed-loop runs: metrics against an independent computation, reach warnings, partial results, CLI."""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from scenario_helpers import scenario_dict, static_instrument
from scopepilot.cli import app
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.sim.scenario import builtin_scenario, scenario_from_dict
from scopepilot.sim.timeseries import read_csv

runner = CliRunner()


@pytest.fixture(scope="module")
def ivc_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ivc")
    result = runner.invoke(app, ["simulate", "--scenario", "IV-C", "--robot", "ur3", "--duration", "1.5",
                                 "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out, result.output


def test_simulate_writes_every_output(ivc_run):
    out, output = ivc_run
    for name in ("metrics.json", "timeseries.csv", "pixel_distance.png", "image_paths.png", "lens_path_3d.png",
                 "joints.png", "report.html"):
        assert (out / name).stat().st_size > 0, name
    assert f"report: {out / 'report.html'}" in output


def test_metrics_match_an_independent_computation_from_the_time_series(ivc_run):
    import roboticstoolbox as rtb

    out, _ = ivc_run
    m = json.loads((out / "metrics.json").read_text())
    ts = read_csv(out / "timeseries.csv")
    n = len(ts["t_s"])
    assert m["steps"] == n == 750 and m["duration_s"] == pytest.approx(1.5)
    track = ts["track_d_px"]
    assert m["pixel_error_mean_px"] == pytest.approx(track.mean(), rel=1e-6)
    assert m["pixel_error_p98_px"] == pytest.approx(np.percentile(track, 98), rel=1e-6)
    d = np.stack([ts["P1_d_px"], ts["P2_d_px"]], axis=1)
    assert m["inside_R_fraction"] == pytest.approx(np.mean(np.all(d <= 200, axis=1)))
    u = np.stack([ts["P1_u_px"], ts["P2_u_px"]], axis=1)
    v = np.stack([ts["P1_v_px"], ts["P2_v_px"]], axis=1)
    assert m["in_view_fraction"] == pytest.approx(np.mean(np.all((u >= 0) & (u <= 640) & (v >= 0) & (v <= 480), axis=1)))
    lens = np.stack([ts["lens_x_m"], ts["lens_y_m"], ts["lens_z_m"]], axis=1)
    assert m["camera_path_m"] == pytest.approx(np.sum(np.linalg.norm(np.diff(lens, axis=0), axis=1)), rel=1e-6)
    # RCM error from the joints, with roboticstoolbox-python's own UR3 model
    ur3 = rtb.models.DH.UR3()
    rcm = np.array([0.25, -0.25, -0.061])
    q = np.stack([ts[f"q{i}_rad"] for i in range(1, 7)], axis=1)
    errs = []
    for qk in q:
        T = ur3.fkine(qk).A
        r = rcm - T[:3, 3]
        z = T[:3, 2]
        errs.append(np.linalg.norm(r - (r @ z) * z))
    assert max(errs) < 1e-7  # the CSV holds 9 significant digits of q
    assert m["rcm_error_max_m"] < 1e-12
    qd = np.stack([ts[f"qd{i}_rad_s"] for i in range(1, 7)], axis=1)
    limit = np.array([np.pi] * 3 + [2 * np.pi] * 3)
    assert m["joint_limit_violations"] == int(np.sum(np.any(np.abs(qd) > limit, axis=1)))
    for key in ("scenario", "robot", "controller", "unreachable_steps", "wall_time_s", "realtime_factor"):
        assert key in m
    assert m["scenario"] == "IV-C" and m["robot"] == "ur3" and m["controller"] == "space-vector"


def test_f2_brings_the_instrument_into_view():
    # F2 starts with the instrument outside the image (about (−403, −326) px from the centre)
    sc = builtin_scenario("F2")
    res = ClosedLoopSimulator(sc).run()
    ts = res.timeseries
    d0 = ts["tip_d"][0, 0]
    assert d0 == pytest.approx(math.hypot(403.2, 326.4), abs=1.0)
    assert not np.all(sc.camera.pinhole().in_image(ts["tip_uv"][0]))
    k = np.flatnonzero(ts["tip_d"][:, 0] <= 200)[0]
    assert ts["t"][k] < 0.5  # inside R within half a second
    assert res.metrics["rcm_error_max_m"] < 1e-12 and res.metrics["joint_limit_violations"] == 0


def test_out_of_reach_is_warned_and_counted_never_reported_as_reached():
    x = 0.46  # the trocar at the edge of the UR3's reach; the tip pulls the flange outwards
    d = scenario_dict(rcm=[x, 0.0, -0.061],
                      initial_flange_pose={"rotation": [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], "translation": [x, 0.0, 0.05]},
                      instruments=[static_instrument("far", [x - 0.10, 0.0, -0.216])], duration=1.0)
    res = ClosedLoopSimulator(scenario_from_dict(d)).run()
    m = res.metrics
    assert m["unreachable_steps"] > 0 and res.warnings
    assert any("out of reach" in w and "t = " in w for w in res.warnings)
    assert m["joint_limit_violations"] == 0 and m["rcm_error_max_m"] < 1e-12
    # every logged pose is one the arm really has: recompute the lens from the joints
    sim = ClosedLoopSimulator(scenario_from_dict(d))
    q = res.timeseries["q"]
    for k in range(0, len(q), 50):
        np.testing.assert_allclose(sim.geometry.lens_state(sim.robot.fkine(q[k])).p_cam, res.timeseries["p_cam"][k],
                                   atol=1e-12)


def test_a_run_that_fails_half_way_keeps_its_partial_results(tmp_path):
    from scopepilot.sim.output import write_run

    calls = {"n": 0}
    sim = ClosedLoopSimulator(builtin_scenario("IV-C"))
    real = sim.law

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 200:
            raise RuntimeError("controller crashed")
        return real(*args, **kwargs)

    sim.law = failing
    res = sim.run()
    assert res.error and "controller crashed" in res.error and "t = 0.398" in res.error
    assert res.metrics["steps"] == 199 and res.metrics["status"] == "failed"
    write_run(res, tmp_path)
    assert len(read_csv(tmp_path / "timeseries.csv")["t_s"]) == 199
    assert json.loads((tmp_path / "metrics.json").read_text())["status"] == "failed"


def test_cli_reports_a_bad_scenario_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nrcm: [1, 2]\n")
    result = runner.invoke(app, ["simulate", "--scenario-file", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "rcm" in result.output


def test_mycobot_runs_the_same_scenario(tmp_path):
    result = runner.invoke(app, ["simulate", "--scenario", "IV-E", "--robot", "mycobot_pro600", "--duration", "0.5",
                                 "--no-figures", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["robot"] == "mycobot_pro600" and m["joint_limit_violations"] == 0 and m["rcm_error_max_m"] < 1e-12

"""AEHR (C1, C4, priorities), the IBVS baseline, the safety layer under every controller, and compare."""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from pydantic import ValidationError
from typer.testing import CliRunner

from scenario_helpers import scenario_dict, static_instrument
from scopepilot.cli import app
from scopepilot.control.aehr import AehrParams, SafeBandParams, aehr_control, safety_rate
from scopepilot.control.ibvs import interaction_matrix, rcm_twist_map
from scopepilot.control.state import ControllerMemory, ScopeState, TipObservation
from scopepilot.robot.rcm import RcmGeometry
from scopepilot.camera import PinholeCamera
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.sim.scenario import builtin_scenario, scenario_from_dict

CAM = PinholeCamera.from_hfov(640, 480, math.radians(70))
LENS_Z = -0.061 - 0.089  # the IV-C lens height


def _pose_at_insertion(l):
    """Vertical shaft through the IV-C trocar with the lens l below it."""
    return {"rotation": [[0, -1, 0], [-1, 0, 0], [0, 0, -1]], "translation": [0.25, -0.25, -0.061 + 0.2 - l]}


def test_priorities_must_be_strict():
    with pytest.raises(ValidationError, match="C.19"):
        AehrParams(eta_track=1.0, eta_safe=1.0)
    with pytest.raises(ValidationError, match="C.17"):
        AehrParams(eta_track=1.0, eta_def=0.9)


def test_definition_is_silent_while_safety_acts():
    params = AehrParams(definition={"d_foc": 0.2}, safe_band={"d_safe_min": 0.04, "d_safe_max": 0.1})
    scope = ScopeState(base_R_cam=np.diag([1.0, -1, -1]), z_eef=np.array([0, 0, -1.0]), insertion=0.12,
                       tissue_distance=1.0, psi=0.0, psi_ref=0.0)
    obs = TipObservation(uv=np.array([[320.0, 240.0]]), cam_p=np.array([[0.0, 0.0, 0.05]]))  # centred, too close
    cmd = aehr_control(obs, scope, ControllerMemory(), CAM, params)
    v_max = params.tracking.profile.v_max
    assert safety_rate(0.12, params.safe_band, v_max) == -v_max
    assert cmd.axial_speed == pytest.approx(params.eta_safe * -v_max)  # retract; definition (advance) is zeroed


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(0, 2 * math.pi), st.floats(70, 230), st.floats(0.05, 0.11))
def test_theorem_c1_aehr_static_tip_gets_closer(angle, d0, depth):
    geom = RcmGeometry(p_rcm=np.array([0.25, -0.25, -0.061]), L=0.2)
    cam_T = geom.lens_state(geom.eef_pose(np.array([0.25, -0.25, LENS_Z]), -math.pi / 2)).base_T_cam
    uv = np.array([320 + d0 * math.cos(angle), 240 + d0 * math.sin(angle)])
    tip = cam_T[:3, :3] @ CAM.backproject(uv, depth) + cam_T[:3, 3]
    ctrl = {"kind": "aehr", "definition": {"enabled": False}, "hand_eye": {"mode": "b4"},
            "tracking": {"profile": {"r_px": 60, "R_px": 200, "v_max": 0.1}}}
    res = ClosedLoopSimulator(scenario_from_dict(scenario_dict(
        controller=ctrl, duration=0.6, instruments=[static_instrument("tip", tip)]))).run()
    d = res.timeseries["track_d"]
    assert np.all(np.isfinite(d)) and d[0] == pytest.approx(d0, abs=1e-6)
    outside = d[:-1] > 60
    assert np.all(np.diff(d)[outside] < 1e-9)
    assert d[-1] <= 60 + 0.5 * (d0 - 60)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(0.03, 0.16), st.floats(0.02, 0.3), st.floats(-0.02, 0.02), st.floats(-0.02, 0.02),
       st.floats(0.0, 0.02), st.floats(0.5, 6.0))
def test_theorem_c4_insertion_never_leaves_the_alert_bounds_and_returns_to_the_safe_band(l0, d_foc, dx, dy, amp, w):
    alert = (0.03, 0.16)
    safe = (0.05, 0.13)
    ctrl = {"kind": "aehr", "definition": {"d_foc": d_foc, "edge_taper": 0.0},  # the seed's pure bang-bang
            "safe_band": {"d_safe_min": safe[0], "d_safe_max": safe[1]}, "hand_eye": {"mode": "b4"}}
    tip = {"name": "tip", "trajectory": {"kind": "sinusoids", "x": {"offset": 0.25 + dx, "terms": [
        {"amplitude": amp, "omega": w}]}, "y": {"offset": -0.25 + dy}, "z": {"offset": LENS_Z - 0.06}}}
    # the hard band of the safety layer is much wider than the alert bounds: the law alone must hold them
    d = scenario_dict(initial_flange_pose=_pose_at_insertion(l0), controller=ctrl, duration=1.5,
                      safety={"insertion_min": 0.005, "insertion_max": 0.195}, instruments=[tip],
                      tissue={"kind": "plane", "point": [0, 0, -0.30], "normal": [0, 0, 1]})
    res = ClosedLoopSimulator(scenario_from_dict(d)).run()
    l = res.timeseries["insertion"]
    assert l[0] == pytest.approx(l0, abs=1e-9)
    assert np.all(l >= min(alert[0], l0) - 1e-9) and np.all(l <= max(alert[1], l0) + 1e-9)
    step = 2 * 0.2 * 0.002  # one step at η_safe·v_max
    entered = np.flatnonzero((l >= safe[0] - step) & (l <= safe[1] + step))
    assert entered.size, "l never reached the safe band"
    after = l[entered[0]:]
    assert np.all((after >= safe[0] - 2 * step) & (after <= safe[1] + 2 * step))


def test_interaction_matrix_matches_the_motion_of_a_point():
    rng = np.random.default_rng(7)
    for _ in range(20):
        P = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(0.04, 0.15)])
        v, w = rng.normal(0, 0.05, 3), rng.normal(0, 0.5, 3)
        P_dot = -v - np.cross(w, P)  # a static point seen from a moving camera
        x, y = P[0] / P[2], P[1] / P[2]
        s_dot = np.array([(P_dot[0] * P[2] - P[0] * P_dot[2]) / P[2] ** 2,
                          (P_dot[1] * P[2] - P[1] * P_dot[2]) / P[2] ** 2])
        np.testing.assert_allclose(interaction_matrix(x, y, P[2]) @ np.concatenate([v, w]), s_dot, atol=1e-12)


def test_rcm_twist_map_matches_the_pivoting_shaft():
    geom = RcmGeometry(p_rcm=np.array([0.25, -0.25, -0.061]), L=0.2)
    p = np.array([0.25, -0.25, LENS_Z])
    T = geom.eef_pose(p, -math.pi / 2)
    u = np.array([0.02, -0.01, 0.005])  # lens velocity, camera frame
    twist = geom.flange_twist(p, -math.pi / 2, T[:3, :3] @ u, 0.0)
    omega_cam = T[:3, :3].T @ twist[3:]
    np.testing.assert_allclose(rcm_twist_map(0.089)[3:5] @ u, omega_cam[:2], atol=1e-12)


def test_ibvs_centres_a_static_tip_exponentially():
    tip = static_instrument("tip", [0.27, -0.235, LENS_Z - 0.07])
    sc = scenario_from_dict(scenario_dict(instruments=[tip], duration=2.0))
    res = ClosedLoopSimulator(sc, controller="ibvs").run()
    d, t = res.timeseries["track_d"], res.timeseries["t"]
    gain = sc.controller_params("ibvs").gain
    assert d[0] > 100
    # e = s − s* decays as exp(−λ t) (to first order: the feature moves along a straight image line)
    for k in (250, 500, 999):
        assert d[k] / d[0] == pytest.approx(math.exp(-gain * t[k]), rel=0.15)
    assert np.all(np.diff(d) <= 1e-9)  # no overshoot
    assert res.metrics["rcm_error_max_m"] < 1e-12


@pytest.mark.parametrize("controller", ["space-vector", "aehr", "ibvs"])
def test_safety_layer_refuses_worsening_insertion_from_every_controller(controller):
    # a hard band 1 mm wide around the start; each controller wants to move the scope axially here
    band = (0.0885, 0.0895)
    tip = {"name": "tip", "trajectory": {"kind": "sinusoids", "x": {"offset": 0.25, "terms": [
        {"amplitude": 0.02, "omega": 3.0}]}, "y": {"offset": -0.25}, "z": {"offset": LENS_Z - 0.05}}}
    d = scenario_dict(instruments=[tip], duration=1.0, safety={"insertion_min": band[0], "insertion_max": band[1]},
                      alternatives={"aehr": {"definition": {"d_foc": 0.15}}})
    res = ClosedLoopSimulator(scenario_from_dict(d), controller=controller).run()
    l = res.timeseries["insertion"]
    assert np.all(l >= band[0] - 1e-12) and np.all(l <= band[1] + 1e-12)
    assert res.metrics["insertion_violations"] == 0
    assert res.timeseries["insertion_limited"].any(), "the controller never pushed against the band"


def test_mycobot_runs_every_scenario_with_every_controller():
    for name in ("F2", "IV-A", "IV-B", "IV-C", "IV-D", "IV-E"):
        sc = builtin_scenario(name)
        sc = type(sc).model_validate({**sc.model_dump(), "duration": 0.4})
        for ctrl in ("space-vector", "aehr", "ibvs"):
            m = ClosedLoopSimulator(sc, robot="mycobot_pro600", controller=ctrl).run().metrics
            assert m["unreachable_steps"] == 0 and m["joint_limit_violations"] == 0, (name, ctrl)


def test_compare_writes_one_row_per_pairing_with_the_same_numbers_as_simulate(tmp_path):
    runner = CliRunner()
    out = tmp_path / "cmp"
    r = runner.invoke(app, ["compare", "--scenario", "IV-C,IV-E", "--controller", "all", "--robot", "ur3",
                            "--duration", "0.6", "--out", str(out)])
    assert r.exit_code == 0, r.output
    import csv

    rows = list(csv.DictReader(open(out / "compare.csv")))
    assert [(x["scenario"], x["controller"]) for x in rows] == [
        (s, c) for s in ("IV-C", "IV-E") for c in ("space-vector", "aehr", "ibvs")]
    for key in ("image_shake", "roll_error_max_rad", "insertion_violations", "definition_band_fraction",
                "pixel_error_mean_px", "rcm_error_max_m"):
        assert key in rows[0]
    md = (out / "compare.md").read_text()
    assert md.count("| IV-C |") == 3 and (out / "compare.png").stat().st_size > 0
    r2 = runner.invoke(app, ["simulate", "--scenario", "IV-E", "--controller", "ibvs", "--duration", "0.6",
                             "--no-figures", "--out", str(tmp_path / "one")])
    assert r2.exit_code == 0, r2.output
    m = json.loads((tmp_path / "one" / "metrics.json").read_text())
    row = next(x for x in rows if x["scenario"] == "IV-E" and x["controller"] == "ibvs")
    assert float(row["pixel_error_mean_px"]) == pytest.approx(m["pixel_error_mean_px"], rel=1e-12)
    assert float(row["image_shake"]) == pytest.approx(m["image_shake"], rel=1e-12)


def test_compare_names_bad_choices():
    r = CliRunner().invoke(app, ["compare", "--controller", "pid"])
    assert r.exit_code == 2 and "pid" in r.output

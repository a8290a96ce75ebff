"""The Pilot facade: the simulator's loop step for step, on any D-H arm, with faults and without tips."""

import math
import subprocess
import sys

import numpy as np
import pytest

import scopepilot
from scopepilot import DHRobot, Pilot, PilotStep, PinholeCamera, RcmGeometry, SafetyLimits, SimulatedRobot
from scopepilot.robot import MotionRefused, UR3
from scopepilot.sim.loop import ClosedLoopSimulator
from scopepilot.sim.scenario import builtin_scenario
from scopepilot.sim.tissue import TissuePlane

pi = math.pi
CAM = PinholeCamera.from_hfov(640, 480, math.radians(70))
DT = 0.002


def ur3_pilot(insertion=0.10, **kw):
    ur3 = UR3()
    flange = ur3.fkine(ur3.home)
    L = 0.35
    geom = RcmGeometry(p_rcm=flange[:3, 3] + (L - insertion) * flange[:3, 2], L=L)
    return Pilot(ur3, geom, CAM, **kw)


def tip_at(pilot, uv, depth):
    """The base-frame point the scope sees now at pixel ``uv`` and ``depth`` (m)."""
    T = pilot.measure().lens.base_T_cam
    cam_p = CAM.backproject(np.array([uv], float), depth)[0]
    return T[:3, :3] @ cam_p + T[:3, 3]


@pytest.mark.parametrize("scenario, controller", [("IV-C", None), ("IV-A", "aehr"), ("IV-D", "ibvs")])
def test_pilot_reproduces_the_simulator_step_for_step(scenario, controller):
    sc = builtin_scenario(scenario).model_copy(update={"duration": 0.6})
    res = ClosedLoopSimulator(sc, controller=controller).run()
    pilot = Pilot.from_scenario(sc, controller=controller)
    n = len(res.timeseries["t"])
    tips = np.stack([inst.trajectory.positions(res.timeseries["t"]) for inst in sc.instruments], axis=1)
    priority = np.array([inst.priority for inst in sc.instruments])
    for k in range(n):
        T = pilot.measure().lens.base_T_cam
        cam_p = (tips[k] - T[:3, 3]) @ T[:3, :3]
        step = pilot.step(pilot.camera.project(cam_p), sc.dt, cam_p=cam_p, priority=priority)
        np.testing.assert_array_equal(step.q, res.timeseries["q"][k])
        np.testing.assert_array_equal(step.command.p_cam_dot, res.timeseries["v_cmd"][k])
        np.testing.assert_array_equal(step.plan.qd, res.timeseries["qd"][k])
    assert pilot.steps == n


def test_a_static_tip_beyond_R_is_brought_inside_r():
    pilot = ur3_pilot()
    profile = pilot.params.tracking.profile
    tip = tip_at(pilot, (610.0, 450.0), 0.08)  # beyond R = 200 px from the centre
    d0 = float(CAM.distance_from_centre(pilot.see(tip))[0])
    assert d0 > profile.R_px
    for _ in range(1500):
        step = pilot.step(pilot.see(tip), DT)
        assert isinstance(step, PilotStep) and step.lens.rcm_error < 1e-9 and not step.plan.unreachable
    d1 = float(CAM.distance_from_centre(pilot.see(tip))[0])
    # the speed falls to zero at r, so the tip settles onto the inner circle from outside: on this
    # machine 6e-12 px beyond it, on others a step's overshoot inside (the circle is the law's edge)
    assert d1 <= profile.r_px + 1e-6
    assert pilot.measure().lens.psi == pytest.approx(pilot.psi_ref, abs=1e-9)  # the image kept its roll


def test_without_tips_the_controller_still_runs_the_depth_band():
    pilot = ur3_pilot(insertion=0.03)  # shallower than the band's L1 = 50 mm
    m0 = pilot.measure()
    l0 = m0.scope.insertion
    for _ in range(500):
        step = pilot.step(np.zeros((0, 2)), DT)
        assert step.observation.count == 0 and step.command.axial_speed > 0
    l1 = pilot.measure().scope.insertion
    assert l1 > l0 + 0.005
    # no tracking motion: the shaft keeps its direction (the lens moved along it only)
    assert np.linalg.norm(pilot.measure().lens.z_eef - m0.lens.z_eef) < 1e-9


def test_rows_with_nan_are_dropped_and_bad_input_refused():
    pilot = ur3_pilot()
    step = pilot.step([[np.nan, np.nan], [400.0, 300.0]], DT, confidence=[0.9, 0.8])
    assert step.observation.count == 1
    np.testing.assert_array_equal(step.observation.confidence, [0.8])
    with pytest.raises(ValueError, match="tips_uv"):
        pilot.step([1.0, 2.0, 3.0], DT)
    with pytest.raises(ValueError, match="confidence"):
        pilot.step([[1.0, 2.0]], DT, confidence=[0.5, 0.5])
    with pytest.raises(ValueError, match="dt"):
        pilot.step([[1.0, 2.0]], 0.0)
    with pytest.raises(ValueError, match="unknown controller"):
        ur3_pilot(params="pid")
    assert pilot.steps == 1


def test_pilot_on_a_general_dh_arm_plans_with_the_numerical_ik():
    puma = DHRobot("puma560", alpha=[pi / 2, 0, -pi / 2, pi / 2, -pi / 2, 0], a=[0, 0.4318, 0.0203, 0, 0, 0],
                   d=[0.6718, 0, 0.15005, 0.4318, 0, 0], offset=[0] * 6, qlim=[[-pi] * 6, [pi] * 6],
                   qd_max=[pi] * 6)
    q0 = np.array([0.0, 0.6, -0.3, 0.0, 1.2, 0.0])
    flange = puma.fkine(q0)
    geom = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)
    pilot = Pilot(puma, geom, CAM, "aehr", q0=q0)
    tip = tip_at(pilot, (560.0, 100.0), 0.08)
    d0 = float(CAM.distance_from_centre(pilot.see(tip))[0])
    for _ in range(1500):
        step = pilot.step(pilot.see(tip), DT)
        assert not step.plan.unreachable and step.lens.rcm_error < 1e-9
    assert float(CAM.distance_from_centre(pilot.see(tip))[0]) < 0.5 * d0


def test_backend_faults_reach_the_caller_and_nothing_moves():
    ur3 = UR3()
    backend = SimulatedRobot(ur3, ur3.home)
    flange = ur3.fkine(ur3.home)
    pilot = Pilot(backend, RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35), CAM)
    assert pilot.backend is backend
    pilot.step([[600.0, 400.0]], DT)
    q = backend.read_joints()
    memory = pilot.memory
    backend.faults.protective_stop()
    with pytest.raises(MotionRefused, match="protective stop"):
        pilot.step([[600.0, 400.0]], DT)
    np.testing.assert_array_equal(backend.read_joints(), q)
    assert pilot.steps == 1 and pilot.memory is memory
    backend.faults.clear()
    pilot.step([[600.0, 400.0]], DT)
    assert pilot.steps == 2


def test_jog_goes_through_the_safety_layer():
    ur3 = UR3()
    flange = ur3.fkine(ur3.home)
    geom = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)
    lens = geom.lens_state(flange)
    plane = TissuePlane(point=tuple(lens.p_cam + 0.03 * lens.z_eef), normal=tuple(-lens.z_eef))  # 30 mm ahead
    pilot = Pilot(ur3, geom, CAM, tissue=plane, limits=SafetyLimits(tissue_clearance=0.005))
    assert pilot.measure().tissue_distance == pytest.approx(0.13)
    for _ in range(1000):  # zoom in at 5 cm/s for 2 s: would go 100 mm, the tissue is 30 mm away
        step = pilot.jog([0.0, 0.0, 0.05], DT)
        assert step.command is None
    assert plane.clearance(pilot.measure().lens.p_cam) == pytest.approx(0.005, abs=1e-9)


def test_an_arm_not_under_the_trocar_is_refused():
    ur3 = UR3()
    with pytest.raises(ValueError, match="trocar"):
        Pilot(ur3, RcmGeometry(p_rcm=np.array([0.5, 0.5, 0.5]), L=0.35), CAM)
    with pytest.raises(TypeError, match="arm"):
        Pilot("ur3", RcmGeometry(p_rcm=np.zeros(3), L=0.35), CAM)


def test_the_top_level_package_exports_the_api_lazily():
    assert scopepilot.Pilot is Pilot and "Pilot" in dir(scopepilot) and "Pilot" in scopepilot.__all__
    with pytest.raises(AttributeError):
        scopepilot.NoSuchThing
    out = subprocess.run([sys.executable, "-c", "import sys, scopepilot; print('numba' in sys.modules, "
                          "'scopepilot.robot' in sys.modules)"], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]  # import scopepilot stays light (the CLI starts fast)

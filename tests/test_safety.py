"""The shared safety layer: insertion band, tissue, joint speed and position limits, RCM."""

import math

import numpy as np
import pytest

from scopepilot.robot import RcmGeometry, SafeArm, SafetyLimits, SimulatedRobot, get_robot
from scopepilot.robot.safe_arm import RcmViolation
from scopepilot.sim.tissue import TissuePlane

GEOM = RcmGeometry(p_rcm=np.array([0.25, -0.25, -0.061]), L=0.2)
F5 = np.array([[0, -1, 0, 0.25], [-1, 0, 0, -0.25], [0, 0, -1, 0.05], [0, 0, 0, 1.0]])
DT = 0.002


def make_arm(limits=SafetyLimits(), tissue=None, robot="ur3"):
    arm = get_robot(robot)
    backend = SimulatedRobot(arm, arm.ikine(F5, arm.home))
    return SafeArm(backend, GEOM, limits, tissue=tissue), backend


def test_insertion_band_refuses_advancing_past_the_upper_bound():
    safe, _ = make_arm(SafetyLimits(insertion_min=0.02, insertion_max=0.1))
    down = np.array([0.0, 0.0, -0.05])  # along the shaft, into the patient
    for _ in range(1000):
        plan = safe.step(down, DT)
    l = safe.measure()[1].insertion
    assert l == pytest.approx(0.1, abs=1e-9) and plan.insertion_limited


def test_motion_that_improves_an_out_of_band_depth_is_allowed():
    safe, _ = make_arm(SafetyLimits(insertion_min=0.095, insertion_max=0.15))  # starts at l = 0.089, below the band
    l0 = safe.measure()[1].insertion
    safe.step(np.array([0.0, 0.0, 0.05]), DT)  # retracting would worsen it: refused
    assert safe.measure()[1].insertion == pytest.approx(l0, abs=1e-12)
    safe.step(np.array([0.0, 0.0, -0.05]), DT)  # advancing improves it: executed
    assert safe.measure()[1].insertion == pytest.approx(l0 + 0.05 * DT, abs=1e-9)


def test_lens_keeps_its_clearance_from_the_tissue():
    tissue = TissuePlane(point=(0, 0, -0.2), normal=(0, 0, 1))  # 139 mm below the RCM
    safe, _ = make_arm(SafetyLimits(insertion_max=0.19, tissue_clearance=0.01), tissue=tissue)
    for _ in range(2000):
        safe.step(np.array([0.0, 0.0, -0.1]), DT)
    assert safe.measure()[1].insertion == pytest.approx(0.139 - 0.01, abs=1e-9)


def test_joint_speed_limit_scales_the_whole_lens_step_and_keeps_its_direction():
    limits = SafetyLimits(joint_speed_fraction=0.05, lens_speed_max=5.0)
    safe, backend = make_arm(limits)
    q0, lens0 = safe.measure()
    v = np.array([0.3, -0.2, 0.1])
    plan = safe.step(v, DT)
    assert plan.speed_limited and 0 < plan.fraction < 1
    assert np.max(np.abs(plan.qd) / (backend.model.qd_max * 0.05)) <= 1 + 1e-9
    moved = safe.measure()[1].p_cam - lens0.p_cam
    np.testing.assert_allclose(moved / np.linalg.norm(moved), v / np.linalg.norm(v), atol=1e-9)
    assert safe.measure()[1].rcm_error < 1e-12


def test_non_finite_command_is_refused():
    safe, _ = make_arm()
    q0, _ = safe.measure()
    plan = safe.step(np.array([np.nan, 0.0, 0.0]), DT)
    assert plan.held and "non-finite" in plan.cause
    np.testing.assert_array_equal(safe.measure()[0], q0)


def test_unreachable_target_is_flagged_and_never_reported_as_reached():
    safe, _ = make_arm()
    q, lens = safe.measure()
    far = lens.p_cam + np.array([0.0, 0.0, 0.0])
    plan = safe.safety.plan(q, lens, GEOM.p_rcm + 0.15 * np.array([1.0, 0.0, 0.0]), lens.psi, DT)
    # a lens target sideways of the trocar needs the shaft horizontal: the arm cannot get there in one step
    assert plan.fraction < 1 or plan.speed_limited
    reached = GEOM.lens_state(safe.backend.model.fkine(plan.q_target)).p_cam
    assert np.linalg.norm(reached - far) < np.linalg.norm(GEOM.p_rcm + 0.15 * np.array([1.0, 0, 0]) - far)


def test_mycobot_joint_limits_hold_in_every_step():
    safe, backend = make_arm(robot="mycobot_pro600")
    rng = np.random.default_rng(5)
    for _ in range(300):
        safe.step(rng.normal(0, 0.2, 3), DT, psi_rate=rng.normal(0, 1))
    assert backend.position_violations == 0
    assert backend.max_abs_qd_ratio <= 1 + 1e-9


def test_rcm_alarm_stops_a_drifting_real_arm():
    safe, backend = make_arm()
    backend._q = backend._q + np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0])  # the arm was pushed off the trocar
    with pytest.raises(RcmViolation, match="RCM error"):
        safe.step(np.zeros(3), DT)


def test_small_measured_rcm_error_is_corrected_at_the_next_step():
    limits = SafetyLimits(rcm_alarm=0.01)
    safe, backend = make_arm(limits)
    backend._q = backend._q + np.array([0.0, 0.003, 0.0, 0.0, 0.0, 0.0])
    before = safe.measure()[1].rcm_error
    for _ in range(50):
        safe.step(np.zeros(3), DT)
    after = safe.measure()[1].rcm_error
    assert before > 5e-4 and after < 1e-12


def test_insertion_band_must_fit_the_scope():
    with pytest.raises(ValueError, match="insertion_max"):
        make_arm(SafetyLimits(insertion_max=0.25))
    with pytest.raises(ValueError, match="insertion_max"):
        SafetyLimits(insertion_min=0.1, insertion_max=0.05)

"""The shared safety layer: insertion band, tissue, joint speed and position limits, RCM."""

import math

import numpy as np
import pytest

from scopepilot.robot import RcmGeometry, SafeArm, SafetyLimits, SimulatedRobot, get_robot
from scopepilot.robot.safe_arm import RcmViolation
from scopepilot.sim.tissue import TissuePlane, TissueSphere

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
    limits = SafetyLimits(joint_speed_fraction=0.05, lens_speed_max=1.0)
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
    # a lens 150 mm sideways of the trocar at its height needs the shaft horizontal: out of the UR3's reach
    # in one (long) period, so the step is halved, flagged, and the arm goes part of the way
    target = GEOM.p_rcm + np.array([0.0, 0.15, 0.0])
    plan = safe.safety.plan(q, lens, target, lens.psi, 1.0)
    assert plan.unreachable and 0 < plan.fraction < 1 and "out of reach" in plan.cause
    reached = GEOM.lens_state(safe.backend.model.fkine(plan.q_target))
    assert np.linalg.norm(reached.p_cam - target) < np.linalg.norm(lens.p_cam - target) - 0.01
    assert np.linalg.norm(reached.p_cam - target) > 0.01  # not reported as reached: it is not there
    assert reached.rcm_error < 1e-9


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


@pytest.mark.parametrize("tau", [0.05, 0.008])
def test_on_a_delayed_arm_a_measured_rcm_error_shrinks_by_dt_over_tau_each_period(tau):
    from scopepilot.robot.safety import SafetyLayer

    arm = get_robot("ur3")
    q = arm.ikine(F5, arm.home) + np.array([0.0, 0.003, 0.0, 0.0, 0.0, 0.0])  # ~1 mm off the trocar
    layer = SafetyLayer(arm, GEOM, SafetyLimits(rcm_alarm=0.01, rcm_correction_time=tau), command_latency_s=0.004)
    lens = GEOM.lens_state(arm.fkine(q))
    plan = layer.plan(q, lens, lens.p_cam, lens.psi, DT)
    after = GEOM.rcm_error(arm.fkine(plan.q_target))
    assert lens.rcm_error > 5e-4
    assert after == pytest.approx((1 - DT / tau) * lens.rcm_error, rel=1e-3)
    # without the delay (the simulated arm's default) all of it is corrected as fast as the joint speeds allow
    exact = SafetyLayer(arm, GEOM, SafetyLimits(rcm_alarm=0.01))
    assert GEOM.rcm_error(arm.fkine(exact.plan(q, lens, lens.p_cam, lens.psi, DT).q_target)) < 0.5 * lens.rcm_error


def test_insertion_band_must_fit_the_scope():
    with pytest.raises(ValueError, match="insertion_max"):
        make_arm(SafetyLimits(insertion_max=0.25))
    with pytest.raises(ValueError, match="insertion_max"):
        SafetyLimits(insertion_min=0.1, insertion_max=0.05)


# ------------------------------------------------------------------ tissue clearance in every direction
#: the tilted plane of the issue-20 report (IV-C's geometry), 5 mm clearance
TILTED = TissuePlane(point=(0.3014, -0.25, -0.1223), normal=(-0.6428, 0.0, 0.7660))


def _clearances(safe, tissue, velocity, steps=1500):
    out = []
    for _ in range(steps):
        safe.step(velocity, DT)
        out.append(tissue.clearance(safe.measure()[1].p_cam))
    return np.array(out)


def test_a_sideways_swing_towards_a_tilted_tissue_keeps_the_clearance():
    safe, _ = make_arm(SafetyLimits(tissue_clearance=0.005), tissue=TILTED)
    p0 = safe.measure()[1].p_cam
    c = _clearances(safe, TILTED, np.array([0.1, 0.0, 0.0]))  # +x: towards the slope, insertion unchanged
    assert c.min() >= 0.005 - 1e-9
    assert c[-1] == pytest.approx(0.005, abs=1e-6)  # it reached the clearance and stayed there
    # and it slid along the surface instead of freezing (the lateral part of the motion is kept)
    assert np.linalg.norm(safe.measure()[1].p_cam - p0) > 0.02


def test_the_clearance_holds_against_a_curved_organ():
    organ = TissueSphere(centre=(0.25, -0.25, -0.23), radius=0.05)  # top 30 mm under the lens
    safe, _ = make_arm(SafetyLimits(tissue_clearance=0.008), tissue=organ)
    rng = np.random.default_rng(3)
    worst = np.inf
    for _ in range(6):
        v = rng.normal(0, 0.1, 3) + np.array([0.0, 0.0, -0.1])  # mostly down, into the organ
        worst = min(worst, _clearances(safe, organ, v, steps=300).min())
    assert worst >= 0.008 - 1e-9


def test_a_lens_already_too_close_may_only_move_away():
    safe, _ = make_arm(SafetyLimits(tissue_clearance=0.005), tissue=TILTED)
    safe.safety.limits = safe.safety.limits.model_copy(update={"tissue_clearance": 0.04})  # now 'too close'
    c0 = TILTED.clearance(safe.measure()[1].p_cam)
    assert c0 < 0.04
    c = _clearances(safe, TILTED, np.array([0.1, 0.0, -0.05]), steps=200)  # towards the tissue
    assert c.min() >= c0 - 1e-9
    away = _clearances(safe, TILTED, 0.1 * np.array(TILTED.normal), steps=50)  # along the normal
    assert away[-1] > c0 + 0.002

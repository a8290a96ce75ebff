"""The RCM map g(p_cam, ψ) of B.3–B.5, its inverse, B.7, and the RCM in motion."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from scopepilot.robot import RcmGeometry, SafeArm, SafetyLimits, SimulatedRobot, get_robot, joint_velocity

GEOM = RcmGeometry(p_rcm=np.array([0.25, -0.25, -0.061]), L=0.2)
F5 = np.array([[0, -1, 0, 0.25], [-1, 0, 0, -0.25], [0, 0, -1, 0.05], [0, 0, 0, 1.0]])

lens_offsets = st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-0.15, -0.04))


def test_printed_seed_pose_is_b4_rolled_by_minus_half_pi():
    # DESIGN.md §2: F.5 is B.4's frame rolled by ψ = −π/2 about +z_EEF
    p_cam = F5[:3, 3] + GEOM.L * F5[:3, 2]
    np.testing.assert_allclose(GEOM.eef_pose(p_cam, -math.pi / 2), F5, atol=1e-15)
    state = GEOM.lens_state(F5)
    assert state.psi == pytest.approx(-math.pi / 2)
    assert state.insertion == pytest.approx(0.089)
    assert state.rcm_error < 1e-15


@given(lens_offsets, st.floats(-math.pi, math.pi))
def test_map_and_inverse_round_trip(offset, psi):
    p_cam = GEOM.p_rcm + np.array(offset)
    T = GEOM.eef_pose(p_cam, psi)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(T[:3, 2], T[:3, 0]), T[:3, 1], atol=1e-12)  # B.5
    s = GEOM.lens_state(T)
    np.testing.assert_allclose(s.p_cam, p_cam, atol=1e-12)
    assert math.remainder(s.psi - psi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert s.rcm_error < 1e-12
    assert s.insertion == pytest.approx(np.linalg.norm(offset))


def test_vertical_shaft_uses_x0_for_b4():
    # ‖y0 × z‖ = 0 when the shaft runs along ±y0: B.4 takes x0
    T = GEOM.eef_pose(GEOM.p_rcm + np.array([0.0, 0.1, 0.0]), 0.0)
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0])


def test_lens_on_the_rcm_is_an_error():
    with pytest.raises(ValueError, match="RCM"):
        GEOM.eef_pose(GEOM.p_rcm, 0.0)


def test_rcm_error_measures_distance_to_the_shaft_line():
    T = F5.copy()
    T[0, 3] += 0.003  # shift the shaft sideways by 3 mm
    assert GEOM.rcm_error(T) == pytest.approx(0.003)


@pytest.mark.parametrize("name", ["ur3", "mycobot_pro600"])
def test_joint_velocity_matches_finite_differences_of_the_ik(name):
    arm = get_robot(name)
    q = arm.ikine(F5, arm.home)
    rng = np.random.default_rng(4)
    for _ in range(10):
        p_dot = rng.normal(0, 0.05, 3)
        psi_dot = rng.normal(0, 0.3)
        s = GEOM.lens_state(arm.fkine(q))
        h = 1e-6
        q2 = arm.ikine(GEOM.flange_pose(s.p_cam + p_dot * h, s.psi + psi_dot * h), q)
        np.testing.assert_allclose(joint_velocity(arm, q, GEOM, p_dot, psi_dot), (q2 - q) / h, atol=1e-4, rtol=1e-4)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-2, 2)),
                min_size=5, max_size=40))
def test_rcm_error_stays_below_1e_9_over_random_lens_motions(commands):
    arm = get_robot("ur3")
    backend = SimulatedRobot(arm, arm.ikine(F5, arm.home))
    safe = SafeArm(backend, GEOM, SafetyLimits())
    for vx, vy, vz, roll in commands:
        for _ in range(10):
            safe.step(np.array([vx, vy, vz]), 0.002, psi_rate=roll)
            assert safe.measure()[1].rcm_error < 1e-9

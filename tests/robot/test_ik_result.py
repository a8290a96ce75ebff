"""IK with a reason: IKSolution from the closed form (UR-type arms) and from LM (any D-H arm)."""

import math
import warnings

import numpy as np
import pytest

from scopepilot.robot import DHRobot, IKSolution, MyCobotPro600, UR3, URTypeRobot, get_robot
from scopepilot.robot.registry import ROBOTS

pi = math.pi
ARMS = {name: get_robot(name) for name in ROBOTS}
#: Corke's Puma 560 (standard D-H): a spherical wrist, not UR geometry
PUMA = dict(name="puma560", alpha=[pi / 2, 0, -pi / 2, pi / 2, -pi / 2, 0], a=[0, 0.4318, 0.0203, 0, 0, 0],
            d=[0.6718, 0, 0.15005, 0.4318, 0, 0], offset=[0] * 6,
            qlim=[[-160 * pi / 180, -pi, -pi, -pi, -pi, -pi], [160 * pi / 180, pi, pi, pi, pi, pi]],
            qd_max=[pi] * 6)


def far_pose():
    T = np.eye(4)
    T[:3, 3] = [0.9, 0.0, 0.2]
    return T


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_closed_form_solution_has_tiny_residuals_and_the_old_branch(name):
    arm = ARMS[name]
    rng = np.random.default_rng(11)
    for _ in range(200):
        q = rng.uniform(np.maximum(arm.qlim[0], -pi), np.minimum(arm.qlim[1], pi))
        T = arm.fkine(q)
        sol = arm.ikine_nearest(T, q)
        assert isinstance(sol, IKSolution)
        assert sol.success and sol.reason == "" and sol.solver == "closed-form"
        assert sol.position_residual < 1e-10 and sol.orientation_residual < 1e-10 and sol.residual < 1e-10
        assert 1 <= sol.branches <= 8 and sol.branches == len(arm.ikine_all(T, q))
        np.testing.assert_allclose(arm.fkine(sol.q), T, atol=1e-9)
        # the same branch as the kernel the safety layer used before
        from scopepilot.robot import _kernels
        q_old, found = _kernels.ik_nearest(arm.dh_table, arm.qlim, T, q)
        assert found
        np.testing.assert_array_equal(sol.q, q_old)


def test_residuals_measure_the_distance_to_the_pose():
    arm = ARMS["ur3"]
    T = arm.fkine(arm.home)
    sol = arm.ikine_a(T, arm.home)
    from scopepilot.robot import _kernels
    off = T.copy()
    off[:3, 3] += [0.003, 0.0, -0.004]  # the pose 5 mm away
    c, s = math.cos(0.2), math.sin(0.2)
    off[:3, :3] = off[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])  # and turned by 0.2 rad
    rp, ro = _kernels.pose_residual(arm.dh_table, sol.q, off)
    assert rp == pytest.approx(0.005, abs=1e-12) and ro == pytest.approx(0.2, abs=1e-12)


def test_out_of_reach_has_a_reason_and_no_joints():
    arm = ARMS["ur3"]
    sol = arm.ikine_nearest(far_pose(), arm.home)
    assert not sol.success and sol.reason == "out of reach"
    assert np.all(np.isnan(sol.q)) and math.isnan(sol.position_residual) and sol.branches == 0


def test_outside_joint_limits_is_told_apart_from_out_of_reach():
    arm = ARMS["mycobot_pro600"]
    q = np.array([-0.4, 2.9, 0.0, -0.5, 0.8, 3.1])  # J6 at 177.6°: reachable only outside the limits
    assert not arm.within_limits(q)
    sol = arm.ikine_nearest(arm.fkine(q), q)
    assert not sol.success and sol.reason == "outside joint limits"
    # the same pose on an arm without those limits is reachable
    wide = URTypeRobot("wide", arm.alpha, arm.a, arm.d, arm.offset, [[-2 * pi] * 6, [2 * pi] * 6], arm.qd_max)
    assert wide.ikine_nearest(arm.fkine(q), q).success


def test_non_finite_pose_is_refused_with_a_reason():
    for arm in (ARMS["ur3"], DHRobot(**PUMA)):
        T = np.eye(4)
        T[0, 3] = np.nan
        sol = arm.ikine_nearest(T, np.zeros(6))
        assert not sol.success and sol.reason == "pose not finite"


def test_ur_type_robot_refuses_another_geometry_and_dhrobot_takes_it():
    with pytest.raises(ValueError, match="use DHRobot"):
        URTypeRobot(**PUMA)
    puma = DHRobot(**PUMA)
    assert not hasattr(puma, "ikine_a") and not hasattr(puma, "ikine_all")
    assert isinstance(UR3(), URTypeRobot) and isinstance(MyCobotPro600(), URTypeRobot)
    assert isinstance(UR3(), DHRobot)
    with pytest.raises(ValueError, match="6-joint"):
        DHRobot("short", [0] * 5, [0] * 5, [0] * 5, [0] * 5, [[-1] * 5, [1] * 5], [1] * 5)


def test_numerical_ik_on_a_general_arm_matches_roboticstoolbox():
    puma = DHRobot(**PUMA)
    ref = puma.to_rtb()
    rng = np.random.default_rng(5)
    n_ok = 0
    for _ in range(100):
        q = rng.uniform(puma.qlim[0] * 0.9, puma.qlim[1] * 0.9)
        np.testing.assert_allclose(puma.fkine(q), ref.fkine(q).A, atol=1e-12)
        T = puma.fkine(q)
        sol = puma.ikine_LM(T, q + rng.normal(0.0, 0.05, 6))  # started near, as at every control step
        assert sol.solver == "LM"
        if sol.success:
            n_ok += 1
            assert sol.position_residual < 1e-11 and sol.orientation_residual < 1e-11
            np.testing.assert_allclose(puma.fkine(sol.q), T, atol=1e-10)
            assert puma.within_limits(sol.q)
            assert sol.iterations >= 1
    assert n_ok >= 97
    # the arm's own solver is the numerical one, started at q_near
    q = np.array([0.1, 0.7, -0.4, 0.2, 0.6, -0.3])
    sol = puma.ikine_nearest(puma.fkine(q), q)
    assert sol.success and sol.iterations == 0  # already there
    np.testing.assert_array_equal(sol.q, q)


def test_numerical_ik_fails_with_a_reason():
    puma = DHRobot(**PUMA)
    T = far_pose()
    T[:3, 3] = [2.0, 0.5, 1.0]  # 2.3 m away: beyond the Puma's ≈ 0.9 m reach
    sol = puma.ikine_LM(T, np.zeros(6))
    assert not sol.success and sol.reason.startswith("no convergence") and sol.position_residual > 0.5
    assert np.all(np.isfinite(sol.q))  # the last iterate
    # a pose reached only with joint 1 beyond its ±160° limit
    q = np.array([pi - 0.05, 0.7, -0.4, 0.2, 0.6, -0.3])
    sol = puma.ikine_LM(puma.fkine(q), q)
    assert not sol.success and sol.reason == "outside joint limits"


def test_ikine_is_a_deprecated_alias_returning_joints_or_none():
    import scopepilot.robot.dh as dh

    arm = ARMS["ur3"]
    dh._IKINE_WARNED = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        q = arm.ikine(arm.fkine(arm.home), arm.home)
        assert arm.ikine(far_pose(), arm.home) is None
    np.testing.assert_allclose(q, arm.home, atol=1e-12)
    assert sum(issubclass(w.category, DeprecationWarning) for w in caught) == 1  # once per process

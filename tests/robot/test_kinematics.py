"""D-H models against roboticstoolbox-python, the Jacobian against finite differences, IK round trips."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from scopepilot.robot import get_robot
from scopepilot.robot.registry import ROBOTS

ARMS = {name: get_robot(name) for name in ROBOTS}
REFS = {name: arm.to_rtb() for name, arm in ARMS.items()}


def joints(name):
    arm = ARMS[name]
    lo, hi = np.maximum(arm.qlim[0], -np.pi), np.minimum(arm.qlim[1], np.pi)
    return st.tuples(*[st.floats(float(lo[i]), float(hi[i])) for i in range(6)]).map(np.array)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_forward_kinematics_and_jacobian_match_roboticstoolbox(name):
    arm, ref = ARMS[name], REFS[name]
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = rng.uniform(arm.qlim[0], arm.qlim[1])
        np.testing.assert_allclose(arm.fkine(q), ref.fkine(q).A, atol=1e-12)
        np.testing.assert_allclose(arm.jacobian(q), ref.jacob0(q), atol=1e-12)


def test_dh_tables_are_the_published_ones():
    ur3, myc = ARMS["ur3"], ARMS["mycobot_pro600"]
    np.testing.assert_allclose(ur3.a, [0, -0.24365, -0.21325, 0, 0, 0])
    np.testing.assert_allclose(ur3.d, [0.1519, 0, 0, 0.11235, 0.08535, 0.0819])
    np.testing.assert_allclose(myc.d, [0.19934, 0, 0, 0.10910, 0.10800, 0.07586])
    assert myc.offset[0] == pytest.approx(-np.pi)
    np.testing.assert_allclose(np.degrees(myc.qlim[1]), [180, 90, 150, 80, 168, 174])


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_jacobian_matches_finite_differences(name):
    arm = ARMS[name]
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(20):
        q = rng.uniform(-2, 2, 6)
        J = arm.jacobian(q)
        T0 = arm.fkine(q)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            T1 = arm.fkine(q + dq)
            v = (T1[:3, 3] - T0[:3, 3]) / h
            dR = (T1[:3, :3] - T0[:3, :3]) / h @ T0[:3, :3].T  # skew(ω)
            w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
            np.testing.assert_allclose(J[:3, i], v, atol=1e-5)
            np.testing.assert_allclose(J[3:, i], w, atol=1e-5)


@pytest.mark.parametrize("name", sorted(ROBOTS))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_ik_round_trip_on_random_reachable_poses(name, data):
    arm = ARMS[name]
    q = data.draw(joints(name))
    T = arm.fkine(q)
    branches = arm.ikine_all(T, q)
    assert len(branches) >= 1
    # every branch reaches the pose (to 10 nm / 1e-8 rad even beside a double singularity,
    # where double precision allows no better) and respects the limits
    for qb in branches:
        np.testing.assert_allclose(arm.fkine(qb), T, atol=1e-8)
        assert arm.within_limits(qb)
    nearest = arm.ikine(T, q)
    np.testing.assert_allclose(arm.fkine(nearest), T, atol=1e-8)
    # Away from the elbow (θ3 = 0) and wrist (θ5 = 0) singularities the joints are well defined,
    # and the nearest branch is the one we came from; at them, the pose is all that is defined.
    if abs(np.sin(q[2] + arm.offset[2])) > 1e-3 and abs(np.sin(q[4] + arm.offset[4])) > 1e-3:
        np.testing.assert_allclose(nearest, q, atol=1e-7)


def test_ik_finds_a_pose_with_a_joint_on_its_limit_beside_the_wrist_singularity():
    # found by the round-trip property: θ6 at its limit (−174°) with |s5| = 6e-5, where θ6's rounding
    # noise (3e-12 rad) put the closed-form value just past the limit and no branch was returned
    arm = ARMS["mycobot_pro600"]
    q = np.array([0.0, 0.0, 0.0, -2.0, -6.103515625e-05, arm.qlim[0, 5]])
    T = arm.fkine(q)
    branches = arm.ikine_all(T, q)
    assert len(branches) >= 1 and all(arm.within_limits(b) for b in branches)
    sol = arm.ikine_nearest(T, q)
    assert sol.success and np.allclose(arm.fkine(sol.q), T, atol=1e-8)


def test_ik_finds_all_eight_branches_of_a_generic_pose():
    arm = ARMS["ur3"]
    q = np.array([1.0, -2.0, 1.5, -1.0, 0.8, 0.0])  # a pose every shoulder/elbow/wrist choice can reach
    branches = arm.ikine_all(arm.fkine(q))
    assert len(branches) == 8
    # eight different configurations: shoulder, elbow and wrist signs all differ somewhere
    assert len({tuple(np.round(np.mod(b, 2 * np.pi), 6)) for b in branches}) == 8


def test_unreachable_pose_has_no_solution():
    arm = ARMS["ur3"]
    T = np.eye(4)
    T[:3, 3] = [0.9, 0.0, 0.2]  # beyond the UR3's 0.5 m reach
    assert arm.ikine(T, arm.home) is None
    assert len(arm.ikine_all(T)) == 0


def test_ik_respects_mycobot_joint_limits():
    arm = ARMS["mycobot_pro600"]
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = rng.uniform(arm.qlim[0], arm.qlim[1])
        for qb in arm.ikine_all(arm.fkine(q), q):
            assert arm.within_limits(qb), arm.limit_violations(qb)


def test_unknown_robot_names_the_choices():
    with pytest.raises(ValueError, match="mycobot_pro600"):
        get_robot("ur5")


SINGULAR = [  # configurations hypothesis found: wrist (θ5 ≈ 0) and elbow (θ3 = 0) singularities, and both
    [0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0.0078125, 0], [0, 0, 0, 0, 1.19e-7, 0], [0, 0, 0, -2, 2.8e-12, 0],
    [0, 0, 0, 0, 1e-9, 0], [0.5, -1.0, 0.0, -1.0, 1e-11, 0.3], [0, 0, np.pi, 0, 1e-9, 0],
]


@pytest.mark.parametrize("name", sorted(ROBOTS))
@pytest.mark.parametrize("q", SINGULAR)
def test_ik_at_singularities_still_reaches_the_pose(name, q):
    arm = ARMS[name]
    q = np.array(q, dtype=float)
    if not arm.within_limits(q):
        pytest.skip(f"{q} is outside the joint limits of {name}")
    T = arm.fkine(q)
    branches = arm.ikine_all(T, q)
    assert len(branches) >= 1
    for qb in branches:
        np.testing.assert_allclose(arm.fkine(qb), T, atol=1e-8)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_ik_next_to_a_wrist_and_an_elbow_singularity_at_once(name):
    # θ3 = 0 (elbow stretched) with |θ5| of 1e-9…1e-7: the closed form alone loses digits here
    # (rounding noise in θ6 moved the elbow by 1e-8 m and made stretched poses look out of
    # reach: 10 of 3600 such myCobot poses failed before the polish step, none after; this
    # sample failed on both arms before it)
    arm = ARMS[name]
    rng = np.random.default_rng(7)
    values = [0.0, -2.0, 1.0, -1.0, 2.0, 0.5]
    checked = 0
    for s5 in (1e-9, -1e-9, 1.5e-9, 2e-9, 3e-9, 1e-8, 1e-7):
        for _ in range(40):
            q = np.array([rng.choice(values) for _ in range(6)])
            q[2], q[4] = 0.0, s5 - arm.offset[4]
            if not arm.within_limits(q):
                continue
            checked += 1
            T = arm.fkine(q)
            branches = arm.ikine_all(T, q)
            assert len(branches) >= 1, q
            for qb in branches:
                np.testing.assert_allclose(arm.fkine(qb), T, atol=1e-10, err_msg=str(q))
            nearest = arm.ikine(T, q)
            np.testing.assert_allclose(arm.fkine(nearest), T, atol=1e-10)
            # the branch of q itself; a stretched elbow fixes θ3 only to second order
            # (measured up to 2e-4 rad apart with the same pose within 1e-10)
            assert np.max(np.abs(nearest - q)) < 1e-3
    assert checked >= 100

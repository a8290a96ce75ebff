"""The backend interface: ArmState, the watchdog, and every fault the simulated arm injects."""

import time

import numpy as np
import pytest

from scopepilot.robot import (
    ArmState, BackendError, ConnectionLost, MotionRefused, RcmGeometry, RobotBackend, SafeArm, SafetyLimits,
    SimulatedRobot, UR3,
)

UR = UR3()
DT = 0.002
QD = np.array([0.1, -0.05, 0.05, 0.02, -0.02, 0.1])


def make(**kw) -> SimulatedRobot:
    return SimulatedRobot(UR, UR.home, **kw)


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_simulated_arm_is_a_backend_and_reports_its_state():
    arm = make()
    assert isinstance(arm, RobotBackend)
    s = arm.read_state()
    assert isinstance(s, ArmState)
    np.testing.assert_array_equal(s.q, UR.home)
    np.testing.assert_array_equal(s.qd, np.zeros(6))
    assert s.timestamp == 0.0
    assert (s.connected, s.protective_stop, s.emergency_stop, s.program_running) == (True, False, False, True)
    assert s.can_move and s.faults() == ()
    arm.send_joint_velocity(QD, DT)
    s = arm.read_state()
    np.testing.assert_array_equal(s.q, UR.home + QD * DT)  # exact integration, as before
    np.testing.assert_array_equal(s.qd, QD)  # the commanded velocity is held
    assert s.timestamp == pytest.approx(DT)
    np.testing.assert_array_equal(arm.read_joints(), s.q)
    # the sample is a copy: changing it does not move the arm
    s.q[:] = 0
    np.testing.assert_array_equal(arm.read_joints(), UR.home + QD * DT)
    arm.stop()
    np.testing.assert_array_equal(arm.read_state().qd, np.zeros(6))


def test_read_joints_default_comes_from_read_state():
    class Minimal(RobotBackend):  # a driver that subclasses the protocol inherits read_joints
        model = UR

        def __init__(self, connected):
            self.connected = connected

        def read_state(self):
            return ArmState(q=np.ones(6), qd=np.zeros(6), timestamp=1.0, connected=self.connected)

    np.testing.assert_array_equal(Minimal(True).read_joints(), np.ones(6))
    with pytest.raises(ConnectionLost):
        Minimal(False).read_joints()


def test_watchdog_not_kicked_stops_the_arm_at_its_timeout():
    arm = make()
    arm.arm_watchdog(0.01)
    for _ in range(5):  # 10 ms of commands without a kick: still within the timeout
        arm.send_joint_velocity(QD, DT)
    assert arm.read_state().program_running
    arm.send_joint_velocity(QD, DT)  # this period crosses the deadline: the arm stops at it
    s = arm.read_state()
    assert arm.watchdog_expired and not s.program_running and not s.can_move
    assert "program not running" in s.faults()
    np.testing.assert_allclose(s.q, UR.home + QD * 0.01, atol=1e-15)
    np.testing.assert_array_equal(s.qd, np.zeros(6))
    with pytest.raises(MotionRefused, match="program not running"):
        arm.send_joint_velocity(QD, DT)
    np.testing.assert_array_equal(arm.read_joints(), s.q)
    arm.kick()  # too late: a kick does not restart the program
    assert arm.watchdog_expired
    arm.faults.clear()  # a restart
    assert arm.read_state().program_running
    arm.send_joint_velocity(QD, DT)


def test_kicked_watchdog_keeps_the_arm_moving_and_disarm_works():
    arm = make()
    arm.arm_watchdog(0.005)
    for _ in range(50):
        arm.send_joint_velocity(QD, DT)
        arm.kick()
    assert not arm.watchdog_expired
    np.testing.assert_allclose(arm.read_joints(), UR.home + 50 * QD * DT, atol=1e-12)
    arm.arm_watchdog(None)
    arm.advance(1.0)  # no watchdog: the held velocity goes on (as speedJ does)
    np.testing.assert_allclose(arm.read_joints(), UR.home + QD * (50 * DT + 1.0), atol=1e-12)
    with pytest.raises(ValueError):
        arm.arm_watchdog(0.0)


def test_a_hung_controller_is_stopped_by_the_watchdog():
    arm = make()
    arm.arm_watchdog(0.02)
    arm.send_joint_velocity(QD, DT)
    arm.advance(0.5)  # nobody calls for 0.5 s
    s = arm.read_state()
    assert not s.program_running
    np.testing.assert_allclose(s.q, UR.home + QD * 0.02, atol=1e-15)
    assert s.timestamp == pytest.approx(DT + 0.5)


def test_watchdog_in_real_time_with_a_clock():
    clock = FakeClock()
    arm = make(clock=clock)
    arm.arm_watchdog(0.05)
    arm.send_joint_velocity(QD, DT)  # dt is not used in real time: the velocity is held
    clock.t += 0.03
    np.testing.assert_allclose(arm.read_joints(), UR.home + QD * 0.03, atol=1e-12)
    arm.kick()
    clock.t += 0.04  # 40 ms after the kick: inside the timeout
    assert arm.read_state().program_running
    clock.t += 0.5
    s = arm.read_state()
    assert not s.program_running
    np.testing.assert_allclose(s.q, UR.home + QD * (0.03 + 0.05), atol=1e-12)
    assert s.timestamp == pytest.approx(0.57)
    with pytest.raises(RuntimeError):
        arm.advance(0.1)


def test_lost_connection():
    arm = make()
    arm.arm_watchdog(0.01)
    arm.send_joint_velocity(QD, DT)
    before = arm.read_state()
    arm.faults.lose_connection()
    s = arm.read_state()  # the last sample, flagged
    assert not s.connected and not s.can_move and "connection lost" in s.faults()
    assert s.timestamp == before.timestamp
    np.testing.assert_array_equal(s.q, before.q)
    for call in (arm.read_joints, arm.stop, arm.kick, lambda: arm.send_joint_velocity(QD, DT)):
        with pytest.raises(ConnectionLost):
            call()
    assert arm.commands_refused == 1
    arm.advance(0.1)  # the arm keeps its last velocity until its watchdog fires
    assert arm.watchdog_expired
    np.testing.assert_allclose(arm.time, DT + 0.1)
    arm.faults.reconnect()
    s = arm.read_state()
    assert s.connected and not s.program_running  # the watchdog fired meanwhile
    np.testing.assert_allclose(s.q, UR.home + QD * 0.01, atol=1e-15)


@pytest.mark.parametrize("fault, flag", [("protective_stop", "protective stop"),
                                         ("emergency_stop", "emergency stop"),
                                         ("stop_program", "program not running")])
def test_stops_halt_the_arm_and_refuse_commands(fault, flag):
    arm = make()
    arm.send_joint_velocity(QD, DT)
    q = arm.read_joints()
    getattr(arm.faults, fault)()
    s = arm.read_state()
    assert flag in s.faults() and not s.can_move
    assert s.protective_stop == (fault == "protective_stop")
    assert s.emergency_stop == (fault == "emergency_stop")
    assert not s.program_running or fault == "protective_stop"
    np.testing.assert_array_equal(s.qd, np.zeros(6))
    with pytest.raises(MotionRefused, match=flag):
        arm.send_joint_velocity(QD, DT)
    arm.advance(1.0)
    np.testing.assert_array_equal(arm.read_joints(), q)  # nothing moved
    arm.stop()  # a stop is always accepted
    arm.faults.clear()
    assert arm.read_state().can_move
    arm.send_joint_velocity(QD, DT)
    np.testing.assert_array_equal(arm.read_joints(), q + QD * DT)


def test_stalled_timestamp_freezes_the_sample_while_the_arm_moves():
    arm = make()
    arm.send_joint_velocity(QD, DT)
    frozen = arm.read_state()
    arm.faults.stall_timestamp()
    for _ in range(10):
        arm.send_joint_velocity(QD, DT)
    s = arm.read_state()
    assert s.timestamp == frozen.timestamp and s.connected
    np.testing.assert_array_equal(s.q, frozen.q)
    np.testing.assert_array_equal(arm.read_joints(), frozen.q)
    assert arm.time == pytest.approx(11 * DT)  # the controller moved on
    arm.faults.clear()
    np.testing.assert_allclose(arm.read_joints(), UR.home + 11 * QD * DT, atol=1e-14)


def test_exception_on_the_next_call_is_raised_once():
    arm = make()
    arm.faults.raise_on_next_call()
    with pytest.raises(BackendError, match="injected"):
        arm.read_state()
    arm.read_state()  # once only
    arm.faults.raise_on_next_call(TimeoutError("socket timed out"), method="send_joint_velocity")
    arm.read_state()  # another method is not affected
    with pytest.raises(TimeoutError):
        arm.send_joint_velocity(QD, DT)
    np.testing.assert_array_equal(arm.read_joints(), UR.home)  # the failed command moved nothing
    arm.send_joint_velocity(QD, DT)


def test_latency_delays_every_call():
    arm = make()
    arm.faults.set_latency(0.02)
    t0 = time.perf_counter()
    arm.read_state()
    arm.send_joint_velocity(QD, DT)
    assert time.perf_counter() - t0 >= 0.04
    arm.faults.set_latency(0.0)
    t0 = time.perf_counter()
    for _ in range(100):
        arm.read_state()
    assert time.perf_counter() - t0 < 0.04
    with pytest.raises(ValueError):
        arm.faults.set_latency(-1.0)


# ---------------------------------------------------------------- SafeArm: measure → state → command → execute
def _safe_arm():
    flange = UR.fkine(UR.home)
    geom = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)
    return SafeArm(SimulatedRobot(UR, UR.home), geom, SafetyLimits())


def test_measure_state_gives_the_scope_state_and_execute_command_matches_execute():
    from scopepilot.control.state import ControllerMemory, LensCommand

    a, b = _safe_arm(), _safe_arm()
    cmd = LensCommand(p_cam_dot=np.array([0.01, -0.02, 0.005]), psi_target=0.3, psi_rate=None,
                      v_track_cam=np.zeros(3), axial_speed=0.0, tracking_point_uv=np.full(2, np.nan),
                      memory=ControllerMemory())
    for _ in range(20):
        m = a.measure_state(psi_ref=0.3)
        q, lens = b.measure()
        np.testing.assert_array_equal(m.q, q)
        assert m.lens.insertion == lens.insertion and m.lens.psi == lens.psi
        assert m.scope.insertion == lens.insertion and m.scope.psi == lens.psi and m.scope.psi_ref == 0.3
        np.testing.assert_array_equal(m.scope.base_R_cam, lens.base_T_cam[:3, :3])
        np.testing.assert_array_equal(m.scope.z_eef, lens.z_eef)
        assert m.tissue_distance == np.inf  # no tissue model
        assert m.state.can_move
        pa = a.execute_command(m, cmd, DT)
        pb = b.execute(q, lens, cmd.p_cam_dot, DT, psi_target=0.3)
        np.testing.assert_array_equal(pa.qd, pb.qd)
    # None holds the lens: zero velocity, roll kept
    m = a.measure_state()
    a.execute_command(m, None, DT)
    assert np.linalg.norm(a.measure_state().lens.p_cam - m.lens.p_cam) < 1e-12


def test_measure_state_uses_the_tissue_and_propagates_backend_faults():
    from scopepilot.sim.tissue import TissuePlane

    arm = _safe_arm()
    lens = arm.measure_state().lens
    plane = TissuePlane(point=tuple(lens.p_cam + 0.05 * lens.z_eef), normal=tuple(-lens.z_eef))
    assert arm.measure_state(tissue=plane).tissue_distance == pytest.approx(lens.insertion + 0.05)
    arm.backend.faults.protective_stop()
    m = arm.measure_state()
    assert m.state.protective_stop
    with pytest.raises(MotionRefused):
        arm.execute_command(m, None, DT)

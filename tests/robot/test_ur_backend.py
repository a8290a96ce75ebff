"""The UR driver (robot/ur_rtde_backend.py) against the emulator, with ur-rtde's real clients.

The contract of robot/backend.py member by member, each injected fault to the ArmState flag
or exception it demands, then the same faults through the one control loop: FAULT in the
period that first sees the fault, with its cause, and no motion commanded after it. Then a
closed-loop ``scopepilot run`` (LiveRun) on setups/ur3e-emulator.yaml.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

import ur_emulator_kit as kit
from scopepilot.robot.backend import BackendError, ConnectionLost, MotionRefused
from scopepilot.runtime.states import Cause, State

pytest.importorskip("rtde_control")


@pytest.fixture
def emu():
    with kit.emulator(unlock_delay_s=5.0, realtime_priority=30) as e:
        yield e


@pytest.fixture
def arm(emu):
    b = kit.backend(emu)
    yield b
    b.close()


# ---------------------------------------------------------------- the contract
def test_connect_reads_the_joints_where_the_arm_stands_and_the_calibration_from_the_controller(emu):
    from scopepilot.robot.ur3e import UR3e
    from scopepilot.robot.ur_rtde_backend import URBackend

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the controller's table is read: no warning
        b = URBackend(emu.host, UR3e())
    try:
        assert b.calibration_source == "controller"
        s = b.read_state()
        np.testing.assert_allclose(b.read_joints(), kit.iv_d_start(), atol=1e-12)
        assert s.connected and s.program_running and s.can_move and s.faults() == ()
        t0 = s.timestamp
        time.sleep(0.05)
        assert b.read_state().timestamp > t0  # the controller's clock, advancing
    finally:
        b.close()


def test_the_arms_own_factory_calibration_is_applied_from_port_30001():
    from scopepilot.robot.ur3e import UR3e
    from scopepilot.robot.ur_rtde_backend import URBackend

    deltas = {"delta_a": [0, 0.0006, -0.0004, 0, 0, 0], "delta_d": [0.0003, 0.012, -0.012, 0.0002, 0, 0],
              "delta_theta": [0, 0.001, -0.0005, 0, 0, 0.002]}  # UR's paired upper-arm d-offsets are centimetres
    with kit.emulator(calibration=deltas) as cal:
        b = URBackend(cal.host, UR3e())
        try:
            q = b.read_joints()
            nominal, measured = UR3e().fkine(q), b.model.fkine(q)
            from scopepilot.robot.ur_options import DHCalibration, calibrated_model

            truth = calibrated_model(UR3e(), DHCalibration(**deltas)).fkine(q)
            assert b.calibration_source == "controller"
            assert np.abs(measured[:3, 3] - truth[:3, 3]).max() < 1e-9  # the arm's own flange, to the nanometre
            assert np.abs(nominal[:3, 3] - truth[:3, 3]).max() > 5e-4  # the nominal table is off by more than 0.5 mm
        finally:
            b.close()


def test_without_a_calibration_to_read_the_driver_warns_and_says_why(emu):
    from scopepilot.robot.ur3e import UR3e
    from scopepilot.robot.ur_options import URDriverOptions
    from scopepilot.robot.ur_rtde_backend import URBackend

    with pytest.warns(UserWarning, match="no factory calibration applied .*read_calibration is off.*RCM error"):
        b = URBackend(emu.host, UR3e(), URDriverOptions(read_calibration=False))
    assert b.calibration_source is None and np.array_equal(b.model.d, UR3e().d)
    b.close()


def test_a_cb3_model_on_an_e_series_controller_is_refused_naming_the_fix(emu):
    from scopepilot.robot.ur3 import UR3
    from scopepilot.robot.ur_rtde_backend import URBackend

    with pytest.raises(BackendError, match="runs PolyScope 5.*set robot: ur3e"):
        URBackend(emu.host, UR3())


def test_a_missing_controller_is_one_error_naming_the_host():
    from scopepilot.emulators.ur.process import HOSTS, address_free
    from scopepilot.robot.ur3e import UR3e
    from scopepilot.robot.ur_rtde_backend import URBackend

    host = next(h for h in reversed(HOSTS) if address_free(h) and address_free(h, 29999))
    with pytest.raises(BackendError, match=f"cannot open the UR controller at {host}"):
        URBackend(host, UR3e())


def test_streamed_velocities_move_the_arm_within_the_latency_and_the_acceleration(emu, arm):
    q0 = arm.read_joints()
    arm.arm_watchdog(0.05)
    qd = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.1])
    n = kit.stream(arm, qd, 0.5)
    s = emu.state()
    # speedJ at 1.4 rad/s² (the default): 0.1 rad/s after 71 ms, two periods late; then held
    assert s["qd"][5] == pytest.approx(0.1, abs=1e-12)
    moved = s["q"][5] - q0[5]
    elapsed = s["time"] - s["log"][0][0]  # not used below the ramp: bounds only
    ramp = 0.1 / 1.4
    assert 0.1 * (0.5 - ramp / 2 - 0.02) - 0.01 < moved < 0.1 * 0.5 + 0.005 and elapsed > 0
    assert np.allclose(s["q"][:5], q0[:5], atol=1e-12)  # the other joints did not move
    assert s["commands"][9] >= 0.8 * n  # nearly every period's speedJ ran (the guard takes a few)
    arm.stop()
    assert kit.wait_for(lambda: not np.any(emu.state()["qd"]), 0.5)  # at 10 rad/s²: 10 ms
    assert 15 not in emu.state()["commands"]  # speedJ(0), not speedStop: a real-time command never blocks


def test_a_kick_after_a_command_is_not_sent_so_the_command_is_not_overwritten(emu, arm):
    arm.arm_watchdog(0.05)
    n = kit.stream(arm, np.full(6, 0.01), 0.3)
    cmds = emu.state()["commands"]
    assert cmds.get(9, 0) >= 0.8 * n  # had kickWatchdog (99) followed each speedJ, most would be lost
    assert 99 not in cmds


def test_a_stop_the_controller_never_read_is_repeated_by_the_next_kick(emu, arm):
    # the network bunches the stop with the next write: the controller reads only the last; had the
    # kick been kickWatchdog(), the arm would keep 0.1 rad/s with its watchdog kept quiet
    arm.arm_watchdog(0.2)
    kit.stream(arm, np.array([0.1, 0, 0, 0, 0, 0]), 0.3)
    assert emu.state()["qd"][0] == pytest.approx(0.1)
    emu.fault("lose_commands", 1)
    arm.stop()
    time.sleep(0.05)
    assert emu.state()["qd"][0] == pytest.approx(0.1)  # the stop was lost
    for _ in range(3):  # the loop's periods (50 Hz) after a stop send nothing but the kick
        arm.read_state()
        arm.kick()
        time.sleep(0.02)
    assert kit.wait_for(lambda: not np.any(emu.state()["qd"]), 0.5)
    s = emu.state()
    assert not np.any(s["qd"]) and s["program_running"]  # stopped by the repeated stop, not by the watchdog
    assert 99 not in s["commands"]


def test_the_joint_guard_refuses_a_command_the_controllers_limits_refuse(emu):
    arm = kit.backend(emu, safety_check_s=0.1)
    arm.read_state()
    q = arm.read_joints()
    toward_limit = np.zeros(6)
    toward_limit[5] = (2 * np.pi - q[5]) / 0.1 + 1.0  # the check looks 0.1 s ahead: past +2π
    try:
        with pytest.raises(MotionRefused, match="safety limits refuse"):
            arm.send_joint_velocity(toward_limit, kit.DT)
        assert emu.state()["commands"].get(9, 0) == 0  # nothing was sent
        assert emu.state()["commands"].get(37, 0) == 1  # the controller was asked
    finally:
        arm.close()


@pytest.mark.parametrize("fault, flag, refusal", [
    ("protective_stop", "protective_stop", MotionRefused),
    ("emergency_stop", "emergency_stop", MotionRefused),
    ("stop_script", "program_running", MotionRefused),
])
def test_a_stop_on_the_controller_is_a_flag_and_commands_are_refused(emu, arm, fault, flag, refusal):
    arm.arm_watchdog(0.05)
    kit.stream(arm, np.full(6, 0.02), 0.1)
    emu.fault(fault)
    expected = flag != "program_running"  # a stopped program reads program_running False
    assert kit.wait_for(lambda: getattr(arm.read_state(), flag) == expected, 0.5)
    s = arm.read_state()
    assert s.connected and not s.can_move and not s.program_running
    with pytest.raises(refusal, match=fault.replace("_", " ").replace("stop script", "program not running")
                       .replace("emergency stop", "emergency stop")):
        arm.send_joint_velocity(np.zeros(6), kit.DT)
    arm.stop()  # the controller holds the arm already: no error
    assert kit.wait_for(lambda: not np.any(emu.state()["qd"]), 0.5)


def test_an_emergency_stop_is_never_cleared_by_software(emu, arm):
    emu.fault("emergency_stop")
    assert kit.wait_for(lambda: arm.read_state().emergency_stop, 0.5)
    with pytest.raises(MotionRefused, match="never cleared by software"):
        arm.recover(sleep=lambda s: None)
    assert emu.state()["emergency_stop"] and "unlock protective stop" not in emu.state()["dashboard"]


def test_recovery_from_a_protective_stop_waits_unlocks_reuploads_and_rearms(emu, arm):
    arm.arm_watchdog(0.05)
    emu.fault("protective_stop")
    assert kit.wait_for(lambda: arm.read_state().protective_stop, 0.5)
    t0 = time.monotonic()
    arm.recover()
    assert time.monotonic() - t0 >= 4.9  # UR: no unlock within 5 s of the stop
    s = arm.read_state()
    assert s.can_move and s.program_running
    e = emu.state()
    assert e["watchdog"] == ["input_int_register_0", pytest.approx(20.0)]  # re-armed: 1 / 0.05 s
    assert {"close safety popup", "unlock protective stop"} <= set(e["dashboard"])
    kit.stream(arm, np.full(6, 0.01), 0.1)  # and it moves again
    assert emu.state()["qd"][0] == pytest.approx(0.01)


def test_a_stalled_timestamp_reads_as_a_lost_link_after_stale_after_s(emu, arm):
    arm.read_state()
    emu.fault("stall_timestamp")
    t0 = time.monotonic()
    assert kit.wait_for(lambda: not arm.read_state().connected, 0.5)
    assert 0.04 <= time.monotonic() - t0 <= 0.2  # stale_after_s is 0.05 s
    assert "stale data" in arm.cause
    with pytest.raises(ConnectionLost):
        arm.send_joint_velocity(np.zeros(6), kit.DT)
    emu.fault("resume_timestamp")
    assert kit.wait_for(lambda: arm.read_state().connected, 0.5)


def test_slow_replies_are_stale_data(emu, arm):
    arm.read_state()
    emu.fault("slow_replies", 0.2)
    assert kit.wait_for(lambda: not arm.read_state().connected, 0.5)
    assert "stale data" in arm.cause
    emu.fault("slow_replies", 0.0)


def test_a_dropped_connection_is_connected_false_and_commands_raise_connection_lost(emu, arm):
    arm.read_state()
    emu.fault("drop_connection")
    assert kit.wait_for(lambda: not arm.read_state().connected, 1.0)
    with pytest.raises(ConnectionLost):
        arm.send_joint_velocity(np.zeros(6), kit.DT)
    np.testing.assert_allclose(arm.read_state().q, kit.iv_d_start(), atol=1e-12)  # the last sample, stale
    # ur-rtde's receive thread blocks in a read on the silent socket; let data through before closing
    emu.fault("restore_connection")


def test_an_expired_watchdog_stops_the_arm_and_then_refuses_motion(emu, arm):
    arm.arm_watchdog(0.02)
    kit.stream(arm, np.full(6, 0.05), 0.2)
    assert emu.state()["qd"][0] == pytest.approx(0.05)
    time.sleep(0.1)  # the client hangs: no command, no kick
    e = emu.state()
    assert not e["program_running"] and "watchdog" in e["program_stopped_by"] and not np.any(e["qd"])
    assert not arm.read_state().program_running
    with pytest.raises(MotionRefused, match="program not running"):
        arm.send_joint_velocity(np.zeros(6), kit.DT)


def test_servoj_follows_the_integrated_target(emu):
    b = kit.backend(emu, command="servoj")
    try:
        q0 = b.read_joints()
        b.arm_watchdog(0.05)
        kit.stream(b, np.array([0.05, 0, 0, 0, 0, 0]), 0.4)
        moved = emu.state()["q"][0] - q0[0]
        assert moved == pytest.approx(0.05 * 0.4, abs=0.006)  # the servo lags by its time constant
        assert emu.state()["commands"].get(11, 0) > 100
    finally:
        b.close()


# ---------------------------------------------------------------- through the loop and the supervisor
FAULTS = [
    ("protective_stop", (), Cause.PROTECTIVE_STOP),
    ("emergency_stop", (), Cause.EMERGENCY_STOP),
    ("stop_script", (), Cause.PROGRAM_STOPPED),
    ("drop_connection", (), Cause.CONNECTION_LOST),
    ("stall_timestamp", (), Cause.CONNECTION_LOST),
    ("slow_replies", (0.2,), Cause.CONNECTION_LOST),
]


@pytest.mark.parametrize("fault, args, cause", FAULTS, ids=[f[0] for f in FAULTS])
def test_each_fault_ends_in_fault_in_the_period_that_sees_it_and_nothing_moves_after(emu, fault, args, cause):
    rig = kit.LoopRig(emu)
    try:
        rig.run(0.4)
        assert rig.supervisor.state.state is State.TRACKING
        t_fault = rig.now()
        emu.fault(fault, *args)
        periods = rig.run(0.4)
        fault_period = next(p for p in periods if p.state is State.FAULT)
        before = periods[periods.index(fault_period) - 1] if periods.index(fault_period) else None
        # the period before still saw a healthy arm: FAULT came in the first period that saw the fault
        assert before is None or (before.state is not State.FAULT and before.inputs.backend.connected
                                  and not (before.inputs.backend.protective_stop or before.inputs.backend.emergency_stop))
        event = fault_period.decision.events[0]
        # the cause is named; a command refused in the same period may come first (backend_error)
        assert cause in (event.cause, *event.also)
        stale = 0.1 if cause is Cause.CONNECTION_LOST else 0.0  # stale data takes stale_after_s (the rig's) to show
        assert fault_period.t - t_fault <= stale + 0.06  # plus delivery and a loaded host's jitter
        sent_after = [qd for t, qd in rig.backend.sent if t - rig.t0 >= fault_period.t]
        assert all(not np.any(qd) for qd in sent_after)  # no motion commanded after the FAULT
        assert all(p.state is State.FAULT for p in periods[periods.index(fault_period):])  # latched
        undo = {"slow_replies": ("slow_replies", 0.0), "stall_timestamp": ("resume_timestamp",),
                "drop_connection": ("restore_connection",)}
        if fault in undo:  # ur-rtde's receive thread must not be left blocked on a silent socket at close
            emu.fault(*undo[fault])
        e = emu.state()
        assert not np.any(e["qd"]) or not e["program_running"] or fault == "drop_connection"
    finally:
        rig.close()


def test_a_hung_loop_lets_the_controller_watchdog_stop_the_arm_and_the_loop_faults_on_resuming(emu):
    rig = kit.LoopRig(emu, watchdog_s=0.1)
    try:
        rig.run(0.4)
        assert rig.supervisor.state.state is State.TRACKING
        time.sleep(0.3)  # the control process hangs for 3 watchdog timeouts
        e = emu.state()
        assert not e["program_running"] and "watchdog" in e["program_stopped_by"] and not np.any(e["qd"])
        periods = rig.run(0.1)
        assert periods[0].state is State.FAULT
        assert periods[0].decision.events[0].cause in (Cause.WATCHDOG_MISSED, Cause.PROGRAM_STOPPED)
    finally:
        rig.close()


# ---------------------------------------------------------------- scopepilot run
def _closed_loop_run(tmp_path, emu):
    from scopepilot.runtime.live import LiveRun
    from scopepilot.runtime.setup import load_setup

    # the loop under SCHED_FIFO, as a lab runs it (where the host allows it: CI runs as root), so that a
    # loaded test host does not skip the periods a real-time controller would not
    path = kit.setup_file(tmp_path, emu.host, camera={"perception": "mask"}, control={"realtime_priority": 20})
    live = LiveRun(load_setup(path), keys=kit.HeldPedal())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return live.run(3.0)


def test_a_closed_loop_run_tracks_within_the_emulated_latency(tmp_path, emu):
    """The emulator applies a speedJ two controller cycles late and ramps to it at speedJ's acceleration; SafeArm
    plans from the measured joints plus the commands in flight (its Smith predictor, on the controller's clock),
    sends only what the ramp can follow, and corrects a measured RCM error over two latencies, so the shaft stays
    on the trocar while IV-D is tracked. (Planned from the measured joints alone, the same run overshoots into
    FAULT rcm_alarm within 1-4 s; with one period per command in flight and a full correction, 2 of 8 runs did.)"""
    pytest.importorskip("mujoco")
    s = _closed_loop_run(tmp_path, emu)
    assert s.final_state == "TRACKING", s.events
    assert s.rcm_error_max_mm < 0.5  # mm: 0.005-0.12 measured, against the 2 mm alarm


def test_a_closed_loop_run_on_the_emulator_streams_tracks_and_stops_the_arm(tmp_path, emu):
    """The whole path with the real driver: enabled, tracking, speedJ streamed, stopped at the end; a FAULT
    (a loaded host can stall the loop past the stale-data limit) latches with no motion after it."""
    pytest.importorskip("mujoco")
    s = _closed_loop_run(tmp_path, emu)
    controller = emu.state()
    assert s.status == "ok" and s.control_rate_hz == 500
    assert s.periods > 600  # a loaded host skips periods; it must not stall
    ev = [(e.source, e.target, e.cause) for e in s.events]
    assert ev[0] == (State.DISABLED, State.ENABLED, Cause.ENABLE)
    assert any(t is State.TRACKING for _, t, _ in ev)
    assert all(c is not Cause.RCM_ALARM for _, t, c in ev if t is State.FAULT), ev
    assert s.motion_after_fault == 0
    assert controller["commands"].get(9, 0) > 300 and not np.any(controller["qd"])  # moved; the end stopped it
    assert controller["limit_violations"] == 0


def test_a_run_refuses_an_arm_that_stands_off_the_trocar(tmp_path):
    from scopepilot.robot.ur3e import UR3e
    from scopepilot.runtime.live import LiveRun
    from scopepilot.runtime.setup import SetupError, load_setup

    with kit.emulator(q0=UR3e().home) as far:
        live = LiveRun(load_setup(kit.setup_file(tmp_path, far.host)), keys=kit.HeldPedal())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            with pytest.raises(SetupError, match="passes .* mm from trocar.rcm at the measured joints"):
                live.run(1.0)
        assert far.state()["commands"].get(9, 0) == 0

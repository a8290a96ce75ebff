"""Fault injection through the one loop: the simulated arm's faults, a camera's faults, a lapsed enable.

Each fault must end in its documented state (docs/runtime.md) within one control period of
its threshold being crossed; after a FAULT no motion may be commanded until a reset; and
the logger must have every period and every transition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from test_runtime_loop_kit import DT, Rig, ivd
from scopepilot.robot.backend import BackendError
from scopepilot.runtime.states import Cause, MotionMode, State
from scopepilot.runtime.supervisor_inputs import OperatorCommands

STALE = 0.2  # s: SupervisorConfig().stale_frame_s
RATE, LATENCY = 30.0, 0.05  # the synthetic camera (Hz, s)


def tracking_rig(**kwargs) -> Rig:
    """IV-D tracking its tips for 0.5 s, consent given at t = 0; the lens starts 30 mm in, below the
    depth band, so that the arm is moving (advancing slowly) whenever a fault comes."""
    rig = Rig(ivd(duration=5.0, insertion=0.03, depth_v_max=0.01), **kwargs)
    rig.run(0.5)
    assert rig.supervisor.state.state is State.TRACKING
    return rig


def log_is_complete(rig: Rig) -> None:
    """Every period logged once, in order; every transition logged, and only those of the periods."""
    idx = [p.index for p in rig.log.periods]
    assert idx == list(range(len(idx)))
    from_periods = [e for p in rig.log.periods for e in p.decision.events]
    assert rig.log.events == from_periods
    for a, b in zip(rig.log.events, rig.log.events[1:]):
        assert a.target is b.source  # a chain: no transition missing in between


def first(periods, state: State):
    return next(p for p in periods if p.state is state)


def sent_after(rig: Rig, t: float) -> list[np.ndarray]:
    return [qd for ts, qd in rig.backend.sent if ts >= t - 1e-12]


def newest_capture(rig: Rig) -> float:
    return rig.log.periods[-1].observation.capture_time


# ---------------------------------------------------------------- the camera: HOLDING, then back
@pytest.mark.parametrize("fault", ["stall", "drop", "latency"])
def test_a_camera_that_stops_delivering_fresh_frames_holds_within_one_period_of_the_stale_threshold(fault):
    rig = tracking_rig()
    f = rig.source.faults
    if fault == "stall":
        f.stall()
    elif fault == "drop":
        f.drop_frames(12)  # 0.4 s of frames lost
    else:
        f.latency_spike(0.5)  # every frame from now on arrives 0.55 s after its capture
    t_fault = rig.t
    def recover(t):  # the camera comes back after 0.4 s
        if t >= t_fault + 0.4:
            f.resume()
            f.latency_spike(0.0)

    periods = rig.run(1.5, at=recover)
    holding = first(periods, State.HOLDING)
    before = periods[periods.index(holding) - 1]
    # the newest frame that period saw crossed stale_frame_s between the previous period and this one
    crossed = before.observation.capture_time + STALE
    assert before.t <= crossed + 1e-9 < holding.t + 1e-9
    assert holding.t - crossed <= DT + 1e-9
    assert holding.decision.events[0].cause is Cause.STALE_FRAME
    assert holding.mode is MotionMode.HOLD  # the depth band and the limits still act; tracking does not
    # the camera recovers: tracking resumes by itself
    assert periods[-1].state is State.TRACKING and rig.log.events[-1].cause is Cause.TIPS_FOUND
    log_is_complete(rig)


def test_a_detector_exception_holds_in_the_period_its_result_arrives_and_tracking_resumes():
    rig = tracking_rig()
    rig.source.faults.detector_exception(2)
    periods = rig.run(0.5)
    holding = first(periods, State.HOLDING)
    assert holding.observation.error and holding.decision.events[0].cause is Cause.PERCEPTION_ERROR
    prev = periods[periods.index(holding) - 1]
    assert prev.observation.error is None  # the failed frame's result arrived in exactly this period
    assert holding.observation.capture_time + LATENCY <= holding.t + 1e-9 < holding.observation.capture_time + LATENCY + DT
    assert periods[-1].state is State.TRACKING
    log_is_complete(rig)


def test_tips_lost_for_good_hold_then_disable():
    rig = tracking_rig()
    far = rig.truth.tips.at
    rig.truth.tips.at = lambda t: far(t) + np.array([0.0, 0.0, 1.0])  # every tip behind the lens
    periods = rig.run(6.0)
    holding, disabled = first(periods, State.HOLDING), first(periods, State.DISABLED)
    last_seen = periods[periods.index(holding) - 1].observation
    tips_time = max(p.observation.capture_time for p in rig.log.periods if p.observation.detected)
    assert holding.decision.events[0].cause is Cause.TIPS_LOST
    assert 0 <= holding.t - (tips_time + 0.5) <= DT + 1e-9
    assert disabled.decision.events[0].cause is Cause.LOST_LONG
    assert 0 <= disabled.t - (tips_time + 5.0) <= DT + 1e-9
    assert last_seen is not None
    log_is_complete(rig)


# ---------------------------------------------------------------- the arm: FAULT, latched, no motion until reset
class Resettable:
    """An operator who consents throughout and presses reset, then enable, when told to."""

    def __init__(self) -> None:
        self.enabled = True
        self.press: dict[float, OperatorCommands] = {}

    def poll(self, now, state):
        return self.enabled, self.press.pop(round(now, 6), OperatorCommands())


@pytest.mark.parametrize("fault, cause", [
    ("backend_exception", Cause.BACKEND_ERROR),
    ("lost_connection", Cause.CONNECTION_LOST),
    ("protective_stop", Cause.PROTECTIVE_STOP),
    ("emergency_stop", Cause.EMERGENCY_STOP),
    ("send_exception", Cause.BACKEND_ERROR),
])
def test_an_arm_fault_latches_in_its_period_and_nothing_moves_until_reset(fault, cause):
    op = Resettable()
    rig = tracking_rig(operator=op)
    sim = rig.sim
    moving_before = any(np.any(qd != 0) for _, qd in rig.backend.sent[-50:])
    assert moving_before, "the test needs an arm in motion when the fault comes"
    t_fault = rig.t
    {"backend_exception": lambda: sim.faults.raise_on_next_call(BackendError("injected"), method="read_state"),
     "lost_connection": sim.faults.lose_connection,
     "protective_stop": sim.faults.protective_stop,
     "emergency_stop": sim.faults.emergency_stop,
     "send_exception": lambda: sim.faults.raise_on_next_call(BackendError("injected"), method="send_joint_velocity"),
     }[fault]()
    periods = rig.run(0.3)
    fault_period = first(periods, State.FAULT)
    # the threshold is the fault itself: the period that read it (the next one for a failed send)
    allowed = 2 * DT if fault == "send_exception" else DT
    assert fault_period.t - t_fault < allowed - 1e-9
    assert fault_period.decision.events[0].cause is cause
    assert all(p.mode is MotionMode.NONE for p in periods[periods.index(fault_period):])
    assert rig.backend.stops and rig.backend.stops[-1] >= t_fault - 1e-9  # stopped at once, not left holding its speed
    assert all(not np.any(qd) for qd in sent_after(rig, fault_period.t))  # zero velocity, or nothing
    # clear the fault, reset: DISABLED, still nothing moves; a fresh enable in a later period moves again
    sim.faults.clear()
    sim.faults.reconnect()
    t_reset = round(rig.t, 6)
    op.press[t_reset] = OperatorCommands(reset=True)
    op.press[round(t_reset + 5 * DT, 6)] = OperatorCommands(enable=True)
    periods = rig.run(0.4)
    states = [p.state for p in periods]
    assert states[0] is State.DISABLED and rig.log.events[-3].cause is Cause.RESET
    assert all(not np.any(qd) for ts, qd in rig.backend.sent if t_fault <= ts < t_reset + 5 * DT - 1e-9)
    assert periods[-1].state is State.TRACKING
    assert any(np.any(qd) for qd in sent_after(rig, t_reset + 5 * DT))
    log_is_complete(rig)


def test_a_reset_while_the_fault_holds_does_nothing():
    op = Resettable()
    rig = tracking_rig(operator=op)
    rig.sim.faults.protective_stop()
    rig.run(0.1)
    received = rig.sim.commands_received
    op.press[round(rig.t, 6)] = OperatorCommands(reset=True)
    periods = rig.run(0.1)
    assert all(p.state is State.FAULT for p in periods)
    assert rig.sim.commands_received == received and rig.sim.commands_refused == 0  # nothing sent to a stopped arm
    log_is_complete(rig)


def test_a_lapsed_enable_disables_in_its_period_and_sends_zero_velocity():
    op = Resettable()
    rig = tracking_rig(operator=op)
    t_lapse = rig.t
    op.enabled = False
    periods = rig.run(0.2)
    assert periods[0].state is State.DISABLED and periods[0].t == t_lapse
    assert periods[0].decision.events[0].cause is Cause.ENABLE_LAPSED
    assert all(p.mode is MotionMode.NONE for p in periods)
    assert rig.backend.stops and rig.backend.stops[-1] == t_lapse
    qds = sent_after(rig, t_lapse)
    assert qds and all(not np.any(qd) for qd in qds)  # DISABLED commands zero joint velocity
    log_is_complete(rig)


def test_a_loop_that_overruns_its_watchdog_faults_and_the_arm_stops_itself():
    rig = tracking_rig(watchdog_s=0.02)
    rig.t = round(rig.t + 0.05, 9)  # the loop hung for 50 ms
    rig.sim.advance(0.05)  # and the arm's controller felt it: its watchdog fired
    periods = rig.run(0.05)
    assert periods[0].state is State.FAULT
    assert periods[0].decision.events[0].cause is Cause.WATCHDOG_MISSED
    assert not rig.sim.read_state().program_running  # the arm stopped itself
    log_is_complete(rig)


def test_an_rcm_alarm_faults_and_the_safe_arm_stops():
    rig = tracking_rig()
    q = rig.sim._q.copy()
    rig.sim._q = q + np.array([0.0, 0.0, 0.0, 0.05, 0.0, 0.0])  # a wrist joint slips: the shaft leaves the trocar
    periods = rig.run(0.05)
    assert periods[0].state is State.FAULT and periods[0].decision.events[0].cause is Cause.RCM_ALARM
    assert periods[0].measured is None and math.isfinite(periods[0].t)
    assert all(not np.any(qd) for qd in sent_after(rig, periods[0].t))
    log_is_complete(rig)


# ---------------------------------------------------------------- the operator's reset asks the arm to recover
class ArmRecovery:
    """A ``recover()`` for the simulated arm, as a real driver's: it clears what the arm holds, never an e-stop."""

    def __init__(self, sim) -> None:
        self.sim, self.calls = sim, 0

    def __call__(self) -> None:
        from scopepilot.robot.backend import MotionRefused

        self.calls += 1
        if self.sim.faults.emergency:
            raise MotionRefused("an emergency stop is never cleared by software: release the button")
        self.sim.faults.clear()


def test_a_reset_of_a_protective_stop_recovers_the_arm_then_disables_and_a_fresh_enable_moves():
    op = Resettable()
    rig = tracking_rig(operator=op)
    rig.sim.recover = recovery = ArmRecovery(rig.sim)
    t_fault = rig.t
    rig.sim.faults.protective_stop()
    rig.run(0.1)
    assert rig.supervisor.state.state is State.FAULT and recovery.calls == 0  # only the operator recovers
    t_reset = round(rig.t, 6)
    op.press[t_reset] = OperatorCommands(reset=True)
    op.press[round(t_reset + 5 * DT, 6)] = OperatorCommands(enable=True)
    periods = rig.run(0.4)
    assert recovery.calls == 1
    assert periods[0].state is State.DISABLED and periods[0].decision.events[0].cause is Cause.RESET
    assert all(not np.any(qd) for ts, qd in rig.backend.sent if t_fault <= ts < t_reset + 5 * DT - 1e-9)
    assert periods[-1].state is State.TRACKING and any(np.any(qd) for qd in sent_after(rig, t_reset + 5 * DT))
    log_is_complete(rig)


def test_a_reset_never_clears_an_e_stop_and_says_why():
    op = Resettable()
    rig = tracking_rig(operator=op)
    rig.sim.recover = recovery = ArmRecovery(rig.sim)
    rig.sim.faults.emergency_stop()
    rig.run(0.1)
    op.press[round(rig.t, 6)] = OperatorCommands(reset=True)
    periods = rig.run(0.1)
    assert recovery.calls == 1 and all(p.state is State.FAULT for p in periods)
    assert "recovery refused" in periods[1].error and "emergency stop" in periods[1].error


def test_a_reset_of_a_fault_the_arm_does_not_hold_does_not_call_recovery():
    op = Resettable()
    rig = tracking_rig(operator=op, watchdog_s=None)
    rig.sim.recover = recovery = ArmRecovery(rig.sim)
    rig.sim._q = rig.sim._q + np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0])  # pushed off the trocar: the RCM alarm
    rig.run(0.05)
    assert rig.supervisor.state.state is State.FAULT and rig.supervisor.state.cause is Cause.RCM_ALARM
    op.press[round(rig.t, 6)] = OperatorCommands(reset=True)
    periods = rig.run(0.05)
    assert recovery.calls == 0 and all(p.state is State.FAULT for p in periods)  # the alarm still holds


def _interrupt_inside_compiled_code() -> SystemError:
    """What numba's dispatcher raises when Ctrl-C or SIGTERM lands while it runs (seen in a compare run)."""
    err = SystemError("CPUDispatcher(<function ik_solve>) returned a result with an exception set")
    err.__cause__ = KeyboardInterrupt()
    return err


@pytest.mark.parametrize("method", ["read_state", "send_joint_velocity"])
def test_an_interrupt_inside_compiled_code_ends_the_run_as_an_interrupt_not_a_fault(method):
    rig = tracking_rig()
    rig.sim.faults.raise_on_next_call(_interrupt_inside_compiled_code(), method=method)
    with pytest.raises(KeyboardInterrupt):
        rig.run(0.1)
    assert rig.supervisor.state.state is not State.FAULT

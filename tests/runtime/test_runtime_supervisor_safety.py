"""What the supervisor guarantees whatever arrives: nothing moves after a fault until reset and a fresh enable,
precedence when causes arrive together (fault beats holding beats tracking), lapsed enable stops in the
same period, and the operator's take-over, hand-back and jog."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime_helpers import CONFIG, DT, NO_TIPS, at, inputs
from scopepilot.runtime import (BackendStatus, Cause, HeartbeatEnable, HeldKeys, HoldToEnable, JogCommand, KeyAction,
                                KeyEvent, MotionMode, OperatorCommands, State, Supervisor, SupervisorConfig,
                                SupervisorInputs, initial_state, step)
from scopepilot.config import unitless_float_fields
from scopepilot.runtime.transitions import fault_active, perception_ok

S = State

AGES = st.sampled_from([0.0, 0.01, 0.01, 0.01, 0.19, 0.21, 0.49, 0.5, 4.99, 5.0, 10.0, math.inf, math.nan])


def _one_in(n: int):
    return st.integers(0, n - 1).map(lambda k: k == 0)


BACKENDS = st.builds(BackendStatus, connected=st.booleans(), protective_stop=st.booleans(),
                     emergency_stop=st.booleans(), program_running=st.booleans(), error=st.booleans())
# commands now and then, faults rarely, so that healthy stretches, resets and fresh enables all happen
COMMANDS = st.builds(OperatorCommands, enable=_one_in(3), hold=_one_in(10), reset=_one_in(4), stop=_one_in(15),
                     take_over=_one_in(15), hand_back=_one_in(5),
                     jog=st.one_of(*[st.none()] * 5, st.sampled_from(JogCommand)))
BACKEND = st.one_of(*[st.just(BackendStatus.healthy())] * 15, BACKENDS)
PERIOD = st.builds(SupervisorInputs, enabled=_one_in(8).map(lambda k: not k), frame_age_s=AGES,
                   tips_age_s=AGES, perception_error=_one_in(10), backend=BACKEND,
                   watchdog_missed=_one_in(40), rcm_alarm=_one_in(40), commands=COMMANDS)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(PERIOD, min_size=1, max_size=60), st.sampled_from(list(State)))
def test_whatever_arrives_each_period_keeps_the_invariants(periods, start):
    state = at(start, armed=True)
    latched = start is S.FAULT   # from a fault until reset + a later enable
    reset_seen = False
    for k, period in enumerate(periods):
        now = 1.0 + k * DT
        decision = step(period, state, CONFIG, now)
        assert len(decision.events) <= 1
        for event in decision.events:
            assert (event.time, event.source, event.target) == (now, state.state, decision.state.state)
        if decision.state.state is S.FAULT:
            latched, reset_seen = True, False
        elif latched and decision.events and decision.events[0].cause is Cause.RESET:
            reset_seen = True
        elif latched and reset_seen and decision.events and (
                (decision.events[0].source is S.DISABLED and decision.events[0].cause is Cause.ENABLE)
                # after the reset the operator took the arm over and handed it back with the enable held:
                # an operator's act too, and it enters ENABLED disarmed (no tracking until a fresh enable)
                or (decision.events[0].source is S.MANUAL and decision.events[0].cause is Cause.HAND_BACK)):
            latched = False
        if latched:
            assert decision.mode is MotionMode.NONE, "motion after a fault before reset + enable"
        if not period.enabled or fault_active(period):
            assert decision.mode is MotionMode.NONE
        if decision.mode is MotionMode.TRACK:
            assert perception_ok(period, CONFIG) and period.backend.program_running
        if decision.mode is MotionMode.JOG:
            assert decision.jog is period.commands.jog is not None
        else:
            assert decision.jog is None
        state = decision.state


def test_a_reset_with_the_fault_still_present_is_refused():
    decision = step(inputs(backend=dict(emergency_stop=True), commands=dict(reset=True)), at(S.FAULT), CONFIG, 1.0)
    assert decision.state.state is S.FAULT and decision.events == () and decision.mode is MotionMode.NONE


def test_a_reset_goes_to_disabled_and_motion_needs_a_fresh_enable_in_a_later_period():
    sup = Supervisor(CONFIG, now=0.0)
    sup.state = at(S.FAULT)
    both = sup.update(inputs(commands=dict(reset=True, enable=True)), 1.0)
    assert both.state.state is S.DISABLED and both.mode is MotionMode.NONE
    assert sup.update(inputs(), 1.002).mode is MotionMode.NONE          # no restart by itself
    assert sup.update(inputs(commands=dict(enable=True)), 1.004).state.state is S.ENABLED
    assert sup.update(inputs(), 1.006).mode is MotionMode.TRACK


def test_a_fault_beats_holding_and_disabling_when_they_arrive_together():
    everything = inputs(enabled=False, frame_age_s=10.0, tips_age_s=10.0, perception_error=True,
                        backend=dict(protective_stop=True), rcm_alarm=True,
                        commands=dict(stop=True, hold=True, take_over=True, jog=JogCommand.ZOOM_IN))
    decision = step(everything, at(S.TRACKING), CONFIG, 1.0)
    (event,) = decision.events
    assert (event.target, event.cause) == (S.FAULT, Cause.PROTECTIVE_STOP)
    assert {Cause.RCM_ALARM, Cause.STOP, Cause.ENABLE_LAPSED, Cause.LOST_LONG, Cause.STALE_FRAME,
            Cause.TIPS_LOST, Cause.PERCEPTION_ERROR} <= set(event.also)
    assert decision.mode is MotionMode.NONE


def test_holding_beats_tracking_when_a_stale_frame_arrives_with_tips():
    # tips seen recently but the frame is stale: HOLDING stays, TRACKING holds, armed ENABLED waits
    stale_with_tips = inputs(frame_age_s=0.3, tips_age_s=0.01)
    assert step(stale_with_tips, at(S.TRACKING), CONFIG, 1.0).state.state is S.HOLDING
    assert step(stale_with_tips, at(S.HOLDING), CONFIG, 1.0).events == ()
    assert step(stale_with_tips, at(S.ENABLED), CONFIG, 1.0).mode is MotionMode.HOLD
    error_with_tips = inputs(perception_error=True)
    assert step(error_with_tips, at(S.HOLDING), CONFIG, 1.0).mode is MotionMode.HOLD


def test_a_lapse_or_a_long_loss_beats_holding_and_pausing():
    lapse_and_stale = inputs(enabled=False, frame_age_s=0.3, commands=dict(hold=True))
    assert step(lapse_and_stale, at(S.TRACKING), CONFIG, 1.0).events[0].cause is Cause.ENABLE_LAPSED
    long_and_hold = inputs(tips_age_s=6.0, commands=dict(hold=True))
    assert step(long_and_hold, at(S.TRACKING), CONFIG, 1.0).state.state is S.DISABLED


def test_a_lapsed_heartbeat_stops_motion_in_the_period_its_timeout_is_crossed():
    console, sup = HeartbeatEnable(timeout_s=0.25), Supervisor(CONFIG, now=0.0)
    sup.state = at(S.TRACKING)
    last_beat = 1.0
    for k in range(200):
        now = 0.9 + k * DT
        if now <= last_beat:
            console.beat(now)
        decision = sup.update(inputs(enabled=console.active(now)), now)
        if now - console.last_beat < 0.25:
            assert decision.mode is MotionMode.TRACK
        else:   # the first period at or past the timeout already commands nothing
            assert decision.mode is MotionMode.NONE and sup.state.state is S.DISABLED
    assert sup.state.cause is Cause.ENABLE_LAPSED


def test_a_released_pedal_stops_motion_in_that_period():
    keys = HeldKeys()
    pedal, sup = HoldToEnable(keys, "KEY_B"), Supervisor(CONFIG, now=0.0)
    keys.apply([KeyEvent("KEY_B", KeyAction.DOWN, 0.5)])
    sup.state = at(S.TRACKING)
    assert sup.update(inputs(enabled=pedal.active(1.0)), 1.0).mode is MotionMode.TRACK
    keys.apply([KeyEvent("KEY_B", KeyAction.UP, 1.002)])
    assert sup.update(inputs(enabled=pedal.active(1.002)), 1.002).mode is MotionMode.NONE


def test_take_over_commands_nothing_until_hand_back_and_hand_back_does_not_resume_tracking():
    sup = Supervisor(CONFIG, now=0.0)
    sup.state = at(S.TRACKING)
    assert sup.update(inputs(commands=dict(take_over=True)), 1.0).mode is MotionMode.NONE
    assert sup.update(inputs(enabled=False, commands=dict(jog=JogCommand.PAN_UP)), 1.002).mode is MotionMode.NONE
    assert sup.state.state is S.MANUAL            # a lapse does not end a take-over: nothing moves anyway
    back = sup.update(inputs(commands=dict(hand_back=True)), 1.004)
    assert back.state.state is S.ENABLED and back.mode is MotionMode.HOLD
    assert sup.update(inputs(), 1.006).mode is MotionMode.HOLD    # tips in view, but tracking is disarmed
    assert sup.update(inputs(commands=dict(enable=True)), 1.008).mode is MotionMode.TRACK


def test_hand_back_while_the_arm_program_is_stopped_goes_to_disabled():
    decision = step(inputs(backend=dict(program_running=False), commands=dict(hand_back=True)), at(S.MANUAL),
                    CONFIG, 1.0)
    assert decision.state.state is S.DISABLED


def test_a_jog_pauses_tracking_and_the_controller_does_not_undo_it():
    sup = Supervisor(CONFIG, now=0.0)
    sup.state = at(S.TRACKING)
    jog = sup.update(inputs(commands=dict(jog=JogCommand.ZOOM_OUT)), 1.0)
    assert (jog.state.state, jog.mode, jog.jog) == (S.ENABLED, MotionMode.JOG, JogCommand.ZOOM_OUT)
    assert sup.update(inputs(commands=dict(jog=JogCommand.ZOOM_OUT)), 1.002).mode is MotionMode.JOG
    assert sup.update(inputs(), 1.004).mode is MotionMode.HOLD
    assert sup.update(inputs(commands=dict(enable=True, jog=JogCommand.PAN_UP)), 1.006).mode is MotionMode.JOG
    assert sup.update(inputs(commands=dict(enable=True)), 1.008).mode is MotionMode.TRACK


def test_a_jog_needs_an_enable_and_never_moves_in_disabled_or_fault():
    for state in (S.DISABLED, S.FAULT, S.MANUAL):
        assert step(inputs(commands=dict(jog=JogCommand.PAN_RIGHT)), at(state), CONFIG, 1.0).mode is MotionMode.NONE


def test_enable_needs_the_required_sources_and_a_running_program():
    assert step(inputs(enabled=False, commands=dict(enable=True)), at(S.DISABLED), CONFIG, 1.0).events == ()
    not_running = inputs(backend=dict(program_running=False), commands=dict(enable=True))
    assert step(not_running, at(S.DISABLED), CONFIG, 1.0).events == ()


def test_enabled_without_tips_holds_without_timing_out():
    decision = step(inputs(**NO_TIPS), at(S.ENABLED, armed=True), CONFIG, 100.0)
    assert decision.events == () and decision.mode is MotionMode.HOLD


def test_the_first_period_starts_disabled():
    state = initial_state(0.0)
    assert (state.state, state.cause, state.tracking_armed) == (S.DISABLED, Cause.STARTUP, False)
    assert step(inputs(), state, CONFIG, 0.002).mode is MotionMode.NONE


def test_a_time_that_is_not_finite_is_refused():
    with pytest.raises(ValueError, match="finite"):
        step(inputs(), initial_state(0.0), CONFIG, math.nan)


@pytest.mark.parametrize("bad", [dict(lost_tips_disable_s=0.4), dict(stale_frame_s=0.0), dict(stale_frame_s=-1.0),
                                 dict(lost_tips_hold_s=math.inf), dict(stale_frame_s=True), dict(unknown=1.0)])
def test_thresholds_are_validated(bad):
    with pytest.raises(ValueError):
        SupervisorConfig(**bad)


def test_every_threshold_has_a_unit():
    assert unitless_float_fields(SupervisorConfig) == []

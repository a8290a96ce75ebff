"""Every row of the transition table fires, from every state it names, in the period its condition first holds.

``SCENARIOS`` gives, for each (from, cause, to) of the table, the tracking flag and the
change to a healthy period that should fire that row; a test fails when a row of
``TRANSITIONS`` has no scenario, so a new row cannot go untested.
"""

from __future__ import annotations

import math

import pytest

from runtime_helpers import CONFIG, DT, NO_TIPS, at, inputs
from scopepilot.runtime import TRANSITIONS, Cause, JogCommand, MotionMode, State, step
from scopepilot.runtime.states import MODE_OF_STATE
from scopepilot.runtime.transitions import NOT_FAULT

S = State
FAULT_TRIGGERS = {
    Cause.EMERGENCY_STOP: dict(backend=dict(emergency_stop=True)),
    Cause.PROTECTIVE_STOP: dict(backend=dict(protective_stop=True)),
    Cause.CONNECTION_LOST: dict(backend=dict(connected=False)),
    Cause.BACKEND_ERROR: dict(backend=dict(error=True)),
    Cause.WATCHDOG_MISSED: dict(watchdog_missed=True),
    Cause.RCM_ALARM: dict(rcm_alarm=True),
}

# (from, cause, to) → (tracking armed, change to a healthy period)
SCENARIOS: dict[tuple[State, Cause, State], tuple[bool, dict]] = {
    **{(src, cause, S.FAULT): (True, trigger) for cause, trigger in FAULT_TRIGGERS.items() for src in NOT_FAULT},
    **{(src, Cause.PROGRAM_STOPPED, S.FAULT): (True, dict(backend=dict(program_running=False)))
       for src in (S.ENABLED, S.TRACKING, S.HOLDING)},
    (S.FAULT, Cause.RESET, S.DISABLED): (False, dict(commands=dict(reset=True))),
    **{(src, Cause.STOP, S.DISABLED): (True, dict(commands=dict(stop=True)))
       for src in (S.ENABLED, S.TRACKING, S.HOLDING, S.MANUAL)},
    **{(src, Cause.TAKE_OVER, S.MANUAL): (True, dict(commands=dict(take_over=True)))
       for src in (S.DISABLED, S.ENABLED, S.TRACKING, S.HOLDING)},
    (S.MANUAL, Cause.HAND_BACK, S.ENABLED): (False, dict(commands=dict(hand_back=True))),
    (S.MANUAL, Cause.HAND_BACK, S.DISABLED): (False, dict(enabled=False, commands=dict(hand_back=True))),
    **{(src, Cause.ENABLE_LAPSED, S.DISABLED): (True, dict(enabled=False))
       for src in (S.ENABLED, S.TRACKING, S.HOLDING)},
    **{(src, Cause.LOST_LONG, S.DISABLED): (True, dict(tips_age_s=5.0)) for src in (S.TRACKING, S.HOLDING)},
    **{(src, Cause.HOLD, S.ENABLED): (True, dict(commands=dict(hold=True)))
       for src in (S.TRACKING, S.HOLDING, S.ENABLED)},
    **{(src, Cause.JOG, S.ENABLED): (True, dict(commands=dict(jog=JogCommand.PAN_LEFT)))
       for src in (S.TRACKING, S.HOLDING, S.ENABLED)},
    (S.TRACKING, Cause.STALE_FRAME, S.HOLDING): (True, dict(frame_age_s=0.21)),
    (S.TRACKING, Cause.PERCEPTION_ERROR, S.HOLDING): (True, dict(perception_error=True)),
    (S.TRACKING, Cause.TIPS_LOST, S.HOLDING): (True, dict(tips_age_s=0.5)),
    (S.HOLDING, Cause.TIPS_FOUND, S.TRACKING): (True, {}),
    (S.ENABLED, Cause.ENABLE, S.TRACKING): (False, dict(commands=dict(enable=True))),
    (S.ENABLED, Cause.TIPS_FOUND, S.TRACKING): (True, {}),
    (S.ENABLED, Cause.ENABLE, S.ENABLED): (False, dict(**NO_TIPS, commands=dict(enable=True))),
    (S.DISABLED, Cause.ENABLE, S.ENABLED): (False, dict(commands=dict(enable=True))),
}


def _table_keys() -> set[tuple[State, Cause, State]]:
    return {(src, row.cause, row.target) for row in TRANSITIONS for src in row.sources}


def test_every_row_of_the_table_has_a_scenario_and_no_scenario_is_outside_it():
    assert _table_keys() == set(SCENARIOS)


@pytest.mark.parametrize("key", sorted(SCENARIOS, key=str), ids=lambda k: f"{k[0].value}-{k[1].value}-{k[2].value}")
def test_the_row_fires_in_the_period_of_its_trigger(key):
    source, cause, target = key
    armed, change = SCENARIOS[key]
    decision = step(inputs(**change), at(source, armed), CONFIG, now=1.0)
    assert [(e.time, e.source, e.cause, e.target) for e in decision.events] == [(1.0, source, cause, target)]
    assert decision.state.state is target and decision.state.cause is cause
    jog = inputs(**change).commands.jog
    expected = MotionMode.JOG if target is S.ENABLED and jog is not None else MODE_OF_STATE[target]
    assert decision.mode is expected


@pytest.mark.parametrize("source", list(State), ids=lambda s: s.value)
def test_a_healthy_period_changes_nothing_but_what_adds_tracking(source):
    # with nothing wrong and no command, only "tips found" may fire (HOLDING, armed ENABLED)
    decision = step(inputs(), at(source, armed=True), CONFIG, now=1.0)
    causes = [e.cause for e in decision.events]
    assert causes == ([Cause.TIPS_FOUND] if source in (S.HOLDING, S.ENABLED) else [])


# ------------------------------------------------------------------ thresholds crossed in time
def _run(state: State, period_inputs, t_end: float, t0: float = 1.0):
    """Step every DT from t0 to t_end; returns [(now, decision)] (the inputs are a function of now)."""
    current, out = at(state), []
    n = int(round((t_end - t0) / DT))
    for k in range(n + 1):
        now = t0 + k * DT
        decision = step(period_inputs(now), current, CONFIG, now)
        current = decision.state
        out.append((now, decision))
    return out


def _first(run, cause):
    return next(now for now, d in run if any(e.cause is cause for e in d.events))


def test_a_stalled_camera_holds_then_disables_each_in_the_period_its_threshold_is_crossed():
    t_stall = 1.0   # the last frame (with tips) was captured here, and none after
    run = _run(S.TRACKING, lambda now: inputs(frame_age_s=now - t_stall, tips_age_s=now - t_stall), t_end=6.5)
    first_stale = next(now for now, _ in run if now - t_stall > CONFIG.stale_frame_s)
    first_long = next(now for now, _ in run if now - t_stall >= CONFIG.lost_tips_disable_s)
    assert _first(run, Cause.STALE_FRAME) == first_stale
    assert 0 < first_stale - (t_stall + CONFIG.stale_frame_s) <= DT + 1e-12
    assert _first(run, Cause.LOST_LONG) == first_long
    assert 0 <= first_long - (t_stall + CONFIG.lost_tips_disable_s) <= DT + 1e-12
    modes = {now: d.mode for now, d in run}
    assert all(m is MotionMode.TRACK for now, m in modes.items() if now < first_stale)
    assert all(m is MotionMode.HOLD for now, m in modes.items() if first_stale <= now < first_long)
    assert all(m is MotionMode.NONE for now, m in modes.items() if now >= first_long)


def test_lost_tips_with_fresh_frames_hold_then_disable_in_the_period_of_each_threshold():
    t_last = 1.0
    run = _run(S.TRACKING, lambda now: inputs(tips_age_s=now - t_last), t_end=6.5)
    first_lost = next(now for now, _ in run if now - t_last >= CONFIG.lost_tips_hold_s)
    first_long = next(now for now, _ in run if now - t_last >= CONFIG.lost_tips_disable_s)
    assert _first(run, Cause.TIPS_LOST) == first_lost
    assert _first(run, Cause.LOST_LONG) == first_long
    states = {now: d.state.state for now, d in run}
    assert all(s is S.TRACKING for now, s in states.items() if now < first_lost)
    assert all(s is S.HOLDING for now, s in states.items() if first_lost <= now < first_long)
    assert all(s is S.DISABLED for now, s in states.items() if now >= first_long)


def test_tips_coming_back_before_the_long_loss_resume_tracking_in_that_period():
    seen_again = 2.0
    run = _run(S.TRACKING, lambda now: inputs(tips_age_s=0.01 if now >= seen_again else now - 1.0), t_end=2.1)
    assert _first(run, Cause.TIPS_FOUND) == next(now for now, _ in run if now >= seen_again)
    assert run[-1][1].mode is MotionMode.TRACK


def test_a_perception_error_holds_in_the_period_it_is_reported():
    t_error = 1.5
    run = _run(S.TRACKING, lambda now: inputs(perception_error=now >= t_error), t_end=1.6)
    assert _first(run, Cause.PERCEPTION_ERROR) == next(now for now, _ in run if now >= t_error)


@pytest.mark.parametrize("cause", list(FAULT_TRIGGERS) + [Cause.PROGRAM_STOPPED], ids=lambda c: c.value)
def test_a_fault_latches_in_the_period_it_is_reported_and_commands_nothing_from_then_on(cause):
    trigger = FAULT_TRIGGERS.get(cause, dict(backend=dict(program_running=False)))
    t_fault, t_clear = 1.5, 1.6   # the cause goes away again: the fault stays latched
    run = _run(S.TRACKING, lambda now: inputs(**(trigger if t_fault <= now < t_clear else {})), t_end=2.0)
    assert _first(run, cause) == next(now for now, _ in run if now >= t_fault)
    assert all(d.mode is MotionMode.TRACK for now, d in run if now < t_fault)
    assert all(d.mode is MotionMode.NONE and d.state.state is S.FAULT for now, d in run if now >= t_fault)


def test_nan_ages_read_as_stale_and_lost_never_as_fresh():
    for change in (dict(frame_age_s=math.nan), dict(tips_age_s=math.nan)):
        decision = step(inputs(**change), at(S.TRACKING), CONFIG, now=1.0)
        assert decision.mode is not MotionMode.TRACK
        assert step(inputs(**change), at(S.HOLDING), CONFIG, now=1.0).state.state is not S.TRACKING
        assert step(inputs(**change), at(S.ENABLED), CONFIG, now=1.0).state.state is S.ENABLED

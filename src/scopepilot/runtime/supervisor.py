"""The safety supervisor: one state machine deciding, once per control period, what may move.

``step(inputs, state, config, now) → Decision(new state, motion mode, events)`` is a pure
function: no clock, no device, no hidden memory. The single control loop calls it every
period before it commands anything, and commands only what the returned
:class:`~scopepilot.runtime.states.MotionMode` allows:

- ``none``: zero joint velocity (DISABLED, MANUAL, FAULT);
- ``hold``: no tracking, but the depth band, the insertion and tissue limits and the RCM
  correction still act (ENABLED, HOLDING);
- ``track``: the controller's command (TRACKING);
- ``jog``: the operator's manual move (ENABLED while a jog is held), through the same
  safety layer.

The transitions are the rows of :data:`scopepilot.runtime.transitions.TRANSITIONS`, in
order of precedence, so a fault beats a hold and a hold beats tracking when several
causes arrive in one period. At most one row fires per period, and every row that
removes motion leaves straight from each state it applies to: a lapsed enable, a fault or
a long loss stops motion in the very period its threshold is crossed. Every transition is
returned as an :class:`Event` (time, from, to, cause) for the log.

A FAULT is latched: only ``commands.reset`` leaves it, once no fault condition holds, and
only to DISABLED; motion then needs a fresh ``commands.enable`` in a later period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from scopepilot.runtime.jog import JogCommand
from scopepilot.runtime.states import MODE_OF_STATE, Cause, MotionMode, State
from scopepilot.runtime.supervisor_config import SupervisorConfig
from scopepilot.runtime.supervisor_inputs import SupervisorInputs
from scopepilot.runtime.transitions import TRANSITIONS, Transition


@dataclass(frozen=True)
class SupervisorState:
    """Where the supervisor stands between two periods.

    Parameters
    ----------
    state : State
        The current state.
    since : float
        When it was entered (s, the loop's monotonic clock).
    cause : Cause
        Why it was entered (or last re-armed).
    tracking_armed : bool
        Whether ENABLED starts tracking on its own once tips are seen: set by an enable,
        cleared by a hold, a jog or a hand-back. Only read in ENABLED, and every row that
        enters ENABLED sets it.
    """

    state: State
    since: float
    cause: Cause
    tracking_armed: bool = False


@dataclass(frozen=True)
class Event:
    """One transition, as the log records it.

    Parameters
    ----------
    time : float
        The period in which it happened (s).
    source, target : State
        From and to (equal for a row that only arms or disarms tracking).
    cause : Cause
        The cause of the row that fired.
    also : tuple of Cause
        Other causes that held in the same period but lost on precedence (for the log).
    """

    time: float
    source: State
    target: State
    cause: Cause
    also: tuple[Cause, ...] = ()


@dataclass(frozen=True)
class Decision:
    """What one period decided.

    Parameters
    ----------
    state : SupervisorState
        The state to pass to the next :func:`step`.
    mode : MotionMode
        What the loop may command this period.
    events : tuple of Event
        The transition of this period (empty or one).
    jog : JogCommand or None
        The jog to execute, set exactly when ``mode`` is ``jog``.
    """

    state: SupervisorState
    mode: MotionMode
    events: tuple[Event, ...]
    jog: JogCommand | None = None


def initial_state(now: float) -> SupervisorState:
    """DISABLED at start-up, nothing armed (``now`` in s)."""
    return SupervisorState(State.DISABLED, since=now, cause=Cause.STARTUP)


def motion_mode(state: State, jog: JogCommand | None) -> MotionMode:
    """The motion mode of ``state``; ENABLED jogs while a jog is held."""
    if state is State.ENABLED and jog is not None:
        return MotionMode.JOG
    return MODE_OF_STATE[state]


def _matching(inputs: SupervisorInputs, state: SupervisorState, config: SupervisorConfig) -> list[Transition]:
    return [row for row in TRANSITIONS
            if state.state in row.sources and row.guard(inputs, config, state.tracking_armed)]


def _enter(state: SupervisorState, row: Transition, now: float) -> SupervisorState:
    armed = state.tracking_armed if row.arms is None else row.arms
    since = state.since if row.target is state.state else now
    return replace(state, state=row.target, since=since, cause=row.cause, tracking_armed=armed)


def step(inputs: SupervisorInputs, state: SupervisorState, config: SupervisorConfig, now: float) -> Decision:
    """One control period of the supervisor.

    Parameters
    ----------
    inputs : SupervisorInputs
        This period's enable, ages, perception flag, backend status, watchdog, RCM alarm
        and operator commands.
    state : SupervisorState
        The state the previous period returned (:func:`initial_state` at start-up).
    config : SupervisorConfig
        The thresholds.
    now : float
        This period's time (s, the loop's monotonic clock), stamped on the events.

    Returns
    -------
    Decision
        The new state, the motion mode allowed this period and the transition, if any.

    Examples
    --------
    >>> from scopepilot.runtime.supervisor_inputs import BackendStatus, OperatorCommands
    >>> ok = dict(enabled=True, frame_age_s=0.01, tips_age_s=0.01, perception_error=False,
    ...           backend=BackendStatus.healthy(), watchdog_missed=False, rcm_alarm=False)
    >>> d = step(SupervisorInputs(**ok, commands=OperatorCommands(enable=True)), initial_state(0.0),
    ...          SupervisorConfig(), now=0.002)
    >>> d.state.state.value, d.mode.value
    ('ENABLED', 'hold')
    >>> d = step(SupervisorInputs(**ok), d.state, SupervisorConfig(), now=0.004)
    >>> d.state.state.value, d.mode.value, d.events[0].cause.value
    ('TRACKING', 'track', 'tips_found')
    """
    if not math.isfinite(now):
        raise ValueError(f"now must be a finite time (s), got {now}")
    rows = _matching(inputs, state, config)
    events: tuple[Event, ...] = ()
    if rows:
        fired = rows[0]
        also = tuple(dict.fromkeys(r.cause for r in rows[1:] if r.cause is not fired.cause))
        events = (Event(now, state.state, fired.target, fired.cause, also),)
        state = _enter(state, fired, now)
    mode = motion_mode(state.state, inputs.commands.jog)
    return Decision(state, mode, events, inputs.commands.jog if mode is MotionMode.JOG else None)


class Supervisor:
    """A thin holder of the supervisor's state around :func:`step`, for a loop that prefers an object.

    Parameters
    ----------
    config : SupervisorConfig
        The thresholds.
    now : float
        Start-up time (s).
    """

    def __init__(self, config: SupervisorConfig, now: float) -> None:
        self.config = config
        self.state = initial_state(now)

    def update(self, inputs: SupervisorInputs, now: float) -> Decision:
        """Run one period and keep its state; returns the :class:`Decision`."""
        decision = step(inputs, self.state, self.config, now)
        self.state = decision.state
        return decision


__all__ = ["SupervisorState", "Event", "Decision", "initial_state", "motion_mode", "step", "Supervisor"]

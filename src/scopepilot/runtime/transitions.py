"""The supervisor's transition table: one row per transition, in order of precedence.

The table is data: :func:`scopepilot.runtime.supervisor.step` evaluates these rows and
nothing else, and docs/runtime.md prints :func:`markdown_table` of them (a test keeps the
two equal), so the documented machine is the machine that runs.

Each period the first row whose source state is the current one and whose condition
holds fires; at most one fires per period. The order encodes the precedence: faults
first, then what removes motion (reset to DISABLED, stop, take-over, lapsed enable, a
long loss), then what only pauses tracking (hold, jog, a lost input), then what adds
motion (tips found, enable). Rows that remove motion go straight to their state from
every state they apply to, so stopping never waits for a second period.

Regenerate the docs' tables with
``python -c "from scopepilot.runtime.transitions import *; print(markdown_table()); print(markdown_modes())"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from scopepilot.runtime.states import MODE_OF_STATE, Cause, State
from scopepilot.runtime.supervisor_config import SupervisorConfig
from scopepilot.runtime.supervisor_inputs import SupervisorInputs

Guard = Callable[[SupervisorInputs, SupervisorConfig, bool], bool]
"""``guard(inputs, config, tracking_armed) → fires``."""

COMMANDING = (State.ENABLED, State.TRACKING, State.HOLDING)
"""The states in which the loop sends motion (mode hold, track or jog)."""
NOT_FAULT = (State.DISABLED, *COMMANDING, State.MANUAL)


@dataclass(frozen=True)
class Transition:
    """One row of the table.

    Parameters
    ----------
    sources : tuple of State
        The states it leaves from.
    target : State
        The state it enters (the same state for a row that only arms or disarms tracking).
    cause : Cause
        Logged with the event.
    when : str
        The condition, as the docs print it.
    guard : Guard
        The condition, as the code evaluates it.
    arms : bool or None
        What it sets ``tracking_armed`` to (``None``: unchanged). Armed, ENABLED starts
        tracking on its own once tips are seen; the flag only matters in ENABLED, so every
        row that enters ENABLED sets it.
    """

    sources: tuple[State, ...]
    target: State
    cause: Cause
    when: str
    guard: Guard
    arms: bool | None = None


# ------------------------------------------------------------------ conditions
# Written as "not (age <= limit)" so that a NaN age counts as stale or lost, never as fresh.
def frame_stale(i: SupervisorInputs, c: SupervisorConfig) -> bool:
    """The newest frame is older than ``stale_frame_s``."""
    return not i.frame_age_s <= c.stale_frame_s


def tips_lost(i: SupervisorInputs, c: SupervisorConfig) -> bool:
    """No tips for ``lost_tips_hold_s`` or longer."""
    return not i.tips_age_s < c.lost_tips_hold_s


def lost_long(i: SupervisorInputs, c: SupervisorConfig) -> bool:
    """The loss (the older of frame and tips) has lasted ``lost_tips_disable_s`` or longer."""
    return not (i.frame_age_s < c.lost_tips_disable_s and i.tips_age_s < c.lost_tips_disable_s)


def perception_ok(i: SupervisorInputs, c: SupervisorConfig) -> bool:
    """A fresh frame, tips seen recently, no perception error: tracking has its input."""
    return not (frame_stale(i, c) or tips_lost(i, c) or i.perception_error)


def _fault_rows() -> list[Transition]:
    b = "backend."
    return [
        Transition(NOT_FAULT, State.FAULT, Cause.EMERGENCY_STOP, f"`{b}emergency_stop`",
                   lambda i, c, a: i.backend.emergency_stop),
        Transition(NOT_FAULT, State.FAULT, Cause.PROTECTIVE_STOP, f"`{b}protective_stop`",
                   lambda i, c, a: i.backend.protective_stop),
        Transition(NOT_FAULT, State.FAULT, Cause.CONNECTION_LOST, f"not `{b}connected`",
                   lambda i, c, a: not i.backend.connected),
        Transition(NOT_FAULT, State.FAULT, Cause.BACKEND_ERROR, f"`{b}error` (the backend raised)",
                   lambda i, c, a: i.backend.error),
        Transition(NOT_FAULT, State.FAULT, Cause.WATCHDOG_MISSED, "`watchdog_missed`",
                   lambda i, c, a: i.watchdog_missed),
        Transition(NOT_FAULT, State.FAULT, Cause.RCM_ALARM, "`rcm_alarm`",
                   lambda i, c, a: i.rcm_alarm),
        # a stopped program only matters while we command; it blocks enabling otherwise
        Transition(COMMANDING, State.FAULT, Cause.PROGRAM_STOPPED, f"not `{b}program_running`",
                   lambda i, c, a: not i.backend.program_running),
    ]


_FAULT_ROWS = tuple(_fault_rows())
_LATCHING_FAULTS = tuple(row for row in _FAULT_ROWS if State.DISABLED in row.sources)


def fault_active(i: SupervisorInputs) -> bool:
    """Any fault condition that latches FAULT from every state (e-stop … RCM alarm)."""
    return any(row.guard(i, None, False) for row in _LATCHING_FAULTS)


def wants_tracking(i: SupervisorInputs) -> bool:
    """An enable request with no hold or jog beside it: conflicting commands never add autonomy."""
    return i.commands.enable and not i.commands.hold and i.commands.jog is None


def _operator_rows() -> list[Transition]:
    return [
        Transition((State.FAULT,), State.DISABLED, Cause.RESET,
                   "`commands.reset` and no fault condition above holds any more",
                   lambda i, c, a: i.commands.reset and not fault_active(i)),
        Transition((*COMMANDING, State.MANUAL), State.DISABLED, Cause.STOP, "`commands.stop`",
                   lambda i, c, a: i.commands.stop),
        Transition((State.DISABLED, *COMMANDING), State.MANUAL, Cause.TAKE_OVER, "`commands.take_over`",
                   lambda i, c, a: i.commands.take_over),
        Transition((State.MANUAL,), State.ENABLED, Cause.HAND_BACK,
                   "`commands.hand_back` and `enabled` and `backend.program_running`",
                   lambda i, c, a: i.commands.hand_back and i.enabled and i.backend.program_running, arms=False),
        Transition((State.MANUAL,), State.DISABLED, Cause.HAND_BACK,
                   "`commands.hand_back`, but not enabled or the program is not running",
                   lambda i, c, a: i.commands.hand_back),
    ]


def _loss_and_pause_rows() -> list[Transition]:
    return [
        Transition(COMMANDING, State.DISABLED, Cause.ENABLE_LAPSED, "not `enabled` (a required source lapsed)",
                   lambda i, c, a: not i.enabled),
        Transition((State.TRACKING, State.HOLDING), State.DISABLED, Cause.LOST_LONG,
                   "`max(frame_age_s, tips_age_s) ≥ lost_tips_disable_s`",
                   lambda i, c, a: lost_long(i, c)),
        Transition((State.TRACKING, State.HOLDING), State.ENABLED, Cause.HOLD, "`commands.hold`",
                   lambda i, c, a: i.commands.hold, arms=False),
        Transition((State.TRACKING, State.HOLDING), State.ENABLED, Cause.JOG, "`commands.jog` is set",
                   lambda i, c, a: i.commands.jog is not None, arms=False),
        Transition((State.ENABLED,), State.ENABLED, Cause.HOLD, "`commands.hold` while tracking is armed",
                   lambda i, c, a: i.commands.hold and a, arms=False),
        Transition((State.ENABLED,), State.ENABLED, Cause.JOG, "`commands.jog` is set while tracking is armed",
                   lambda i, c, a: i.commands.jog is not None and a, arms=False),
        Transition((State.TRACKING,), State.HOLDING, Cause.STALE_FRAME, "`frame_age_s > stale_frame_s`",
                   lambda i, c, a: frame_stale(i, c)),
        Transition((State.TRACKING,), State.HOLDING, Cause.PERCEPTION_ERROR, "`perception_error`",
                   lambda i, c, a: i.perception_error),
        Transition((State.TRACKING,), State.HOLDING, Cause.TIPS_LOST, "`tips_age_s ≥ lost_tips_hold_s`",
                   lambda i, c, a: tips_lost(i, c)),
    ]


_PERCEPTION_OK = "perception ok (fresh frame, tips seen, no error)"
_WANTS = "`commands.enable` (with no hold or jog)"


def _motion_rows() -> list[Transition]:
    return [
        Transition((State.HOLDING,), State.TRACKING, Cause.TIPS_FOUND, _PERCEPTION_OK,
                   lambda i, c, a: perception_ok(i, c)),
        Transition((State.ENABLED,), State.TRACKING, Cause.ENABLE, f"{_WANTS} and {_PERCEPTION_OK}",
                   lambda i, c, a: wants_tracking(i) and perception_ok(i, c), arms=True),
        Transition((State.ENABLED,), State.TRACKING, Cause.TIPS_FOUND, f"tracking armed and {_PERCEPTION_OK}",
                   lambda i, c, a: a and perception_ok(i, c)),
        Transition((State.ENABLED,), State.ENABLED, Cause.ENABLE, f"{_WANTS} while tracking is not armed",
                   lambda i, c, a: wants_tracking(i) and not a, arms=True),
        Transition((State.DISABLED,), State.ENABLED, Cause.ENABLE,
                   "`commands.enable` and `enabled` and `backend.program_running`",
                   lambda i, c, a: i.commands.enable and i.enabled and i.backend.program_running, arms=True),
    ]


TRANSITIONS: tuple[Transition, ...] = (*_FAULT_ROWS, *_operator_rows(), *_loss_and_pause_rows(),
                                       *_motion_rows())
"""Every transition, in order of precedence (the first that holds fires)."""


def _states(states: tuple[State, ...]) -> str:
    return "any but FAULT" if set(states) == set(NOT_FAULT) else ", ".join(s.value for s in states)


def _arms(row: Transition) -> str:
    return {None: "", True: "arm", False: "disarm"}[row.arms]


def markdown_table() -> str:
    """The transition table as docs/runtime.md prints it (rows in order of precedence)."""
    lines = ["| # | from | to | cause | when | tracking |", "|---|---|---|---|---|---|"]
    for n, row in enumerate(TRANSITIONS, start=1):
        lines.append(f"| {n} | {_states(row.sources)} | {row.target.value} | `{row.cause.value}` | {row.when} "
                     f"| {_arms(row)} |")
    return "\n".join(lines)


def markdown_modes() -> str:
    """The motion mode of each state as docs/runtime.md prints it."""
    lines = ["| state | motion mode |", "|---|---|"]
    for state, mode in MODE_OF_STATE.items():
        extra = " (`jog` while `commands.jog` is set)" if state is State.ENABLED else ""
        lines.append(f"| {state.value} | `{mode.value}`{extra} |")
    return "\n".join(lines)


__all__ = ["Transition", "TRANSITIONS", "COMMANDING", "NOT_FAULT", "frame_stale", "tips_lost", "lost_long",
           "perception_ok", "fault_active", "wants_tracking", "markdown_table", "markdown_modes"]

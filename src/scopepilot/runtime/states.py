"""The supervisor's states, the motion modes it hands the control loop, and the causes of its transitions.

Three small enumerations shared by the supervisor, its transition table and its log.
Their values are the words the log and the docs print, so they are part of the file
format: rename a member, never its value.
"""

from __future__ import annotations

from enum import Enum


class State(str, Enum):
    """A state of the safety supervisor (docs/runtime.md, "States")."""

    DISABLED = "DISABLED"
    """No enable, or not yet asked for: nothing is commanded."""
    ENABLED = "ENABLED"
    """Enabled but not tracking: the safety layer's hold corrections act, jog moves the lens."""
    TRACKING = "TRACKING"
    """The controller follows the instruments."""
    HOLDING = "HOLDING"
    """Tracking has lost its input (stale frame, no tips, perception error); holding corrections act."""
    MANUAL = "MANUAL"
    """The operator has taken over (freedrive): the arm is not commanded at all."""
    FAULT = "FAULT"
    """Latched by a backend, watchdog or RCM fault until the operator resets it."""


class MotionMode(str, Enum):
    """What the control loop may command in one period.

    Every mode other than ``NONE`` still goes through the safety layer
    (:class:`scopepilot.robot.safety.SafetyLayer`); the modes differ only in the lens
    motion the loop *asks* for.
    """

    NONE = "none"
    """Zero joint velocity; nothing else is sent."""
    HOLD = "hold"
    """No tracking motion, but the depth band, the insertion and tissue limits and the RCM
    correction still act: a lens that left the cavity is brought back."""
    TRACK = "track"
    """The controller's command (tracking + depth + roll)."""
    JOG = "jog"
    """The operator's manual move (zoom, pan) instead of tracking, with the hold corrections."""


MODE_OF_STATE: dict[State, MotionMode] = {
    State.DISABLED: MotionMode.NONE,
    State.ENABLED: MotionMode.HOLD,      # JOG while a jog command is held (supervisor.motion_mode)
    State.TRACKING: MotionMode.TRACK,
    State.HOLDING: MotionMode.HOLD,
    State.MANUAL: MotionMode.NONE,
    State.FAULT: MotionMode.NONE,
}
"""The motion mode each state produces when no jog command is held."""


class Cause(str, Enum):
    """Why a transition happened (the ``cause`` of every :class:`~scopepilot.runtime.supervisor.Event`)."""

    STARTUP = "startup"
    # faults (latched)
    EMERGENCY_STOP = "emergency_stop"
    PROTECTIVE_STOP = "protective_stop"
    CONNECTION_LOST = "connection_lost"
    BACKEND_ERROR = "backend_error"
    PROGRAM_STOPPED = "program_stopped"
    WATCHDOG_MISSED = "watchdog_missed"
    RCM_ALARM = "rcm_alarm"
    # operator commands
    RESET = "reset"
    STOP = "stop"
    TAKE_OVER = "take_over"
    HAND_BACK = "hand_back"
    HOLD = "hold"
    JOG = "jog"
    ENABLE = "enable"
    # enable sources and perception
    ENABLE_LAPSED = "enable_lapsed"
    LOST_LONG = "lost_long"
    STALE_FRAME = "stale_frame"
    PERCEPTION_ERROR = "perception_error"
    TIPS_LOST = "tips_lost"
    TIPS_FOUND = "tips_found"


__all__ = ["State", "MotionMode", "MODE_OF_STATE", "Cause"]

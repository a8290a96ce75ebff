"""The live runtime's pure building blocks, called once per control period by the single control loop.

- :mod:`~scopepilot.runtime.supervisor`: the safety supervisor, a pure state machine
  (DISABLED → ENABLED → TRACKING / HOLDING → FAULT, and MANUAL for a take-over) whose
  table is :mod:`~scopepilot.runtime.transitions`; its inputs and thresholds are in
  :mod:`~scopepilot.runtime.supervisor_inputs` and :mod:`~scopepilot.runtime.supervisor_config`,
  its states, motion modes and causes in :mod:`~scopepilot.runtime.states`;
- :mod:`~scopepilot.runtime.operator_input`: enable sources (hold-to-enable pedal or key,
  the console's heartbeat) and the set of required ones;
- :mod:`~scopepilot.runtime.keys` (held keys from key events),
  :mod:`~scopepilot.runtime.evdev_keys` (those events from a Linux input device) and
  :mod:`~scopepilot.runtime.jog` (the manual moves and their keys).

See docs/runtime.md.
"""

from scopepilot.runtime.jog import DEFAULT_JOG_KEYS, JogCommand, agreed_jog, jog_command
from scopepilot.runtime.keys import HeldKeys, KeyAction, KeyEvent
from scopepilot.runtime.operator_input import (EnableSet, EnableSource, HeartbeatEnable, HoldToEnable, OperatorInput,
                                               OperatorInputConfig)
from scopepilot.runtime.states import Cause, MotionMode, State
from scopepilot.runtime.supervisor import Decision, Event, Supervisor, SupervisorState, initial_state, step
from scopepilot.runtime.supervisor_config import SupervisorConfig
from scopepilot.runtime.supervisor_inputs import BackendStatus, OperatorCommands, SupervisorInputs
from scopepilot.runtime.transitions import TRANSITIONS

__all__ = ["DEFAULT_JOG_KEYS", "JogCommand", "agreed_jog", "jog_command", "HeldKeys", "KeyAction", "KeyEvent",
           "EnableSet", "EnableSource", "HeartbeatEnable", "HoldToEnable", "OperatorInput", "OperatorInputConfig",
           "Cause", "MotionMode", "State", "Decision", "Event", "Supervisor", "SupervisorState", "initial_state",
           "step", "SupervisorConfig", "BackendStatus", "OperatorCommands", "SupervisorInputs", "TRANSITIONS"]

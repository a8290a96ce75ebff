"""Inputs and states for the supervisor tests: a healthy period, changed only where a test says."""

from __future__ import annotations

import math
from dataclasses import replace

from scopepilot.runtime import (BackendStatus, Cause, OperatorCommands, State, SupervisorConfig, SupervisorInputs,
                                SupervisorState)

CONFIG = SupervisorConfig(stale_frame_s=0.2, lost_tips_hold_s=0.5, lost_tips_disable_s=5.0)
DT = 0.002  # s, 500 Hz: a UR e-Series control period


def inputs(backend: dict | None = None, commands: dict | None = None, **fields) -> SupervisorInputs:
    """A healthy period (enabled, fresh frame with tips, arm fine, no command), with the given changes."""
    base = dict(enabled=True, frame_age_s=0.01, tips_age_s=0.01, perception_error=False,
                backend=replace(BackendStatus.healthy(), **(backend or {})), watchdog_missed=False,
                rcm_alarm=False, commands=OperatorCommands(**(commands or {})))
    base.update(fields)
    return SupervisorInputs(**base)


def at(state: State, armed: bool = True, since: float = 0.0) -> SupervisorState:
    """The supervisor in ``state`` since ``since`` (s), tracking armed or not."""
    return SupervisorState(state, since=since, cause=Cause.STARTUP, tracking_armed=armed)


NO_TIPS = dict(tips_age_s=math.inf)

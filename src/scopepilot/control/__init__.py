"""Controllers: pure functions of (observation, scope state, memory, camera, parameters) → lens command.

- :func:`space_vector_control` — seed 001: the space-vector law and the Theorem 2 depth band
- :func:`aehr_control` — seed 000: decoupled tracking, definition, safety and hand-eye roll
- :func:`ibvs_control` — the classic image-based visual servo under the RCM (baseline)

:func:`control_law` returns one of them by name (``space-vector``, ``aehr``, ``ibvs``).
"""

from scopepilot.control.aehr import AehrParams, aehr_control
from scopepilot.control.ibvs import IbvsParams, ibvs_control
from scopepilot.control.registry import CONTROLLERS, ControllerParams, control_law
from scopepilot.control.space_vector import (
    SpaceVectorParams,
    direction,
    directions,
    image_tracking_velocity,
    tracking_velocity,
    tracking_weights,
)
from scopepilot.control.space_vector_controller import SpaceVectorControllerParams, space_vector_control
from scopepilot.control.speed_profile import SpeedProfile
from scopepilot.control.state import ControllerMemory, LensCommand, ScopeState, TipObservation

__all__ = [
    "AehrParams", "CONTROLLERS", "ControllerMemory", "ControllerParams", "IbvsParams", "LensCommand",
    "ScopeState", "SpaceVectorControllerParams", "SpaceVectorParams", "SpeedProfile", "TipObservation",
    "aehr_control", "control_law", "direction", "directions", "ibvs_control", "image_tracking_velocity",
    "space_vector_control", "tracking_velocity", "tracking_weights",
]

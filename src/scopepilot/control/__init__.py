"""Controllers: pure functions of (state, parameters) → lens command."""

from scopepilot.control.space_vector import (
    SpaceVectorParams,
    direction,
    directions,
    image_tracking_velocity,
    tracking_velocity,
    tracking_weights,
)
from scopepilot.control.speed_profile import SpeedProfile

__all__ = [
    "SpaceVectorParams",
    "SpeedProfile",
    "direction",
    "directions",
    "image_tracking_velocity",
    "tracking_velocity",
    "tracking_weights",
]

"""Image definition (focus) by the insertion depth (DESIGN.md §6; seed 000 C3).

**[R]** A fixed-focus scope is sharpest at the focus distance ``d_foc``. With the object
distance ``d_obj`` (depth of the tracking point along the optical axis), the normalised
defocus is ``η_q = (d_obj − d_foc)/d_foc`` and, outside a dead band ``η_0``::

    λ_def = +v_max   if η_q ≤ −η_0   (too close)
            −v_max   if η_q ≥ +η_0   (too far)
             0       otherwise

``λ_def`` is a rate of ``d_obj``. For a static target, ``d_obj`` changes by *minus* the
lens velocity along ``+z_EEF``, so λ_def enters the axial velocity with a minus sign
(:mod:`scopepilot.control.aehr`).

When depth is unknown (vision only), :func:`sharpness_step` climbs an image sharpness
measure instead (extremum seeking): keep moving while the image gets sharper, reverse and
slow down when it gets blurrier, rest once the peak is bracketed, and search again when
the image blurs (the scene changed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydantic import Field

from scopepilot.config import ConfigModel, Meters, MetersPerSecond, Ratio


class DefinitionParams(ConfigModel):
    """Focus control parameters (SI units)."""


    enabled: bool = True
    mode: Literal["depth", "sharpness"] = "depth"
    d_foc: Meters = Field(0.08, gt=0.0, description="focus distance of the scope (m)")
    eta_0: Ratio = Field(0.15, gt=0.0, lt=1.0, description="dead band of the normalised defocus")
    v_max: MetersPerSecond | None = Field(None, gt=0.0, description="speed of λ_def (m/s); default the tracking V_max")
    sharpness_tolerance: Ratio = Field(0.2, gt=0.0, lt=1.0,
                                       description="sharpness mode: search again when the image is this much blurrier "
                                                   "than at the locked peak")
    edge_taper: Meters = Field(0.005, ge=0.0, description=(
        "the definition term's axial speed tapers to zero over this distance (m) before the safe band's edge; "
        "0 gives the seed's pure bang-bang, which chatters against λ_safe when d_foc lies beyond the band"))
    reversal_margin: Ratio = Field(0.01, ge=0.0, lt=1.0,
                                   description="sharpness mode: reverse only on a drop larger than this share (noise)")
    min_speed_share: Ratio = Field(0.05, gt=0.0, lt=1.0,
                                   description="sharpness mode: the search locks once its speed falls below this share")


def defocus(d_obj: float, d_foc: float) -> float:
    """Normalised defocus ``η_q = (d_obj − d_foc)/d_foc``."""
    return (d_obj - d_foc) / d_foc


def definition_rate(d_obj: float, params: DefinitionParams, v_max: float) -> float:
    """``λ_def`` (m/s, a rate of d_obj) from the object distance (m)."""
    if not params.enabled:
        return 0.0
    vm = params.v_max if params.v_max is not None else v_max
    eta_q = defocus(d_obj, params.d_foc)
    if eta_q <= -params.eta_0:
        return vm
    if eta_q >= params.eta_0:
        return -vm
    return 0.0


@dataclass(frozen=True)
class FocusSearch:
    """State of the sharpness search (extremum seeking), carried in the controller's memory."""

    last: float | None = None  # sharpness at the previous step
    locked_at: float = 0.0  # sharpness when the peak was found (0: searching)
    direction: int = 1  # +1 increases d_obj, −1 decreases it
    speed_share: float = 1.0  # fraction of v_max; halved at every reversal


def sharpness_step(sharpness: float, state: FocusSearch, params: DefinitionParams,
                   v_max: float) -> tuple[float, FocusSearch]:
    """One step of the sharpness search: returns ``(λ_def, next state)``.

    Move along ``direction``; when the image got blurrier than at the last step, reverse
    and halve the speed; once the speed is below ``min_speed_share``, the peak is locked
    and the scope rests, until the sharpness falls below ``(1 − sharpness_tolerance)`` of
    the locked value (the scene changed), which restarts the search at full speed.
    """
    vm = params.v_max if params.v_max is not None else v_max
    if state.locked_at > 0.0:
        if sharpness >= (1.0 - params.sharpness_tolerance) * state.locked_at:
            return 0.0, FocusSearch(last=sharpness, locked_at=state.locked_at, direction=state.direction,
                                    speed_share=state.speed_share)
        state = FocusSearch(last=None, direction=state.direction)  # the scene changed: search again
    direction, share = state.direction, state.speed_share
    if state.last is not None and sharpness < (1.0 - params.reversal_margin) * state.last:
        direction, share = -direction, 0.5 * share
    if share < params.min_speed_share:
        return 0.0, FocusSearch(last=sharpness, locked_at=sharpness, direction=direction, speed_share=share)
    return direction * share * vm, FocusSearch(last=sharpness, direction=direction, speed_share=share)

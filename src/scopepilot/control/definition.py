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
measure instead (extremum seeking): keep moving while the image gets sharper, reverse when
it gets blurrier, rest once it is within ``sharpness_tolerance`` of the best seen.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class DefinitionParams(BaseModel):
    """Focus control parameters (SI units)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = True
    mode: Literal["depth", "sharpness"] = "depth"
    d_foc: float = Field(0.08, gt=0.0, description="focus distance of the scope (m)")
    eta_0: float = Field(0.15, gt=0.0, lt=1.0, description="dead band of the normalised defocus")
    v_max: float | None = Field(None, gt=0.0, description="speed of λ_def (m/s); default the tracking V_max")
    sharpness_tolerance: float = Field(0.1, gt=0.0, lt=1.0,
                                       description="sharpness mode: rest within this fraction of the best seen")
    edge_taper: float = Field(0.005, ge=0.0, description=(
        "the definition term's axial speed tapers to zero over this distance (m) before the safe band's edge; "
        "0 gives the seed's pure bang-bang, which chatters against λ_safe when d_foc lies beyond the band"))
    best_decay: float = Field(0.995, gt=0.0, le=1.0,
                              description="sharpness mode: the best seen decays per step, so a changed scene is re-searched")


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


def sharpness_step(sharpness: float, last: float | None, best: float, direction: int,
                   params: DefinitionParams, v_max: float) -> tuple[float, int, float]:
    """One step of sharpness climbing: returns ``(λ_def, direction, best)``.

    ``direction`` is +1 (increase d_obj) or −1; it flips when the sharpness fell since the
    last step. Within ``sharpness_tolerance`` of the best sharpness seen, it rests.
    """
    vm = params.v_max if params.v_max is not None else v_max
    best = max(best * params.best_decay, sharpness)
    if sharpness >= (1.0 - params.sharpness_tolerance) * best:
        return 0.0, direction, best
    if last is not None and sharpness < last:
        direction = -direction
    return direction * vm, direction, best

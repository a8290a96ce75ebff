"""Hand-eye coordination: the camera roll about the shaft (DESIGN.md §7; seed 000 C2).

``β = ψ − ψ_ref`` (wrapped to (−π, π]) is the signed roll of the current image x-axis
from the reference (B.4's frame rolled by ``ψ_ref``), right-handed about ``+z_EEF``.
**[R]** The coordination law::

    ω_coor = sat(k_β·β, ±ω_max)   when |β| > β_0,   0 inside the dead band
    ψ̇      = −η_coor · ω_coor                                   (C.15–C.16)

so that ``β̇ = −η_coor·ω_coor`` drives β into the dead band and keeps it there
(Theorem C2). Commanding ``+ω_coor`` would be positive feedback. Seed 001 instead imposes
B.4 at every instant (``mode: b4``): the infinite-gain limit of the same idea.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from scopepilot.config import ConfigModel, Hertz, Radians, RadiansPerSecond, Ratio
from scopepilot.robot.rcm import wrap_angle


class HandEyeParams(ConfigModel):
    """Roll control. ``mode: b4`` imposes ψ = ψ_ref (seed 001); ``coordination`` is seed 000's law."""


    mode: Literal["coordination", "b4"] = "coordination"
    k_beta: Hertz = Field(2.0, gt=0.0, description="gain k_β (1/s)")
    omega_max: RadiansPerSecond = Field(0.5, gt=0.0, description="ω_max (rad/s)")
    beta_0: Radians = Field(0.02, ge=0.0, description="dead band β_0 (rad)")
    eta_coor: Ratio = Field(1.0, gt=0.0, description="η_coor")


def roll_error(psi: float, psi_ref: float) -> float:
    """``β = ψ − ψ_ref`` wrapped to (−π, π] (rad)."""
    return wrap_angle(psi - psi_ref)


def coordination_rate(beta: float, params: HandEyeParams) -> float:
    """``ω_coor`` (rad/s): saturated proportional outside the dead band, zero inside."""
    if abs(beta) <= params.beta_0:
        return 0.0
    return max(-params.omega_max, min(params.omega_max, params.k_beta * beta))


def roll_rate(psi: float, psi_ref: float, params: HandEyeParams) -> float:
    """Commanded roll rate ``ψ̇ = −η_coor·ω_coor(β)`` (rad/s)."""
    return -params.eta_coor * coordination_rate(roll_error(psi, psi_ref), params)


__all__ = ["HandEyeParams", "coordination_rate", "roll_error", "roll_rate"]

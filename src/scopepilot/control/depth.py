"""Axial (depth) control of the space-vector method: seed 001 Theorem 2 and the zoom term.

**[R]** The seed gives only ``F_1 ∈ (0, λ·r)`` and ``F_2 ∈ (L_1, r)`` (Appendix E).
scopepilot's law (DESIGN.md §6), for insertion depth ``l`` and the distance
``r(θ, φ)`` from the RCM to the tissue along the current shaft direction, with
``F_1 < l_lo ≤ l_hi < F_2 < r`` and defaults ``l_lo = L_1``, ``l_hi = λ·r``::

    V_c = +V_max                               l ≤ F_1
          +V_max·(l_lo − l)/(l_lo − F_1)       F_1 < l < l_lo
          zoom term                            l_lo ≤ l ≤ l_hi
          −V_max·(l − l_hi)/(F_2 − l_hi)       l_hi < l < F_2
          −V_max                               l ≥ F_2

If ``λ·r ≤ L_1`` there is no room and retracting wins (``V_c = −V_max``).

The zoom term is bounded by ``zoom.speed``: it retracts (zooms out) when the
instruments' spread around the tracking point leaves the R circle, and advances (zooms
in) when every tip sits well inside r and the nearest tip is farther than the minimum
clearance; both with hysteresis, whose mode is part of the controller's state. It tapers
to zero over ``zoom.taper`` at the band's ends, so that ``V_c`` is continuous in ``l``
and never chatters there.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from scopepilot.config import ConfigModel, Meters, MetersPerSecond, Ratio

ZoomMode = Literal["hold", "in", "out"]


class ZoomParams(ConfigModel):
    """Zoom term of the depth law (inside ``[l_lo, l_hi]``)."""


    enabled: bool = True
    speed: MetersPerSecond = Field(0.01, ge=0.0, description="largest zoom speed (m/s)")
    out_start: Ratio = Field(1.0, gt=0, description="retract when spread > out_start·R")
    out_stop: Ratio = Field(0.8, gt=0, description="stop retracting when spread < out_stop·R")
    in_start: Ratio = Field(0.5, gt=0, description="advance when every tip d < in_start·r")
    in_stop: Ratio = Field(1.0, gt=0, description="stop advancing when a tip d > in_stop·r")
    min_clearance: Meters = Field(0.03, ge=0.0, description="no advance when a tip is nearer the lens than this (m)")
    taper: Meters = Field(0.005, gt=0.0, description="zoom speed tapers to zero over this distance at the band ends (m)")

    @model_validator(mode="after")
    def _hysteresis(self) -> "ZoomParams":
        if not self.out_stop < self.out_start:
            raise ValueError("zoom.out_stop must be smaller than zoom.out_start (hysteresis)")
        if not self.in_start < self.in_stop:
            raise ValueError("zoom.in_start must be smaller than zoom.in_stop (hysteresis)")
        return self


class DepthParams(ConfigModel):
    """Theorem 2 band and zoom (SI units).

    Parameters
    ----------
    L1 : float
        ``L_1``: the smallest insertion that keeps the lens in the cavity (m); ``l_lo``.
    safety_ratio : float
        ``λ ∈ (0, 1)``: ``l_hi = λ·r(θ, φ)``.
    F1 : float, optional
        ``F_1`` (m); default ``L_1 / 2``. Must satisfy ``0 < F_1 < L_1``.
    F2_fraction : float
        ``F_2 = l_hi + F2_fraction·(r − l_hi)``, in (0, 1): F_2 follows the tissue.
    v_max : float, optional
        Speed of the band's ramps (m/s); default the tracking ``V_max``.
    """


    enabled: bool = True
    L1: Meters = Field(0.05, gt=0.0)
    safety_ratio: Ratio = Field(0.8, gt=0.0, lt=1.0)
    F1: Meters | None = Field(None, gt=0.0)
    F2_fraction: Ratio = Field(0.5, gt=0.0, lt=1.0)
    v_max: MetersPerSecond | None = Field(None, gt=0.0)
    zoom: ZoomParams = Field(default_factory=ZoomParams)

    @model_validator(mode="after")
    def _f1_below_l1(self) -> "DepthParams":
        if self.F1 is not None and not self.F1 < self.L1:
            raise ValueError(f"depth.F1 ({self.F1}) must be smaller than depth.L1 ({self.L1})")
        return self

    @property
    def f1(self) -> float:
        """``F_1`` (m), ``L_1 / 2`` unless given."""
        return self.F1 if self.F1 is not None else 0.5 * self.L1


def band_limits(r_tissue: float, params: DepthParams) -> tuple[float, float, float, float]:
    """``(F_1, l_lo, l_hi, F_2)`` (m) for tissue distance ``r_tissue`` (m)."""
    l_hi = params.safety_ratio * r_tissue
    f2 = l_hi + params.F2_fraction * (r_tissue - l_hi)
    return params.f1, params.L1, l_hi, f2


def next_zoom_mode(mode: ZoomMode, spread_px: float, max_d_px: float, nearest_depth_m: float,
                   r_px: float, R_px: float, zoom: ZoomParams) -> ZoomMode:
    """Hysteresis of the zoom term.

    Parameters
    ----------
    spread_px : float
        Largest pixel distance of a tip from the tracking point.
    max_d_px : float
        Largest pixel distance of a tip from the image centre.
    nearest_depth_m : float
        Depth of the nearest tip along the optical axis (m); ``inf`` when unknown.
    """
    if spread_px > zoom.out_start * R_px:
        return "out"
    if mode == "out":
        return "out" if spread_px > zoom.out_stop * R_px else "hold"
    clear = nearest_depth_m > zoom.min_clearance
    if mode == "in":
        return "in" if (max_d_px < zoom.in_stop * r_px and clear) else "hold"
    if max_d_px < zoom.in_start * r_px and clear:
        return "in"
    return "hold"


def axial_speed(l: float, r_tissue: float, mode: ZoomMode, params: DepthParams, v_max: float) -> float:
    """``V_c`` (m/s, positive advances along ``+z_EEF``) of the Theorem 2 band with zoom."""
    if not params.enabled:
        return 0.0
    vm = params.v_max if params.v_max is not None else v_max
    f1, l_lo, l_hi, f2 = band_limits(r_tissue, params)
    if l_hi <= l_lo:
        return -vm  # no room between the cavity wall and the tissue: retract
    if l <= f1:
        return vm
    if l < l_lo:
        return vm * (l_lo - l) / (l_lo - f1)
    if l >= f2:
        return -vm
    if l > l_hi:
        return -vm * (l - l_hi) / (f2 - l_hi)
    zoom = params.zoom
    if not zoom.enabled or mode == "hold":
        return 0.0
    # tapered at both ends of the band, so that V_c is continuous in l
    magnitude = zoom.speed * min(1.0, (l - l_lo) / zoom.taper, (l_hi - l) / zoom.taper)
    return magnitude if mode == "in" else -magnitude

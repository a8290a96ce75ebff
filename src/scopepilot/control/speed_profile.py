"""Speed profiles ``V_s(d)`` of the space-vector law (DESIGN.md §5, seed 001 Eqs. 8–9).

The seed does not print Eqs. 8–9. **[R]** scopepilot's reconstruction: no motion
while the tip sits inside the inner radius ``r``, full speed ``V_max`` beyond the
outer radius ``R``, and between them a continuous, strictly increasing ramp::

    exponential:  V_s(d) = V_max · (1 − exp(−K·t)) / (1 − exp(−K)),  t = (d − r)/(R − r)
    linear:       V_s(d) = V_max · t
    smoothstep:   V_s(d) = V_max · (3t² − 2t³)          (also C¹ at r and R)

``0 < K < 10`` shapes the exponential ramp (K → 0 is the linear one). The proof of
Theorem 1 uses only ``V_s(R) = V_max`` and monotonicity, so every profile here
keeps the theorem. (Appendix D prints "dV_s/dd < 0, so dC/dd > 0": both signs are
flipped in the seed; its conclusion needs V_s increasing.)
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from scopepilot.config import ConfigModel, MetersPerSecond, Pixels, Ratio

ProfileKind = Literal["exponential", "linear", "smoothstep"]


class SpeedProfile(ConfigModel):
    """Lens speed as a function of a tip's pixel distance ``d`` from the image centre.

    Parameters
    ----------
    kind : {"exponential", "linear", "smoothstep"}
        Shape of the ramp between ``r`` and ``R``.
    r_px : float
        Inner radius ``r`` (px): no motion while ``d ≤ r``.
    R_px : float
        Outer radius ``R`` (px): full speed for ``d ≥ R``.
    v_max : float
        ``V_max`` (m/s). Must exceed the fastest instrument (the seed bounds it by 0.3 m/s).
    K : float
        Shape of the exponential ramp, ``0 < K < 10`` (Appendix G).

    Examples
    --------
    >>> p = SpeedProfile(r_px=60, R_px=200, v_max=0.2, K=3)
    >>> p.speed(50.0), p.speed(200.0)
    (0.0, 0.2)
    """


    kind: ProfileKind = "exponential"
    r_px: Pixels = Field(60.0, gt=0, description="inner radius r (px): no motion inside")
    R_px: Pixels = Field(200.0, gt=0, description="outer radius R (px): full speed outside")
    v_max: MetersPerSecond = Field(0.2, gt=0, le=1.0, description="V_max (m/s)")
    K: Ratio = Field(3.0, gt=0, lt=10, description="shape of the exponential ramp, 0 < K < 10")

    @model_validator(mode="after")
    def _radii_ordered(self) -> "SpeedProfile":
        if not self.R_px > self.r_px:
            raise ValueError(
                f"R_px ({self.R_px}) must be larger than r_px ({self.r_px}): "
                "the outer radius R encloses the inner radius r"
            )
        return self

    def speed(self, d: float) -> float:
        """``V_s(d)`` (m/s) for one pixel distance ``d`` (px)."""
        r, R = self.r_px, self.R_px
        if d <= r:
            return 0.0
        if d >= R:
            return self.v_max
        t = (d - r) / (R - r)
        if self.kind == "exponential":
            return self.v_max * (1.0 - math.exp(-self.K * t)) / (1.0 - math.exp(-self.K))
        if self.kind == "linear":
            return self.v_max * t
        return self.v_max * t * t * (3.0 - 2.0 * t)

    def speeds(self, d: np.ndarray) -> np.ndarray:
        """Vectorised ``V_s`` over an array of distances (px)."""
        d = np.asarray(d, dtype=float)
        t = np.clip((d - self.r_px) / (self.R_px - self.r_px), 0.0, 1.0)
        if self.kind == "exponential":
            shape = (1.0 - np.exp(-self.K * t)) / (1.0 - math.exp(-self.K))
        elif self.kind == "linear":
            shape = t
        else:
            shape = t * t * (3.0 - 2.0 * t)
        return self.v_max * shape

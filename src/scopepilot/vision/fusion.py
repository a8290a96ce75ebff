"""The system tracking point: a weighted mean of tip barycenters (seed 000 Eq. 14).

Eq. 14 is not printed in the seed; DESIGN.md §4 fixes the reconstruction **[R]**:
``s_tips = Σ w_k s_k / Σ w_k`` with ``w_k = confidence_k × class_weight(class_k)``; tips
whose confidence is under a floor are dropped before the sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from pydantic import BaseModel, ConfigDict, Field, field_validator

from scopepilot.vision.algorithm_b import TipEstimate


class FusionConfig(BaseModel):
    """Weights of Eq. 14 [R].

    Attributes
    ----------
    class_weights : dict[str, float]
        Priority per class name (≥ 0); classes not listed get ``default_weight``.
    default_weight : float
        Weight of an unlisted class.
    confidence_floor : float
        Tips with confidence strictly below this are ignored.
    include_low_quality : bool
        Whether fallback tips (ROI centre, Algorithm B found nothing) take part.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf refused, naming the field

    class_weights: dict[str, float] = Field(default_factory=dict)
    default_weight: float = Field(1.0, ge=0.0)
    confidence_floor: float = Field(0.25, ge=0.0, le=1.0)
    include_low_quality: bool = True

    @field_validator("class_weights")
    @classmethod
    def _non_negative(cls, w: dict[str, float]) -> dict[str, float]:
        bad = {k: v for k, v in w.items() if not (math.isfinite(v) and v >= 0)}
        if bad:
            raise ValueError(f"class weights must be finite and >= 0, got {bad}")
        return w

    def weight(self, tip: TipEstimate) -> float:
        """``w_k`` of one tip: 0 when it is dropped."""
        det = tip.detection
        if det.confidence < self.confidence_floor or (tip.low_quality and not self.include_low_quality):
            return 0.0
        return det.confidence * self.class_weights.get(det.class_name, self.default_weight)


@dataclass(frozen=True)
class TrackingPoint:
    """The fused tracking point ``s_tips`` (pixels) and how it was formed."""

    u: float
    v: float
    weights: tuple[float, ...]  # w_k per input tip, in input order (0 = dropped)

    @property
    def n_used(self) -> int:
        return sum(w > 0 for w in self.weights)


def fuse(tips: Sequence[TipEstimate], cfg: FusionConfig | None = None) -> TrackingPoint | None:
    """Eq. 14 [R]: the weighted barycenter of the tips, or ``None`` when no tip has weight.

    Parameters
    ----------
    tips : sequence of TipEstimate
        Tip barycenters in pixels.
    cfg : FusionConfig, optional

    Returns
    -------
    TrackingPoint or None
        ``None`` means nothing to track (the caller commands ``v_track = 0``).
    """
    cfg = cfg or FusionConfig()
    weights = tuple(cfg.weight(t) for t in tips)
    total = sum(weights)
    if total <= 0.0:
        return None
    u = sum(w * t.u for w, t in zip(weights, tips)) / total
    v = sum(w * t.v for w, t in zip(weights, tips)) / total
    return TrackingPoint(u=u, v=v, weights=weights)

"""Tissue surfaces of a scenario: how far the tissue is along the shaft (DESIGN.md §6).

The seeds give no tissue model; each shipped scenario states one. Both kinds answer
``distance_along(origin, direction)``, the ``r(θ, φ)`` of Theorem 2 when the origin is
the RCM and the direction is the shaft axis.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator


class TissuePlane(BaseModel):
    """A flat tissue surface through ``point`` with ``normal`` pointing into the cavity (m)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["plane"] = "plane"
    point: tuple[float, float, float]
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)

    @field_validator("normal")
    @classmethod
    def _unit(cls, v):
        n = math.sqrt(sum(c * c for c in v))
        if n < 1e-12:
            raise ValueError("tissue.normal must be a non-zero vector")
        return tuple(c / n for c in v)

    def distance_along(self, origin: np.ndarray, direction: np.ndarray) -> float:
        nx, ny, nz = self.normal
        dx, dy, dz = (float(c) for c in direction)
        denom = dx * nx + dy * ny + dz * nz
        if denom >= -1e-12:
            return math.inf  # the ray runs parallel to or away from the surface
        px, py, pz = self.point
        ox, oy, oz = (float(c) for c in origin)
        t = ((px - ox) * nx + (py - oy) * ny + (pz - oz) * nz) / denom
        return t if t > 0 else math.inf


class TissueSphere(BaseModel):
    """A convex organ: the outside of a sphere of ``radius`` about ``centre`` (m)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["sphere"] = "sphere"
    centre: tuple[float, float, float]
    radius: float = Field(gt=0.0)

    def distance_along(self, origin: np.ndarray, direction: np.ndarray) -> float:
        o = np.asarray(origin, dtype=float) - np.asarray(self.centre)
        dvec = np.asarray(direction)
        b = float(o @ dvec)
        c = float(o @ o) - self.radius**2
        disc = b * b - c
        if disc < 0:
            return math.inf
        t = -b - math.sqrt(disc)
        return t if t > 0 else math.inf


Tissue = Annotated[Union[TissuePlane, TissueSphere], Field(discriminator="kind")]

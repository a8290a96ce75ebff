"""Tissue surfaces of a scenario: how far the tissue is along the shaft, and from the lens (DESIGN.md §6).

The seeds give no tissue model; each shipped scenario states one. Both kinds answer

- ``distance_along(origin, direction)``: the ``r(θ, φ)`` of Theorem 2 when the origin is
  the RCM and the direction is the shaft axis (what the depth band plans with);
- ``clearance(point)``: the *shortest* signed distance from a point to the surface,
  positive on the cavity side, negative inside the tissue. The safety layer keeps the
  lens at least ``safety.tissue_clearance`` away by this measure, for every motion: a
  sideways swing towards a tilted surface shortens it without changing the insertion,
  which a distance along the shaft alone would not see.

The trocar must lie in the cavity (positive clearance): a plane whose normal points out of
the cavity, or a sphere around the trocar, would make every ray miss the tissue and switch
its protection off; the scenario refuses them.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Field, field_validator

from scopepilot.config import ConfigModel, Meters, Point3, Ratio


class TissuePlane(ConfigModel):
    """A flat tissue surface through ``point`` (m) with ``normal`` pointing into the cavity, towards the trocar."""

    kind: Literal["plane"] = "plane"
    point: Point3
    normal: tuple[Ratio, Ratio, Ratio] = (0.0, 0.0, 1.0)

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

    def clearance(self, point: np.ndarray):
        """Signed shortest distance (m) from ``point`` (3,) or points (n, 3) to the plane, positive in the cavity."""
        d = (np.asarray(point, dtype=float) - np.asarray(self.point)) @ np.asarray(self.normal)
        return float(d) if np.ndim(d) == 0 else d

    def outward_normal(self, point: np.ndarray) -> np.ndarray:
        """Unit direction (3,) in which :meth:`clearance` grows fastest at ``point``."""
        return np.asarray(self.normal, dtype=float)


class TissueSphere(ConfigModel):
    """A convex organ: the outside of a sphere of ``radius`` about ``centre`` (m)."""

    kind: Literal["sphere"] = "sphere"
    centre: Point3
    radius: Meters = Field(gt=0.0)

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

    def clearance(self, point: np.ndarray):
        """Signed shortest distance (m) from ``point`` (3,) or points (n, 3) to the surface, positive outside."""
        d = np.linalg.norm(np.asarray(point, dtype=float) - np.asarray(self.centre), axis=-1) - self.radius
        return float(d) if np.ndim(d) == 0 else d

    def outward_normal(self, point: np.ndarray) -> np.ndarray:
        """Unit direction (3,) in which :meth:`clearance` grows fastest at ``point`` (radially outwards)."""
        v = np.asarray(point, dtype=float) - np.asarray(self.centre)
        n = float(np.linalg.norm(v))
        return v / n if n > 0 else np.array([0.0, 0.0, 1.0])


Tissue = Annotated[Union[TissuePlane, TissueSphere], Field(discriminator="kind")]

"""Instrument-tip trajectories of a scenario (DESIGN.md §10), in the robot base frame (m).

Two kinds:

- ``sinusoids``: per axis an offset plus a sum of sinusoids,
  ``x(t) = offset + Σ A·sin(ω·t + φ)`` (``cos`` terms are written as such), which
  expresses Appendix F's Eqs. F.2–F.8 exactly;
- ``waypoints``: sampled ``(t, x, y, z)`` interpolated in time (linear or cubic), for
  recorded motion; before the first and after the last sample the tip holds still.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Field, field_validator, model_validator

from scopepilot.config import ConfigModel, Meters, Radians, RadiansPerSecond, Seconds


class SinusoidTerm(ConfigModel):
    """``A·sin(ω t + φ)`` or ``A·cos(ω t + φ)``."""

    amplitude: Meters
    omega: RadiansPerSecond = Field(description="angular frequency (rad/s)")
    phase: Radians = 0.0
    function: Literal["sin", "cos"] = "sin"

    @model_validator(mode="before")
    @classmethod
    def _omega_in_pi(cls, data):
        # Appendix F writes frequencies as multiples of π; files may too (omega_pi: 0.5 → 0.5π rad/s).
        if isinstance(data, dict) and "omega_pi" in data:
            data = dict(data)
            if "omega" in data:
                raise ValueError("give either omega (rad/s) or omega_pi (multiples of π rad/s), not both")
            value = data.pop("omega_pi")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"omega_pi must be a finite number (multiples of π rad/s), got {value!r}")
            data["omega"] = math.pi * float(value)
        return data


class AxisMotion(ConfigModel):
    """One axis: offset plus sinusoid terms."""

    offset: Meters
    terms: list[SinusoidTerm] = Field(default_factory=list)


class SinusoidTrajectory(ConfigModel):
    """Offset + sum of sinusoids per axis."""

    kind: Literal["sinusoids"] = "sinusoids"
    x: AxisMotion
    y: AxisMotion
    z: AxisMotion

    def positions(self, t: np.ndarray) -> np.ndarray:
        """Positions (m) at times ``t`` (s), shape (len(t), 3)."""
        t = np.asarray(t, dtype=float)
        out = np.empty((len(t), 3))
        for k, axis in enumerate((self.x, self.y, self.z)):
            value = np.full(len(t), axis.offset)
            for term in axis.terms:
                f = np.sin if term.function == "sin" else np.cos
                value += term.amplitude * f(term.omega * t + term.phase)
            out[:, k] = value
        return out

    def max_speed(self) -> float:
        """Upper bound of the tip speed (m/s): Σ|A·ω| per axis, combined."""
        return math.sqrt(sum(sum(abs(tm.amplitude * tm.omega) for tm in a.terms) ** 2 for a in (self.x, self.y, self.z)))


class WaypointTrajectory(ConfigModel):
    """Sampled ``(t, x, y, z)`` rows, interpolated in time."""

    kind: Literal["waypoints"] = "waypoints"
    points: list[tuple[Seconds, Meters, Meters, Meters]]
    interpolation: Literal["linear", "cubic"] = "linear"

    @field_validator("points")
    @classmethod
    def _increasing(cls, pts):
        if len(pts) < 2:
            raise ValueError("a waypoint trajectory needs at least two (t, x, y, z) rows")
        ts = [p[0] for p in pts]
        if any(b <= a for a, b in zip(ts, ts[1:])):
            raise ValueError("waypoint times must be strictly increasing")
        if not all(math.isfinite(v) for p in pts for v in p):
            raise ValueError("waypoints contain NaN or infinite values")
        return pts

    def positions(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        pts = np.asarray(self.points, dtype=float)
        tc = np.clip(t, pts[0, 0], pts[-1, 0])
        if self.interpolation == "cubic" and len(pts) >= 3:
            from scipy.interpolate import CubicSpline

            spline = CubicSpline(pts[:, 0], pts[:, 1:], axis=0, bc_type="natural")
            return spline(tc)
        return np.stack([np.interp(tc, pts[:, 0], pts[:, k]) for k in (1, 2, 3)], axis=1)

    def max_speed(self) -> float:
        pts = np.asarray(self.points, dtype=float)
        v = np.diff(pts[:, 1:], axis=0) / np.diff(pts[:, 0])[:, None]
        return float(np.max(np.linalg.norm(v, axis=1)))


Trajectory = Annotated[Union[SinusoidTrajectory, WaypointTrajectory], Field(discriminator="kind")]

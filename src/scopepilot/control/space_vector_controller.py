"""Seed 001's controller: space-vector tracking + Theorem 2 depth band, B.4 roll.

``ṗ_cam = R_cam⁰·v_track + V_c·z_EEF`` (DESIGN.md §5, E.1): the lateral tracking
velocity of :mod:`scopepilot.control.space_vector` in the camera frame, plus the axial
speed of :mod:`scopepilot.control.depth`. The roll is B.4's frame rolled by ``ψ_ref``,
imposed at every instant (seed 001), i.e. the roll target is ``ψ_ref``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from scopepilot.config import ConfigModel
from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.control.depth import DepthParams, axial_speed, next_zoom_mode
from scopepilot.control.space_vector import SpaceVectorParams, tracking_velocity, tracking_weights
from scopepilot.control.state import ControllerMemory, LensCommand, ScopeState, TipObservation


class SpaceVectorControllerParams(ConfigModel):
    """Parameters of seed 001's controller (SI units)."""


    kind: Literal["space-vector"] = "space-vector"
    tracking: SpaceVectorParams = Field(default_factory=SpaceVectorParams)
    depth: DepthParams = Field(default_factory=DepthParams)


def tracking_point(uv: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Fused tracking point ``Σ γ_k s_k`` (px; γ sums to one), NaN when there is no tip."""
    if len(uv) == 0:
        return np.full(2, np.nan)
    return gamma @ uv


def space_vector_control(obs: TipObservation, scope: ScopeState, memory: ControllerMemory,
                         camera: PinholeCamera, params: SpaceVectorControllerParams) -> LensCommand:
    """One step of seed 001's controller: a pure function of (observation, state, memory, parameters)."""
    tracking = params.tracking
    profile = tracking.profile
    n = obs.count
    gamma = tracking_weights(obs.priority, obs.confidence, n, tracking.weighting)
    if n:
        u0, v0 = camera.u0, camera.v0
        uv = obs.uv.tolist()
        d = [math.hypot(u - u0, v - v0) for u, v in uv]
        if obs.cam_p is not None:
            rays = obs.cam_p
            nearest = float(obs.cam_p[:, 2].min())
        else:
            rays = [((u - u0) / camera.fu, (v - v0) / camera.fv, 1.0) for u, v in uv]
            nearest = math.inf
        v_track = tracking_velocity(rays, d, gamma, profile)
        s = gamma @ obs.uv
        su, sv = float(s[0]), float(s[1])
        spread = max(math.hypot(u - su, v - sv) for u, v in uv)
        zoom = next_zoom_mode(memory.zoom, spread, max(d), nearest, profile.r_px, profile.R_px,
                              params.depth.zoom)
    else:
        v_track = np.zeros(3)
        s = np.full(2, np.nan)
        zoom = "hold"  # nothing seen: only the safety band may move the scope
    v_c = axial_speed(scope.insertion, scope.tissue_distance, zoom, params.depth, profile.v_max)
    p_cam_dot = scope.base_R_cam @ v_track + v_c * scope.z_eef
    next_memory = memory if zoom == memory.zoom else ControllerMemory(zoom=zoom)
    return LensCommand(p_cam_dot=p_cam_dot, psi_target=scope.psi_ref, psi_rate=None, v_track_cam=v_track,
                       axial_speed=v_c, tracking_point_uv=s, memory=next_memory)

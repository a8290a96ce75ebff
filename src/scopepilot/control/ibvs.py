"""The classic image-based visual servo, under the RCM: the baseline to beat.

As ViSP's ``vpServo`` and SurRoL's camera-tracking oracle do it: a point feature
``s = (x, y)`` in normalised image coordinates, the desired ``s* = (0, 0)`` (image centre),
``e = s − s*`` and ``v = −λ·L⁺·e`` with the point's interaction matrix::

    L = [[−1/Z,    0,  x/Z,   x·y,  −(1 + x²),   y],
         [   0, −1/Z,  y/Z, 1 + y²,     −x·y,   −x]]

A camera under the RCM cannot take an arbitrary twist: its lens velocity
``u = (v_x, v_y, v_z)`` (camera frame) turns the shaft, so ``ω_x = −v_y/l``,
``ω_y = v_x/l`` (seed 000 C.4), and the roll is held at ψ_ref. scopepilot therefore solves
``u = −λ·(L·J_rcm)⁺·e`` with ``J_rcm`` the 6×3 map from ``u`` to the camera twist. The
feature is the fused tracking point (Eq. 14 weights); ``Z`` is the true depth when known
or a user-set estimate. There is no dead zone: IBVS centres continuously.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from scopepilot.config import ConfigModel, Hertz, Meters, MetersPerSecond
from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.control.space_vector import SpaceVectorParams, tracking_weights
from scopepilot.control.state import ControllerMemory, LensCommand, ScopeState, TipObservation


class IbvsParams(ConfigModel):
    """IBVS parameters: gain, depth estimate and a speed cap."""


    kind: Literal["ibvs"] = "ibvs"
    gain: Hertz = Field(2.0, gt=0.0, description="λ (1/s)")
    depth: Literal["true", "estimate"] = Field("true", description="Z from the scene when known, or the estimate")
    depth_estimate: Meters = Field(0.08, gt=0.0, description="Z used when depth is 'estimate' or unknown (m)")
    v_max: MetersPerSecond = Field(0.2, gt=0.0, description="cap on the lens speed (m/s)")
    tracking: SpaceVectorParams = Field(default_factory=SpaceVectorParams,
                                        description="only its weighting and r/R (for metrics) are used")


def interaction_matrix(x: float, y: float, Z: float) -> np.ndarray:
    """2×6 interaction matrix of a normalised image point at depth Z (m)."""
    return np.array([[-1.0 / Z, 0.0, x / Z, x * y, -(1.0 + x * x), y],
                     [0.0, -1.0 / Z, y / Z, 1.0 + y * y, -x * y, -x]])


def rcm_twist_map(l: float) -> np.ndarray:
    """6×3 map from the lens velocity (camera frame) to the camera twist under the RCM (0° scope)."""
    J = np.zeros((6, 3))
    J[:3, :3] = np.eye(3)
    J[3, 1] = -1.0 / l
    J[4, 0] = 1.0 / l
    return J


def ibvs_control(obs: TipObservation, scope: ScopeState, memory: ControllerMemory, camera: PinholeCamera,
                 params: IbvsParams) -> LensCommand:
    """One IBVS step: a pure function of (observation, state, memory, parameters)."""
    n = obs.count
    if n == 0:
        return LensCommand(p_cam_dot=np.zeros(3), psi_target=scope.psi_ref, psi_rate=None, v_track_cam=np.zeros(3),
                           axial_speed=0.0, tracking_point_uv=np.full(2, np.nan), memory=memory)
    w = tracking_weights(obs.priority, obs.confidence, n, params.tracking.weighting)
    s_uv = w @ obs.uv
    x = (float(s_uv[0]) - camera.u0) / camera.fu
    y = (float(s_uv[1]) - camera.v0) / camera.fv
    Z = float(w @ obs.cam_p[:, 2]) if (params.depth == "true" and obs.cam_p is not None) else params.depth_estimate
    A = interaction_matrix(x, y, Z) @ rcm_twist_map(scope.insertion)
    u = -params.gain * (np.linalg.pinv(A) @ np.array([x, y]))
    speed = math.sqrt(float(u @ u))
    if speed > params.v_max:
        u *= params.v_max / speed
    p_cam_dot = scope.base_R_cam @ u
    return LensCommand(p_cam_dot=p_cam_dot, psi_target=scope.psi_ref, psi_rate=None, v_track_cam=u,
                       axial_speed=float(p_cam_dot @ scope.z_eef), tracking_point_uv=s_uv, memory=memory)

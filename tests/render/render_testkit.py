"""Helpers shared by the rendering tests (a uniquely named module, imported directly)."""

from __future__ import annotations

import math

import numpy as np

from scopepilot.sim.scenario import Scenario, builtin_scenario


def ivd() -> Scenario:
    return builtin_scenario("IV-D")


def initial_base_T_cam(scenario: Scenario, tilt_deg: float = 0.0, psi: float | None = None) -> np.ndarray:
    """The lens pose of the scenario's printed initial flange pose, optionally tilted about the RCM."""
    geo = scenario.geometry()
    state = geo.lens_state(scenario.initial_flange_pose.matrix())
    if tilt_deg == 0.0 and psi is None:
        return state.base_T_cam
    rcm = np.asarray(scenario.rcm)
    a = math.radians(tilt_deg)
    Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    p_cam = rcm + Rx @ (state.p_cam - rcm)
    return geo.lens_state(geo.flange_pose(p_cam, state.psi if psi is None else psi)).base_T_cam


def tips_at(scenario: Scenario, t: float) -> np.ndarray:
    return np.stack([inst.trajectory.positions(np.array([t]))[0] for inst in scenario.instruments])


def far_tips(scenario: Scenario) -> np.ndarray:
    """Tips moved 0.3 m sideways: out of the picture, for tests that need an empty view."""
    return tips_at(scenario, 0.0) + np.array([0.3, 0.3, 0.0])

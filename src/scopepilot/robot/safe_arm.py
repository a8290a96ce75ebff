"""The only path from a controller to a robot backend: measure, plan safely, execute."""

from __future__ import annotations

import numpy as np

from scopepilot.robot.backend import RobotBackend
from scopepilot.robot.rcm import LensState, RcmGeometry
from scopepilot.robot.safety import MotionPlan, SafetyLayer, SafetyLimits, TissueSurface


class RcmViolation(RuntimeError):
    """The measured shaft has left the trocar point by more than the alarm distance."""


class SafeArm:
    """A robot backend wrapped by the safety layer.

    Each :meth:`step` reads the joints, derives the lens state from them (so a real
    robot's tracking error and RCM error are fed back), asks the safety layer for a safe
    joint target and sends the matching joint velocity to the backend.

    Parameters
    ----------
    backend : RobotBackend
        Simulated or real arm.
    geometry : RcmGeometry
        Trocar and scope.
    limits : SafetyLimits
        Hard limits.
    tissue : TissueSurface, optional
        Tissue model for the lens clearance.
    """

    def __init__(self, backend: RobotBackend, geometry: RcmGeometry, limits: SafetyLimits,
                 tissue: TissueSurface | None = None) -> None:
        self.backend = backend
        self.geometry = geometry
        self.safety = SafetyLayer(backend.model, geometry, limits, tissue)

    def measure(self) -> tuple[np.ndarray, LensState]:
        """Measured joints and the lens state derived from them.

        Raises :class:`RcmViolation` (after stopping the arm) when the measured shaft has
        left the trocar point by more than ``limits.rcm_alarm``.
        """
        q = self.backend.read_joints()
        lens = self.geometry.lens_state(self.backend.model.fkine(q))
        if lens.rcm_error > self.safety.limits.rcm_alarm:
            self.backend.stop()
            raise RcmViolation(
                f"measured RCM error {lens.rcm_error * 1e3:.2f} mm exceeds the alarm "
                f"{self.safety.limits.rcm_alarm * 1e3:.2f} mm: arm stopped"
            )
        return q, lens

    def execute(self, q: np.ndarray, lens: LensState, p_cam_dot: np.ndarray, dt: float,
                psi_rate: float | None = None, psi_target: float | None = None) -> MotionPlan:
        """Move the lens at ``ṗ_cam`` (base frame, m/s) for one period ``dt`` (s) from the
        measured ``(q, lens)`` of :meth:`measure`.

        The roll follows ``psi_target`` (absolute, rad) when given, else ``psi_rate`` (rad/s),
        else it is kept.
        """
        if psi_target is None:
            psi_target = lens.psi + (psi_rate or 0.0) * dt
        plan = self.safety.plan(q, lens, lens.p_cam + np.asarray(p_cam_dot, dtype=float) * dt, psi_target, dt)
        self.backend.send_joint_velocity(plan.qd, dt)
        return plan

    def step(self, p_cam_dot: np.ndarray, dt: float, psi_rate: float | None = None,
             psi_target: float | None = None) -> MotionPlan:
        """:meth:`measure` then :meth:`execute`."""
        q, lens = self.measure()
        return self.execute(q, lens, p_cam_dot, dt, psi_rate=psi_rate, psi_target=psi_target)

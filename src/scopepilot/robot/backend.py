"""The interface every robot backend implements: the simulated arm, UR (ur-rtde), myCobot.

A backend only reads joints and executes joint velocities. It never decides whether a
motion is safe: that is :class:`scopepilot.robot.safety.SafetyLayer`'s job, and
:class:`scopepilot.robot.safe_arm.SafeArm` is the only path from a controller to a
backend.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from scopepilot.robot.dh import DHRobot


@runtime_checkable
class RobotBackend(Protocol):
    """A 6-joint arm that takes joint-velocity commands (``speedJ`` on a UR)."""

    model: DHRobot

    def read_joints(self) -> np.ndarray:
        """Measured joint readings ``q`` (rad), shape (6,)."""
        ...

    def send_joint_velocity(self, qd: np.ndarray, dt: float) -> None:
        """Move at joint velocity ``qd`` (rad/s) for one control period ``dt`` (s)."""
        ...

    def stop(self) -> None:
        """Bring the arm to rest."""
        ...

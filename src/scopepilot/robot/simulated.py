"""A simulated arm: integrates joint-velocity commands exactly (the default backend)."""

from __future__ import annotations

import numpy as np

from scopepilot.robot.dh import DHRobot


class SimulatedRobot:
    """Kinematic simulation of an arm behind the :class:`RobotBackend` interface.

    Joint velocities are held for the control period and integrated exactly
    (``q ← q + q̇·dt``), so the arm reaches the joint target the safety layer planned.
    It enforces nothing itself; it records what it was asked, so that tests can check
    that every command it received respected the limits.

    Parameters
    ----------
    model : DHRobot
        Kinematic model.
    q0 : (6,) array
        Initial joint readings (rad).
    """

    def __init__(self, model: DHRobot, q0: np.ndarray) -> None:
        self.model = model
        self._q = np.array(q0, dtype=float)
        self.max_abs_qd_ratio = 0.0  # largest |q̇_i| / q̇_max,i ever commanded
        self.position_violations = 0  # steps that ended outside the joint limits

    def read_joints(self) -> np.ndarray:
        return self._q.copy()

    def send_joint_velocity(self, qd: np.ndarray, dt: float) -> None:
        qd = np.asarray(qd, dtype=float)
        self.max_abs_qd_ratio = max(self.max_abs_qd_ratio, float(np.max(np.abs(qd) / self.model.qd_max)))
        self._q = self._q + qd * dt
        if not self.model.within_limits(self._q):
            self.position_violations += 1

    def stop(self) -> None:
        pass

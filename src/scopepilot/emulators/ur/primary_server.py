"""The primary interface (port 30001), as far as a driver reads it: the arm's kinematics info, ten times a second.

The controller streams robot state messages to every client; this one carries the
*kinematics info* sub-package alone (:mod:`scopepilot.robot.ur_primary`): the emulated arm's
D-H table, nominal plus the factory calibration it was given.
"""

from __future__ import annotations

from scopepilot.emulators.ur.links import Client
from scopepilot.robot.ur_primary import KinematicsInfo, robot_state_message

#: s between two robot state messages (the controller's 10 Hz)
PERIOD_S = 0.1


class PrimaryServer:
    """Stream the kinematics info of ``controller.model`` to each client; :meth:`serve` runs one."""

    def __init__(self, controller, calibration_status: int = 1) -> None:
        self.c = controller
        self.calibration_status = calibration_status

    def message(self) -> bytes:
        m = self.c.model
        return robot_state_message(KinematicsInfo(theta=m.offset, a=m.a, d=m.d, alpha=m.alpha,
                                                  calibration_status=self.calibration_status))

    def serve(self, client: Client) -> None:
        data = self.message()
        while not client.closed.wait(PERIOD_S if client.link.up else 0.01):
            client.send(data)

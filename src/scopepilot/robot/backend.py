"""The interface every robot backend implements: the simulated arm, UR (ur-rtde), myCobot.

A backend reads what the arm reports (:class:`ArmState`), executes joint velocities, stops,
and keeps a watchdog. It never decides whether a motion is safe: that is
:class:`scopepilot.robot.safety.SafetyLayer`'s job, and
:class:`scopepilot.robot.safe_arm.SafeArm` is the only path from a controller to a
backend.

What a real driver must do, member by member (the simulated arm,
:class:`scopepilot.robot.simulated.SimulatedRobot`, does all of it and can inject each fault):

``model``
    The arm's :class:`~scopepilot.robot.dh.DHRobot` (its D-H table, joint and speed limits),
    whose joint zero is the driver's: convert vendor readings (degrees, another zero) inside
    the driver.
``read_state()``
    One consistent sample of the controller's data: joints ``q`` (rad), joint speeds ``qd``
    (rad/s), the controller's own timestamp (s, monotonic, from the controller's clock, not
    the PC's: UR's RTDE ``timestamp``; a myCobot has none, so its driver stamps the reply's
    arrival and says so) and the status flags. It must not raise for a status the arm
    reports (a protective stop is a flag, not an exception); it raises
    :class:`ConnectionLost` only when it has never had a sample, else returns the last
    sample with ``connected=False`` so that the caller sees a stale timestamp. Other
    failures raise :class:`BackendError`. UR: ``RTDEReceiveInterface.getActualQ``,
    ``getActualQd``, ``getTimestamp``, ``isConnected``, ``isProtectiveStopped``,
    ``isEmergencyStopped``, ``getRobotStatus`` bit 1 (program running), read in one
    receive cycle.
``read_joints()``
    ``read_state().q``, for callers that need only the joints; raises
    :class:`ConnectionLost` when the connection is down (stale joints must not look fresh).
``send_joint_velocity(qd, dt)``
    Command joint velocity ``qd`` (rad/s) for the control period ``dt`` (s); the arm holds
    it until the next command (UR ``speedJ(qd, a, dt)``). The driver must not clip or
    scale: the safety layer already did. When the arm cannot move (``not can_move``) it
    raises :class:`MotionRefused` and moves nothing; a lost link raises
    :class:`ConnectionLost`; a rejected command (UR returns ``False``) raises
    :class:`MotionRefused`.
``stop()``
    Bring the arm to rest now (UR ``speedStop``), whatever its state; raises
    :class:`ConnectionLost` when the stop could not be delivered.
``arm_watchdog(timeout_s)``
    Arm the controller-side watchdog: if no :meth:`kick` arrives within ``timeout_s`` (s),
    the controller stops the arm by itself and the program stops (UR: RTDE
    ``setWatchdog(1 / timeout_s)``, whose default action stops the control script; on an
    arm without one the driver runs a thread that calls the vendor's stop, and says so).
    Arming counts as a kick; ``None`` disarms. After it fired, ``program_running`` is False
    and motion is refused until the program is restarted.
``kick()``
    Reset the watchdog's timer (UR ``kickWatchdog``); call once per control period.

Exceptions are :class:`BackendError` or subclasses, so that a supervisor can catch one type.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from scopepilot.robot.dh import DHRobot


class BackendError(RuntimeError):
    """The backend failed: a communication error, or a command the arm rejected."""


class ConnectionLost(BackendError):
    """The link to the arm's controller is down."""


class MotionRefused(BackendError):
    """The arm cannot move now (protective stop, e-stop, program stopped) or rejected the command."""


@dataclass(frozen=True)
class ArmState:
    """One sample of what the arm reports.

    Attributes
    ----------
    q : (6,) ndarray
        Joint readings (rad).
    qd : (6,) ndarray
        Joint speeds (rad/s).
    timestamp : float
        The controller's clock at this sample (s); it advances by one controller cycle per
        fresh sample, so a timestamp that stops advancing means stale data.
    connected : bool
        The link to the controller is up (False: this sample is the last one received).
    protective_stop : bool
        The arm's safety system stopped it (a collision, a limit); needs an unlock.
    emergency_stop : bool
        An e-stop button is pressed; needs a release and a restart.
    program_running : bool
        The program that executes the commands runs (False after a watchdog expiry, a
        stop from the pendant, or before start).

    Examples
    --------
    >>> import numpy as np
    >>> s = ArmState(q=np.zeros(6), qd=np.zeros(6), timestamp=1.5)
    >>> s.can_move, s.faults()
    (True, ())
    >>> ArmState(q=np.zeros(6), qd=np.zeros(6), timestamp=1.5, protective_stop=True).faults()
    ('protective stop',)
    """

    q: np.ndarray
    qd: np.ndarray
    timestamp: float
    connected: bool = True
    protective_stop: bool = False
    emergency_stop: bool = False
    program_running: bool = True

    @property
    def can_move(self) -> bool:
        """True when a joint-velocity command would be executed."""
        return self.connected and self.program_running and not (self.protective_stop or self.emergency_stop)

    def faults(self) -> tuple[str, ...]:
        """What keeps the arm from moving, in words (empty when it can move)."""
        out = []
        if not self.connected:
            out.append("connection lost")
        if self.emergency_stop:
            out.append("emergency stop")
        if self.protective_stop:
            out.append("protective stop")
        if not self.program_running:
            out.append("program not running")
        return tuple(out)


@runtime_checkable
class RobotBackend(Protocol):
    """A 6-joint arm that takes joint-velocity commands (``speedJ`` on a UR).

    A driver may subclass this protocol to inherit :meth:`read_joints` from
    :meth:`read_state`. See the module docstring for what each member must do.
    """

    model: DHRobot

    def read_state(self) -> ArmState:
        """One sample of joints (rad), joint speeds (rad/s), controller timestamp (s) and status flags."""
        ...

    def read_joints(self) -> np.ndarray:
        """Measured joint readings ``q`` (rad), shape (6,); raises :class:`ConnectionLost` when disconnected."""
        state = self.read_state()
        if not state.connected:
            raise ConnectionLost("joints cannot be read: the connection to the arm is lost")
        return state.q

    def send_joint_velocity(self, qd: np.ndarray, dt: float) -> None:
        """Move at joint velocity ``qd`` (rad/s) for one control period ``dt`` (s)."""
        ...

    def stop(self) -> None:
        """Bring the arm to rest."""
        ...

    def arm_watchdog(self, timeout_s: float | None) -> None:
        """Arm the watchdog: without a :meth:`kick` for ``timeout_s`` (s) the arm stops by itself; ``None`` disarms."""
        ...

    def kick(self) -> None:
        """Reset the watchdog's timer."""
        ...

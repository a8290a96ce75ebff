"""ur-rtde's control script (``rtde_control.script``), as the controller runs it, over the RTDE registers.

The script the client uploads is a loop that runs once per controller period (its
``sync()``): read the command in ``input_int_register_0``, run it, and say so in
``output_int_register_0`` (1: ready for a command, 2: done with it). Real-time commands
(speedJ 9, speedL 10, servoJ 11, …) are run and answered *ready* in the same period; any
other command is run once and answered *done*, and the client then writes 0 (no command),
which the script answers *ready*. Arguments arrive in ``input_double_register_0…``, results
leave in ``output_int_register_1`` and ``output_double_register_0…``.

This module interprets the commands a velocity-controlled client uses, with the uploaded
script's numbers and semantics (ur-rtde 1.6.5, "RTDE Control Script Loaded (14.02.2024)"):

====  =====================================  ==================================================
cmd   client call                            what the controller does
====  =====================================  ==================================================
9     ``speedJ(qd, a, t)``                   speed thread: ``speedj(qd, a)`` until replaced
11    ``servoJ(q, v, a, t, lookahead, gain)``  servo thread: ``servoj(q, t)``
15    ``speedStop(a)``                       speed thread killed, ``stopj(a)``
16    ``servoStop(a)``                       servo thread killed, ``stopj(a)``
31    ``triggerProtectiveStop()``            a protective stop
35    ``setWatchdog(f)``                     ``rtde_set_watchdog("input_int_register_0", f, "stop")``
36    ``isPoseWithinSafetyLimits(p)``        1 in ``output_int_register_1`` (no pose limits here)
37    ``isJointsWithinSafetyLimits(q)``      1/0 in ``output_int_register_1`` (the joint limits)
99    ``kickWatchdog()``                     nothing (the register write is the kick)
255   ``stopScript()``                       the script ends
====  =====================================  ==================================================

Any other command is answered *done* without effect (the emulator does not move along paths).
"""

from __future__ import annotations

import numpy as np

#: commands the script runs in real-time mode (answered ready in the same period)
REALTIME = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
READY, DONE = 1, 2
SPEEDJ, SERVOJ, SPEED_STOP, SERVO_STOP = 9, 11, 15, 16
PROTECTIVE_STOP, SET_WATCHDOG, POSE_SAFE, JOINTS_SAFE, STOP_SCRIPT = 31, 35, 36, 37, 255


class Registers:
    """The controller's general-purpose RTDE registers (48 int and 48 double each way)."""

    def __init__(self) -> None:
        self.input_int = [0] * 48
        self.input_double = [0.0] * 48
        self.output_int = [0] * 48
        self.output_double = [0.0] * 48

    def set(self, name: str, value) -> None:
        kind, index = name.rsplit("_register_", 1)
        getattr(self, kind)[int(index)] = value


class ControlScript:
    """The uploaded script's main loop (see the module docstring), one :meth:`step` per period.

    Parameters
    ----------
    controller : URController
        Its arm (:class:`~scopepilot.emulators.ur.arm.EmulatedArm`), registers, watchdog and
        safety system.
    offset : int
        The register offset the client injected (0, or 24 for the upper range).
    """

    def __init__(self, controller, offset: int = 0) -> None:
        self.c = controller
        self.offset = offset
        self.executing = False
        self.commands: dict[int, int] = {}  # command number → times run

    def _in_int(self, i: int) -> int:
        return self.c.registers.input_int[i + self.offset]

    def _in_double(self, i: int) -> float:
        return self.c.registers.input_double[i + self.offset]

    def _vector(self, i: int) -> np.ndarray:
        return np.array([self._in_double(i + k) for k in range(6)])

    def _write_int(self, i: int, value: int) -> None:
        self.c.registers.output_int[i + self.offset] = int(value)

    def start(self) -> None:
        """The script's first lines: reset the async progress, signal ready."""
        self._write_int(2, 0)
        self._write_int(0, READY)
        self.executing = False

    def step(self) -> bool:
        """One pass of the main loop; False when the script ended (``stopScript``)."""
        cmd = self._in_int(0)
        if cmd in REALTIME:
            self._process(cmd)
            self._write_int(0, READY)
            return True
        if cmd == 0:
            self.executing = False
            self._write_int(0, READY)
            return True
        keep = True
        if not self.executing:
            keep = self._process(cmd)
        self.executing = True
        return keep

    def _process(self, cmd: int) -> bool:
        c = self.c
        self.commands[cmd] = self.commands.get(cmd, 0) + 1
        if cmd == SPEEDJ:
            c.arm.speedj(self._vector(0), acceleration=self._in_double(6))
        elif cmd == SERVOJ:
            c.arm.servoj(self._vector(0), time_s=self._in_double(8))
        elif cmd in (SPEED_STOP, SERVO_STOP):
            c.arm.stopj(self._in_double(0) or 10.0)
        elif cmd == PROTECTIVE_STOP:
            c.protective_stop("triggerProtectiveStop")
        elif cmd == SET_WATCHDOG:
            c.set_watchdog(f"input_int_register_{self.offset}", self._in_double(0))
        elif cmd == POSE_SAFE:
            self._write_int(1, 1)
        elif cmd == JOINTS_SAFE:
            self._write_int(1, 1 if c.joints_within_safety_limits(self._vector(0)) else 0)
        elif cmd == STOP_SCRIPT:
            return False
        if cmd in REALTIME:
            return True
        self._write_int(0, DONE)
        return True


__all__ = ["REALTIME", "READY", "DONE", "Registers", "ControlScript"]

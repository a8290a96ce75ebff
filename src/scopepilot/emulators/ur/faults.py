"""Faults to inject into a running UR emulator, one method each (tests and ``scopepilot emulate ur``).

==============================  ===================================================================
fault                           what the emulated controller does
==============================  ===================================================================
:meth:`drop_connection`         a pulled cable: nothing is delivered either way (the sockets stay
                                open) until :meth:`restore_connection`; the RTDE timestamp stops
                                reaching the client; the arm keeps the speed the program holds
                                until the RTDE watchdog, starved of updates, stops the program
:meth:`protective_stop`         the safety system stops the arm (``safety_mode`` 3, status bit 2);
                                the program stops; the dashboard unlocks it after ``unlock_delay_s``
:meth:`emergency_stop`          the arm stops, powers off (``safety_mode`` 7, bits 6 and 7), the
                                program stops; only :meth:`release_emergency_stop` (a person) then
                                the dashboard's ``power on`` and ``brake release`` bring it back
:meth:`stall_timestamp`         the RTDE outputs freeze (same ``timestamp``, joints, flags) while the
                                arm goes on moving; :meth:`resume_timestamp` ends it
:meth:`slow_replies`            every RTDE package and dashboard reply leaves that much later
:meth:`lose_commands`           the next ``n`` command packages (``input_int_register_0``) are
                                never read: overwritten before a controller cycle, as when the
                                network bunches two writes (the controller reads only the last)
:meth:`stop_script`             the program stops, as from the pendant
==============================  ===================================================================

A watchdog that expires needs no injection: stop kicking it (the controller then stops
the program and the arm; :attr:`URController.program_stopped_by` says why).
"""

from __future__ import annotations

import math


class URFaults:
    """The faults of one :class:`~scopepilot.emulators.ur.emulator.UREmulator` (see the module docstring)."""

    def __init__(self, emulator) -> None:
        self._e = emulator

    def drop_connection(self) -> None:
        self._e.controller.note("fault: connection dropped")
        self._e.link.drop()

    def restore_connection(self) -> None:
        self._e.link.restore()

    def protective_stop(self) -> None:
        self._e.controller.protective_stop("fault: protective stop")

    def emergency_stop(self) -> None:
        self._e.controller.emergency_stop()

    def release_emergency_stop(self) -> None:
        self._e.controller.release_emergency_stop()

    def stall_timestamp(self) -> None:
        self._e.controller.stall(True)

    def resume_timestamp(self) -> None:
        self._e.controller.stall(False)

    def slow_replies(self, seconds: float) -> None:
        """Every reply leaves ``seconds`` (s) later (0 ends it)."""
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"slow_replies: seconds must be finite and ≥ 0, got {seconds}")
        self._e.link.reply_delay_s = float(seconds)

    def lose_commands(self, n: int = 1) -> None:
        """The next ``n`` command packages the client writes are lost (``n`` ≥ 0; 0 ends it)."""
        if not (isinstance(n, (int, float)) and math.isfinite(n) and float(n).is_integer() and n >= 0):
            raise ValueError(f"lose_commands: n must be a whole number ≥ 0, got {n!r}")
        self._e.rtde.lose_commands = int(n)

    def stop_script(self) -> None:
        self._e.controller.stop_program("fault: stopped from the pendant")


__all__ = ["URFaults"]

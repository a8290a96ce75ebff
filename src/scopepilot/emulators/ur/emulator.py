"""One UR controller emulator on one loopback address: the controller's cycle and its five servers.

Examples
--------
>>> from scopepilot.robot.ur3e import UR3e
>>> with UREmulator("127.0.0.2", UR3e(), UR3e().home, rtde_port=0) as emu:   # port 0: free ports
...     emu.controller.rate_hz, emu.controller.program_running
(500.0, False)
"""

from __future__ import annotations

import threading

from scopepilot.emulators.ur.controller import URController
from scopepilot.emulators.ur.dashboard import DashboardServer
from scopepilot.emulators.ur.faults import URFaults
from scopepilot.emulators.ur.links import Link, Listener
from scopepilot.emulators.ur.primary_server import PrimaryServer
from scopepilot.emulators.ur.rtde_server import RTDEServer
from scopepilot.emulators.ur.script_server import ScriptServer
from scopepilot.robot.dh import DHRobot
from scopepilot.robot.ur_options import DHCalibration, calibrated_model

#: the controller's fixed ports (ur-rtde connects to these)
RTDE_PORT, DASHBOARD_PORT, PRIMARY_PORT, SECONDARY_PORT, REALTIME_PORT = 30004, 29999, 30001, 30002, 30003


class UREmulator:
    """A UR controller on ``host`` (see :mod:`scopepilot.emulators.ur`); a context manager.

    Parameters
    ----------
    host : str
        The loopback address to bind (``127.0.0.2`` …); each emulator needs its own.
    model : DHRobot
        The arm.
    q0 : (6,) array
        Where the arm stands (rad).
    series : {"e-series", "cb3"}
        500 Hz / PolyScope 5, or 125 Hz / PolyScope 3.
    latency_periods : int
        Controller periods from a command to the joints (default 2).
    unlock_delay_s : float
        The dashboard refuses to unlock a protective stop for this long (s; 5 on the arm).
    rtde_port : int
        30004 for ur-rtde; 0 binds every server on a free port (for tests of the emulator alone).
    calibration : dict, optional
        The arm's factory calibration (:class:`~scopepilot.robot.ur_options.DHCalibration`'s
        fields, m and rad): the emulated arm is the calibrated one, and the primary interface
        (port 30001) reports its table. Default the nominal table.
    """

    def __init__(self, host: str, model: DHRobot, q0, *, series: str = "e-series", latency_periods: int = 2,
                 unlock_delay_s: float = 5.0, rtde_port: int = RTDE_PORT, calibration: dict | None = None) -> None:
        self.host = host
        if calibration is not None:
            model = calibrated_model(model, DHCalibration(**calibration))
        self.controller = URController(model, q0, series=series, latency_periods=latency_periods,
                                       unlock_delay_s=unlock_delay_s)
        self.link = Link()
        self.rtde = RTDEServer(self.controller)
        self.dashboard = DashboardServer(self.controller)
        self.scripts = ScriptServer(self.controller)
        self.primary = PrimaryServer(self.controller)
        self.faults = URFaults(self)
        fixed = rtde_port != 0
        self._ports = {"rtde": rtde_port, "dashboard": DASHBOARD_PORT if fixed else 0,
                       "primary": PRIMARY_PORT if fixed else 0,
                       "secondary": SECONDARY_PORT if fixed else 0, "realtime": REALTIME_PORT if fixed else 0}
        self._listeners: list[Listener] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> "UREmulator":
        """Bind the five ports, start the controller's cycle; ready for clients on return."""
        c = self.controller
        c.model.fkine(c.arm.q)  # load the compiled kinematics now, not in the first cycle (under the lock)
        c.model.within_limits(c.arm.q)
        serve = {"rtde": self.rtde.serve, "dashboard": self.dashboard.serve, "primary": self.primary.serve,
                 "secondary": self.scripts.serve, "realtime": self.scripts.serve}
        try:
            for name, port in self._ports.items():
                self._listeners.append(Listener(self.host, port, self.link, serve[name], f"ur-{name}"))
        except OSError:
            self.stop()
            raise
        self._thread = threading.Thread(target=self.controller.run, args=(self._stop,), name="ur-controller",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.link.close_all()
        for lst in self._listeners:
            lst.close()
        self._listeners.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> "UREmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


__all__ = ["UREmulator", "RTDE_PORT", "DASHBOARD_PORT", "PRIMARY_PORT", "SECONDARY_PORT", "REALTIME_PORT"]

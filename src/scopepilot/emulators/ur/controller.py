"""The emulated UR controller: its cycle, safety system, program state and the data it reports.

:class:`URController` is the state behind every server (:mod:`.rtde_server`, :mod:`.dashboard`,
:mod:`.script_server`): one thread steps it once per controller period (500 Hz e-Series,
125 Hz CB3), and every step

1. runs the uploaded control script's loop once (:class:`~.control_script.ControlScript`),
2. checks the RTDE watchdog (``rtde_set_watchdog``: no update of the watched input for
   longer than ``1 / min_frequency`` stops the program, and with it the arm),
3. moves the arm (:class:`~.arm.EmulatedArm`) and advances the controller clock,
4. sends every RTDE client its output recipe at the rate it asked.

All state is guarded by one lock: servers call in from their own threads.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from scopepilot.emulators.ur.arm import EmulatedArm
from scopepilot.emulators.ur.control_script import ControlScript, Registers
from scopepilot.robot.dh import DHRobot

# robot modes, safety modes and bits (RTDE guide)
ROBOT_MODE = {"POWER_OFF": 3, "POWER_ON": 4, "IDLE": 5, "RUNNING": 7}
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_ROBOT_EMERGENCY_STOP = 1, 3, 7
RUNTIME_STOPPED, RUNTIME_PLAYING = 1, 2
#: controller versions reported over RTDE (major, minor, bugfix, build) and the dashboard
VERSIONS = {"e-series": (5, 11, 1, 108318), "cb3": (3, 15, 7, 106331)}
#: a program stop ramps the joints down at this deceleration (rad/s²)
PROGRAM_STOP_DECELERATION = 10.0


def _axis_angle(R: np.ndarray) -> np.ndarray:
    angle = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))
    if angle < 1e-12:
        return np.zeros(3)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    n = np.linalg.norm(axis)
    if n < 1e-12:  # angle ≈ π: the axis from the symmetric part
        axis = np.sqrt(np.maximum(np.diag(R) + 1.0, 0.0) / 2.0)
        n = np.linalg.norm(axis)
    return axis / n * angle


class URController:
    """One emulated controller (see the module docstring).

    Parameters
    ----------
    model : DHRobot
        The arm's kinematics and limits.
    q0 : (6,) array
        Where the arm stands (rad).
    series : {"e-series", "cb3"}
        500 Hz and PolyScope 5, or 125 Hz and PolyScope 3.
    latency_periods : int
        Controller periods between a command and its effect on the joints.
    unlock_delay_s : float
        How long after a protective stop the dashboard accepts an unlock (5 s on the arm).
    remote_control : bool
        What ``is in remote control`` answers (the pendant's local/remote switch).
    """

    def __init__(self, model: DHRobot, q0, series: str = "e-series", latency_periods: int = 2,
                 unlock_delay_s: float = 5.0, remote_control: bool = True) -> None:
        if series not in VERSIONS:
            raise ValueError(f"series: {series!r}; choose 'e-series' (500 Hz) or 'cb3' (125 Hz)")
        self.model = model
        self.series = series
        self.version = VERSIONS[series]
        self.rate_hz = 500.0 if series == "e-series" else 125.0
        self.period_s = 1.0 / self.rate_hz
        self.arm = EmulatedArm(model, q0, self.period_s, latency_periods)
        self.registers = Registers()
        self.lock = threading.RLock()
        self.unlock_delay_s = float(unlock_delay_s)
        self.remote_control = remote_control
        self.time = 0.0  # the controller clock (s), RTDE ``timestamp``
        self.steps = 0
        self.robot_mode = ROBOT_MODE["RUNNING"]
        self.protective = False
        self.protective_since = -math.inf
        self.emergency = False
        self.script: ControlScript | None = None
        self.last_commands: dict[int, int] = {}  # the commands the last program ran (number → times)
        self._pending_script: tuple[int, int] | None = None  # (start at step, register offset)
        self.program_stopped_by: str | None = None
        self.watchdog: tuple[str, float] | None = None  # (input variable, min frequency)
        self.input_updated: dict[str, float] = {}  # input variable → controller time of its last write
        self.stalled: dict | None = None  # the frozen output sample while the timestamp is stalled
        self.popup: str | None = None
        self.log: list[tuple[float, str]] = []  # (controller time, what happened): the emulator's own log
        self._listeners: list = []  # called with the step index after every step (the RTDE server)

    # -------------------------------------------------------------- program and safety
    @property
    def program_running(self) -> bool:
        return self.script is not None

    def note(self, text: str) -> None:
        self.log.append((self.time, text))

    def upload_script(self, offset: int) -> None:
        """A control script arrived: stop any running program, start it on the next step."""
        with self.lock:
            if self.script is not None:
                self.stop_program("a new script was uploaded")
            if self.emergency or self.protective or self.robot_mode != ROBOT_MODE["RUNNING"]:
                self.note("script refused: the arm cannot run a program now")
                return
            self._pending_script = (self.steps + 1, offset)

    def stop_program(self, why: str) -> None:
        """The program stops (its threads die); the arm ramps to rest, the watchdog is released."""
        with self.lock:
            self._pending_script = None
            if self.script is None:
                return
            self.last_commands = self.script.commands
            self.script = None
            self.program_stopped_by = why
            self.watchdog = None
            self.arm.stopj(PROGRAM_STOP_DECELERATION)
            self.note(f"program stopped: {why}")

    def protective_stop(self, why: str = "protective stop") -> None:
        with self.lock:
            self.arm.halt()
            self.protective, self.protective_since = True, time.monotonic()  # the 5 s are wall time
            self.stop_program(why)
            self.popup = "protective stop"

    def emergency_stop(self) -> None:
        with self.lock:
            self.arm.halt()
            self.emergency = True
            self.stop_program("emergency stop")
            self.robot_mode = ROBOT_MODE["POWER_OFF"]
            self.popup = "emergency stop"

    def release_emergency_stop(self) -> None:
        """The button is twisted out (a person does it): the arm stays powered off until the operator powers it."""
        with self.lock:
            self.emergency = False

    def unlock_protective_stop(self) -> str:
        """The dashboard's ``unlock protective stop``: the reply the dashboard server gives."""
        with self.lock:
            if self.protective and time.monotonic() - self.protective_since < self.unlock_delay_s:
                return ("Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective "
                        "stop before unlocking")
            self.protective = False
            self.popup = None
            return "Protective stop releasing"

    def set_watchdog(self, variable: str, min_frequency: float) -> None:
        with self.lock:
            self.watchdog = (variable, float(min_frequency)) if min_frequency > 0 else None
            self.input_updated[variable] = self.time

    def joints_within_safety_limits(self, q: np.ndarray) -> bool:
        return bool(np.all(np.isfinite(q)) and self.model.within_limits(q))

    def write_inputs(self, names: list[str], values: list) -> None:
        """An RTDE client's data package: the inputs it writes, and when (the watchdog's kicks)."""
        with self.lock:
            for name, value in zip(names, values):
                if "_register_" in name:
                    self.registers.set(name, value)
                self.input_updated[name] = self.time

    # -------------------------------------------------------------- the cycle
    def step(self) -> None:
        """One controller period (see the module docstring)."""
        with self.lock:
            if self._pending_script is not None and self.steps >= self._pending_script[0]:
                self.script = ControlScript(self, self._pending_script[1])
                self._pending_script = None
                self.program_stopped_by = None
                self.script.start()
                self.note("program started: rtde_control")
            if self.script is not None and not self.script.step():
                self.stop_program("the script ended (stopScript)")
            if self.watchdog is not None and self.script is not None:
                var, f = self.watchdog
                if self.time - self.input_updated.get(var, self.time) > 1.0 / f:
                    self.stop_program(f"RTDE watchdog: no update of {var} for more than {1.0 / f:.3f} s")
            self.arm.step()
            self.time += self.period_s
            self.steps += 1
            step = self.steps
        for listener in self._listeners:
            listener(step)

    # -------------------------------------------------------------- what the controller reports
    def _status(self) -> dict:
        power = self.robot_mode in (ROBOT_MODE["POWER_ON"], ROBOT_MODE["IDLE"], ROBOT_MODE["RUNNING"])
        bits = (1 if power else 0) | (2 if self.script is not None else 0)
        if self.emergency:
            safety_mode, safety_bits = SAFETY_ROBOT_EMERGENCY_STOP, (1 << 6) | (1 << 7) | (1 << 10)
        elif self.protective:
            safety_mode, safety_bits = SAFETY_PROTECTIVE_STOP, (1 << 2) | (1 << 10)
        else:
            safety_mode, safety_bits = SAFETY_NORMAL, 1
        T = self.model.fkine(self.arm.q)
        tcp = [*T[:3, 3], *_axis_angle(T[:3, :3])]
        q, qd = list(self.arm.q), list(self.arm.qd)
        return {
            "timestamp": self.time, "actual_q": q, "actual_qd": qd, "target_q": q, "target_qd": qd,
            "actual_TCP_pose": tcp, "target_TCP_pose": tcp,
            "robot_mode": self.robot_mode, "safety_mode": safety_mode, "safety_status": safety_mode,
            "safety_status_bits": safety_bits, "robot_status_bits": bits,
            "runtime_state": RUNTIME_PLAYING if self.script is not None else RUNTIME_STOPPED,
            "speed_scaling": 1.0, "target_speed_fraction": 1.0, "joint_mode": [253] * 6,
            "actual_main_voltage": 48.0, "actual_robot_voltage": 48.0,
        }

    def sample(self) -> dict:
        """The named outputs of this instant (frozen while the timestamp is stalled); registers read live."""
        with self.lock:
            return self.stalled if self.stalled is not None else self._status()

    def stall(self, on: bool) -> None:
        with self.lock:
            self.stalled = self._status() if on else None

    def add_listener(self, fn) -> None:
        self._listeners.append(fn)

    # -------------------------------------------------------------- running it
    def run(self, stop: threading.Event) -> None:
        """Step at the controller rate on the monotonic clock until ``stop`` is set (a late step is not made up)."""
        t0 = time.perf_counter()
        k = 0
        while not stop.is_set():
            k += 1
            self.step()
            due = t0 + k * self.period_s
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -5 * self.period_s:  # far behind (a loaded machine): resynchronise, do not burst
                t0, k = time.perf_counter(), 0


__all__ = ["URController", "ROBOT_MODE", "VERSIONS"]

"""The UR driver: :class:`~scopepilot.robot.backend.RobotBackend` over ur-rtde (RTDE, the control script, the dashboard).

:class:`URBackend` opens ur-rtde's three clients to the controller at ``host``:
``RTDEReceiveInterface`` (the state, at the controller's rate), ``RTDEControlInterface``
(uploads ur-rtde's control script and drives it through RTDE registers) and
``DashboardClient`` (port 29999, for recovery). Per control period:

- :meth:`read_state` reads joints, speeds, the controller's ``timestamp`` and the status
  (protective stop, e-stop, robot status bit 1 "program running", robot and safety mode) from
  the receive interface, re-reading once when a new package arrived in between. A timestamp
  that has not advanced for ``stale_after_s`` marks the sample ``connected=False`` (stale data
  looks fresh otherwise), and so does a closed RTDE link of either interface.
- :meth:`send_joint_velocity` sends ``speedJ(qd, a, dt)`` (or ``servoJ`` to the integrated
  target). Every return value is checked: a dead script makes ur-rtde return ``False`` while
  ``isConnected()`` stays true, and that becomes :class:`MotionRefused` naming the cause.
- The controller's own safety limits guard the joints through ``isJointsWithinSafetyLimits``
  when the watchdog is armed (the start of motion) and at recovery; with ``safety_check_s``
  also every that long, on the joints one check period ahead. It is a full command round trip
  (2–3 controller periods), too slow for every period, and over a silent link (a pulled cable)
  ur-rtde waits for its answer until its execution timeout: the check is made only on a fresh
  sample (under two controller periods old), which narrows that window but cannot close it.
- :meth:`kick` kicks the controller's RTDE watchdog. ``setWatchdog`` watches updates of
  ``input_int_register_0``, the command register, so a period that sent speedJ has kicked
  it already; ``kickWatchdog()`` is sent only in a period that sent nothing. (Sending both
  writes the register twice in one controller cycle and the controller keeps only the last
  value: the speedJ is lost. Against the emulator, 173 of 200 speedJ calls followed by a
  kick were never executed.) After a stop, the kick is the stop again: a stop the controller
  never read (bunched with the next write by the network) would otherwise leave the arm at
  its last speed while kicks kept the watchdog quiet.

Recovery is operator-initiated (:meth:`recover`): wait ``unlock_wait_s`` (≥ 5 s) after a
protective stop, unlock it through the dashboard, re-upload the control script, re-arm the
watchdog. An e-stop is never cleared by software.

Not thread-safe: ur-rtde's interfaces must be used from one thread, and its Python bindings
hold the interpreter lock while they block. The driver lives in the control process alone
(the perception process never touches it).
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Callable

import numpy as np

from scopepilot.robot.backend import ArmState, BackendError, ConnectionLost, MotionRefused, RobotBackend
from scopepilot.robot.dh import DHRobot
from scopepilot.robot.ur_options import CONTROLLER_RATE_HZ, URDriverOptions, calibrated_model, series_of
from scopepilot.robot.ur_primary import CalibrationUnavailable, calibration_from, read_kinematics

ROBOT_MODE_RUNNING = 7
#: safety modes that stop the arm and need an operator, other than protective stop and e-stop
SAFETY_STOPS = {5: "safeguard stop", 8: "safety violation", 9: "safety fault", 12: "automatic mode safeguard stop",
                13: "three-position enabling stop"}
EMERGENCY_SAFETY_MODES = {6, 7}
NO_CALIBRATION_WARNING = (
    "UR driver: no factory calibration applied ({reason}); the nominal D-H table of {robot} differs "
    "from this arm's own by up to a few millimetres and tenths of a degree, so the computed lens pose and the "
    "RCM error are off by as much (a lens 0.2 m out: millimetres at the trocar). Copy the calibration from the "
    "controller (calibration.conf, or the primary interface's kinematics info) into backend.ur.calibration.")


def _clients():
    try:
        import dashboard_client
        import rtde_control
        import rtde_receive
    except ImportError as err:
        raise BackendError(f"the UR driver needs ur-rtde: pip install 'scopepilot[robots]' ({err})") from None
    return rtde_control, rtde_receive, dashboard_client


class URBackend(RobotBackend):
    """A UR arm through ur-rtde (see the module docstring).

    Parameters
    ----------
    host : str
        The controller's address.
    model : DHRobot
        The arm's nominal model (``ur3`` CB3, ``ur3e`` e-Series); the factory calibration of
        ``options`` is added to it.
    options : URDriverOptions, optional
        Command mode, accelerations, stale-data threshold, guard period, calibration.
    clock : callable
        Monotonic seconds (the stale-data timer, the recovery wait).

    Raises
    ------
    BackendError
        The controller cannot be reached, is not in remote control, or runs another series
        than the model's (a UR3e model on a CB3 controller).
    """

    def __init__(self, host: str, model: DHRobot, options: URDriverOptions | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.host = host
        self.options = options if options is not None else URDriverOptions()
        self.series = series_of(model.name)
        self.rate_hz = CONTROLLER_RATE_HZ[self.series]
        #: seconds between a command and its effect in the joints read back (SafeArm's predictor)
        self.command_latency_s = self.options.command_latency_periods / self.rate_hz
        #: speedJ's ramp towards each new speed (rad/s², leading joint); servoJ follows positions
        self.command_acceleration = self.options.acceleration if self.options.command == "speedj" else None
        self.model = calibrated_model(model, self.options.calibration)
        self.clock = clock
        self._sent = False  # a command went out since the last kick (it kicked the watchdog)
        self._stopped = False  # the last command was a stop (or zero speed): a kick repeats it
        self._watchdog_s: float | None = None
        self._next_check = -math.inf
        self._servo_target: np.ndarray | None = None
        self._last_ts: float | None = None
        self._ts_seen_at = 0.0
        self._state: ArmState | None = None
        self._protective_since: float | None = None
        #: why the arm cannot move, in words (the last sample's), for the log
        self.cause = ""
        rtde_control, rtde_receive, dashboard_client = _clients()
        try:
            self._dashboard = dashboard_client.DashboardClient(host)
            self._dashboard.connect(2000)
            self._check_series(self._dashboard.polyscopeVersion())
            self._receive = rtde_receive.RTDEReceiveInterface(host, self.rate_hz)
            self._control = rtde_control.RTDEControlInterface(host, self.rate_hz)
        except BackendError:
            raise
        except Exception as err:  # noqa: BLE001  ur-rtde raises RuntimeError for every connection failure
            raise BackendError(f"backend.host: cannot open the UR controller at {host} ({err}); check the address, "
                               "that the arm is powered, brakes released and in remote control") from None
        #: where the factory calibration came from: "setup", "controller", or None (the nominal table)
        self.calibration_source = "setup" if self.options.calibration is not None else None
        if self.calibration_source is None:
            reason = "backend.ur.calibration is empty and read_calibration is off"
            if self.options.read_calibration:
                try:
                    self.model = calibrated_model(model, calibration_from(read_kinematics(host), model))
                    self.calibration_source = "controller"
                except CalibrationUnavailable as err:
                    reason = f"backend.ur.calibration is empty and {err}"
            if self.calibration_source is None:
                warnings.warn(NO_CALIBRATION_WARNING.format(robot=model.name, reason=reason), UserWarning,
                              stacklevel=2)
        self.read_state()

    def _check_series(self, version: str) -> None:
        try:
            major = int(version.split(".")[0])
        except ValueError:
            return  # an answer without a version: nothing to compare
        series = "e-series" if major >= 5 else "cb3"
        if series != self.series:
            want = "ur3e" if series == "e-series" else "ur3"
            raise BackendError(f"backend.robot: the controller at {self.host} runs PolyScope {version} ({series}) but "
                               f"the model is {self.model.name} ({self.series}); set robot: {want}")

    # -------------------------------------------------------------- the state
    def _sample(self):
        r = self._receive
        return (r.getTimestamp(), r.getActualQ(), r.getActualQd(), r.isProtectiveStopped(), r.isEmergencyStopped(),
                r.getRobotStatus(), r.getRobotMode(), r.getSafetyMode())

    def read_state(self) -> ArmState:
        """One sample from the receive interface (see the module docstring)."""
        try:
            sample = self._sample()
            if self._receive.getTimestamp() != sample[0]:  # a package arrived mid-read: take the new one whole
                sample = self._sample()
            link = self._receive.isConnected() and self._control.isConnected()
        except Exception as err:  # noqa: BLE001
            if self._state is None:
                raise ConnectionLost(f"no sample from the UR controller at {self.host}: {err}") from None
            raise BackendError(f"reading the UR state failed: {err}") from None
        ts, q, qd, protective, emergency, status, robot_mode, safety_mode = sample
        now = self.clock()
        if ts != self._last_ts:
            self._last_ts, self._ts_seen_at = ts, now
        fresh = now - self._ts_seen_at <= self.options.stale_after_s
        emergency = emergency or safety_mode in EMERGENCY_SAFETY_MODES
        protective = protective or safety_mode in SAFETY_STOPS
        running = bool(int(status) & 2) and robot_mode == ROBOT_MODE_RUNNING
        if protective and self._protective_since is None:
            self._protective_since = now
        elif not protective:
            self._protective_since = None
        self._state = ArmState(q=np.asarray(q, float), qd=np.asarray(qd, float), timestamp=float(ts),
                               connected=bool(link and fresh), protective_stop=bool(protective),
                               emergency_stop=bool(emergency), program_running=running)
        words = list(self._state.faults())
        if not fresh:
            words.append(f"stale data: the controller's timestamp has not advanced for {now - self._ts_seen_at:.3f} s")
        if safety_mode in SAFETY_STOPS:
            words.append(SAFETY_STOPS[safety_mode])
        if robot_mode != ROBOT_MODE_RUNNING:
            words.append(f"robot mode {robot_mode} (not running: powered off or brakes engaged)")
        self.cause = ", ".join(words)
        return self._state

    def _refusal(self, what: str) -> BackendError:
        # The control interface has its own RTDE session: it may see a protective stop or a stopped
        # script a cycle or two before the receive interface does. Wait up to three controller
        # cycles for the reason to show, so that the FAULT names it rather than "returned False".
        deadline = time.monotonic() + 3.0 / self.rate_hz
        while True:
            state = self.read_state()
            if not state.connected:
                return ConnectionLost(f"{what}: the link to the UR controller is down ({self.cause})")
            if not state.can_move or self.cause:
                return MotionRefused(f"{what}: {self.cause}")
            if time.monotonic() >= deadline:
                return MotionRefused(f"{what}: ur-rtde returned False (the control script did not take the command)")
            time.sleep(0.0005)

    # -------------------------------------------------------------- commands
    def send_joint_velocity(self, qd: np.ndarray, dt: float) -> None:
        state = self._state if self._state is not None else self.read_state()
        if not state.connected:
            raise ConnectionLost(f"command not sent: the link to the UR controller is down ({self.cause})")
        if not state.can_move:
            raise MotionRefused(f"command refused: {self.cause}")
        qd = np.asarray(qd, dtype=float)
        o = self.options
        now = self.clock()
        if o.safety_check_s is not None and now >= self._next_check and self._fresh(now):
            self._guard(state.q + qd * o.safety_check_s, f"the arm reaches in {o.safety_check_s} s")
            self._next_check = now + o.safety_check_s
        if o.command == "speedj":
            ok = self._control.speedJ(qd.tolist(), o.acceleration, float(dt))
        else:
            if self._servo_target is None:
                self._servo_target = state.q.copy()
            self._servo_target = self._servo_target + qd * dt
            ok = self._control.servoJ(self._servo_target.tolist(), 0.0, 0.0, float(dt), o.servo_lookahead_s,
                                      o.servo_gain)
        if not ok:
            self._servo_target = None
            raise self._refusal("speedJ refused" if o.command == "speedj" else "servoJ refused")
        self._sent = True
        self._stopped = not np.any(qd)

    def _fresh(self, now: float) -> bool:
        return now - self._ts_seen_at < 2.0 / self.rate_hz

    def _guard(self, q: np.ndarray, what: str) -> None:
        if not self._control.isJointsWithinSafetyLimits(np.asarray(q, float).tolist()):
            raise self._refusal(f"the controller's safety limits refuse the joints {np.round(q, 4).tolist()} (rad) "
                                f"{what}")

    def stop(self) -> None:
        """Bring the arm to rest: ``speedJ(0, stop_deceleration)`` (servoJ: hold the measured joints).

        A real-time command, not ``speedStop``: ur-rtde waits for a non-real-time command's
        answer until its execution timeout, and over a silent link that blocks the control
        loop. A controller that holds the arm already (script stopped, safety stop) is fine.
        """
        self._servo_target = None
        ok = self._send_stop()
        self._sent = self._stopped = True
        if ok:
            return
        state = self.read_state()
        if not state.connected:
            raise ConnectionLost(f"stop not delivered: the link to the UR controller is down ({self.cause})")
        if state.can_move:
            raise BackendError("the stop was refused while the control script runs")
        # the program is stopped or the safety system holds the arm: the controller has stopped it

    def _send_stop(self) -> bool:
        c, o = self._control, self.options
        if o.command == "speedj":
            return c.speedJ([0.0] * 6, o.stop_deceleration, 1.0 / self.rate_hz)
        state = self._state if self._state is not None else self.read_state()
        return c.servoJ(state.q.tolist(), 0.0, 0.0, 1.0 / self.rate_hz, o.servo_lookahead_s, o.servo_gain)

    def arm_watchdog(self, timeout_s: float | None) -> None:
        """``setWatchdog(1 / timeout_s)``: the controller stops the script when no command or kick arrives in time."""
        if timeout_s is None:
            raise BackendError("the controller's RTDE watchdog cannot be disarmed while the control script runs; "
                               "stop the script (stop())")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"watchdog timeout must be a finite number of seconds > 0, got {timeout_s}")
        state = self._state if self._state is not None else self.read_state()
        if state.connected and self._fresh(self.clock()):
            self._guard(state.q, "where the arm stands")
        if not self._control.setWatchdog(1.0 / timeout_s):
            raise self._refusal("setWatchdog refused")
        self._watchdog_s = float(timeout_s)
        self._sent = False

    def kick(self) -> None:
        """Kick the watchdog: a command sent this period did already; after a stop, the stop again; else ``kickWatchdog()``.

        ``kickWatchdog()`` keeps the control script running with the speed it holds. A stop
        whose package the controller never read (two writes bunched by the network between
        two of its cycles: only the last is read) would leave the arm at its last speed while
        the kicks kept the watchdog quiet. Repeating the stop kicks as well (it writes the
        command register) and makes the last word the controller hears a stop, every period.
        """
        if self._sent:
            self._sent = False
            return
        if self._stopped:
            if not self._send_stop():
                raise self._refusal("the repeated stop (the watchdog kick after a stop) was refused")
            return
        if not self._control.kickWatchdog():
            raise self._refusal("kickWatchdog refused")

    # -------------------------------------------------------------- recovery (the operator's)
    def recover(self, sleep: Callable[[float], None] = time.sleep, timeout_s: float = 10.0) -> None:
        """Bring the arm back after a protective stop, a stopped script or a watchdog expiry, at an operator's request.

        Waits until ``unlock_wait_s`` after the protective stop, unlocks it through the
        dashboard, re-uploads the control script and re-arms the watchdog. The supervisor
        still needs its own reset and a fresh enable.

        Raises
        ------
        MotionRefused
            An e-stop is pressed (never cleared by software), or the arm is not powered.
        BackendError
            The dashboard refused the unlock, or the script did not start within ``timeout_s``.
        """
        state = self.read_state()
        if state.emergency_stop:
            raise MotionRefused("an emergency stop is never cleared by software: release the button, then power "
                                "on and release the brakes at the pendant, then recover")
        if state.protective_stop:
            since = self._protective_since if self._protective_since is not None else self.clock()
            wait = since + self.options.unlock_wait_s - self.clock()
            if wait > 0:
                sleep(wait)
            try:
                self._dashboard.closeSafetyPopup()
                self._dashboard.unlockProtectiveStop()
            except Exception as err:  # noqa: BLE001
                raise BackendError(f"the dashboard did not unlock the protective stop: {err}") from None
        if not self._control.isConnected():
            self._control.reconnect()
        if not self._receive.isConnected():
            self._receive.reconnect()
        if not self._control.reuploadScript():
            raise BackendError("the control script could not be re-uploaded")
        t_end = self.clock() + timeout_s
        while not self.read_state().program_running:
            if self.clock() > t_end:
                raise BackendError(f"the control script did not start within {timeout_s} s ({self.cause})")
            sleep(0.01)
        if self._watchdog_s is not None:
            self.arm_watchdog(self._watchdog_s)
        self._next_check = -math.inf

    def close(self) -> None:
        """Stop the script and disconnect the three clients.

        Over a silent link (a pulled cable) the script is not stopped (ur-rtde would wait for
        the program to end) and ur-rtde's disconnect can block until data flows again: its
        receive thread sits in a socket read that only data or a closed socket ends.
        """
        calls = [self._control.disconnect, self._receive.disconnect, self._dashboard.disconnect]
        if self._state is not None and self._state.connected:
            calls.insert(0, self._control.stopScript)
        for fn in calls:
            try:
                fn()
            except Exception:  # noqa: BLE001  closing: a client already gone is fine
                pass


def open_backend(backend_setup, model: DHRobot, q0, clock: Callable[[], float]) -> URBackend:
    """The UR arm of a setup (:mod:`scopepilot.robot.drivers`); a real arm starts where it stands (``q0`` unused)."""
    return URBackend(backend_setup.host, model, backend_setup.ur, clock=clock)


__all__ = ["URBackend", "open_backend", "NO_CALIBRATION_WARNING"]

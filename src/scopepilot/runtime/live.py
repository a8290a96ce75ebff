"""``scopepilot run``'s wiring: a setup file in, the one control loop running at the control rate.

:class:`LiveRun` builds, from a :class:`~scopepilot.runtime.setup.LoadedSetup`:

- the arm: a :class:`~scopepilot.robot.simulated.SimulatedRobot` on the monotonic clock, or the
  driver :mod:`scopepilot.robot.drivers` opens for ``backend.kind`` (a UR starts where it stands:
  its measured joints are checked against the trocar), behind :class:`~scopepilot.robot.safe_arm.SafeArm`;
- the perception process (:mod:`scopepilot.runtime.perception_process`) and its source
  (:class:`~scopepilot.runtime.sources.ProcessSource`), which also publishes the measured lens
  pose each period for the digital twin;
- the supervisor (DISABLED at start-up), the operator (the pedal and the console, or the
  program's own consent with ``operator.auto_enable`` on a simulated arm), the run log;
- the loop, run by :func:`~scopepilot.runtime.loop.run_paced` until ``--duration`` or a stop.

Whatever ends the run (the duration, Ctrl-C, SIGTERM, an error) stops the arm, then the
perception process, then closes the log: :meth:`LiveRun.run`'s ``finally``.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from scopepilot.robot.registry import get_robot
from scopepilot.robot.safe_arm import SafeArm
from scopepilot.robot.drivers import open_backend
from scopepilot.robot.simulated import SimulatedRobot
from scopepilot.runtime.loop import AutoOperator, ControlLoop, Controller, PacedRun, Period, run_paced
from scopepilot.runtime.operator_input import OperatorInput
from scopepilot.runtime.perception_process import PerceptionProcess, PerceptionSpec
from scopepilot.runtime.realtime import frozen_heap, realtime_thread
from scopepilot.runtime.setup import LoadedSetup, check_start, initial_joints
from scopepilot.runtime.sources import InstrumentTips, ProcessSource
from scopepilot.runtime.states import MotionMode, State
from scopepilot.runtime.supervisor import Supervisor
from scopepilot.runtime.supervisor_inputs import OperatorCommands


# ------------------------------------------------------------------ the operator
class OperatorPanel:
    """The operator's pedal and console as one :class:`~scopepilot.runtime.loop.OperatorPort`.

    Parameters
    ----------
    op : OperatorInput
        Held keys, the pedal and console enable sources, the required set.
    keys : EvdevKeyReader, optional
        The pedal's key events (``poll(now)``); an enable-key press is an *enable* edge.
    console : ConsoleBridge, optional
        The web console: its command edges and jog (``take_commands(now)``); its heartbeat
        beats ``op.console``.
    """

    def __init__(self, op: OperatorInput, keys=None, console=None) -> None:
        self.op, self.keys, self.console = op, keys, console

    def poll(self, now: float, state: State) -> tuple[bool, OperatorCommands]:
        from scopepilot.runtime.jog import agreed_jog
        from scopepilot.runtime.keys import KeyAction

        pressed = False
        if self.keys is not None:
            events = self.keys.poll(now)
            self.op.keys.apply(events)
            pressed = any(e.key == self.op.config.enable_key and e.action is KeyAction.DOWN for e in events)
        c = self.console.take_commands(now) if self.console is not None else OperatorCommands()
        jog = agreed_jog(self.op.jog(), c.jog)
        commands = OperatorCommands(enable=c.enable or pressed, hold=c.hold, reset=c.reset, stop=c.stop,
                                    take_over=c.take_over, hand_back=c.hand_back, jog=jog)
        return self.op.enabled(now), commands


# ------------------------------------------------------------------ what the run measures
@dataclass
class LiveStats:
    """Figures of a live run, gathered period by period (the loop's :class:`PeriodLogger`)."""

    t_start: float | None = None
    t_end: float | None = None
    periods: int = 0
    capture_to_command_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    tracking: int = 0
    inside_R: int = 0
    scored: int = 0
    pixel_error_px: list[float] = field(default_factory=list)
    events: list = field(default_factory=list)
    nonzero_after_fault: int = 0
    rcm_error_max: float = 0.0  # the largest measured RCM error (m)
    _last_obs: tuple | None = None  # the frame_key of the last period's observation
    _fault: bool = False

    def period(self, p: Period) -> None:
        if self.t_start is None:
            self.t_start = p.t
        self.t_end = p.t
        self.periods += 1
        self.compute_s.append(p.compute_s)
        obs = p.observation
        if p.mode is MotionMode.TRACK:
            self.tracking += 1
            if obs.frame_key != self._last_obs and obs.count:  # the first command from this frame
                self.capture_to_command_s.append(p.t + p.compute_s - obs.capture_time)
        self._last_obs = obs.frame_key
        if p.measured is not None:
            self.rcm_error_max = max(self.rcm_error_max, p.measured.lens.rcm_error)
        if p.state is State.FAULT:
            self._fault = True
        if self._fault and p.qd is not None and np.any(p.qd != 0):
            self.nonzero_after_fault += 1

    def event(self, e) -> None:
        self.events.append(e)
        if e.target is State.DISABLED and e.source is State.FAULT:
            self._fault = False


class TwinScore:
    """The digital twin's truth: are the scenario's tips inside R, and how far is their centre? (px)

    Scored every period from the measured lens, as the simulator scores a run.
    """

    def __init__(self, stats: LiveStats, scenario, camera, R_px: float, t_zero: float = 0.0) -> None:
        self.stats, self.camera, self.R_px, self.t_zero = stats, camera, R_px, t_zero
        self.tips = InstrumentTips(scenario.instruments)

    def period(self, p: Period) -> None:
        if p.measured is None:
            return
        T = p.measured.lens.base_T_cam
        cam_p = (self.tips.at(p.t - self.t_zero) - T[:3, 3]) @ T[:3, :3]
        uv = self.camera.project(cam_p)
        if not np.all(np.isfinite(uv)):
            return
        d = np.hypot(uv[:, 0] - self.camera.u0, uv[:, 1] - self.camera.v0)
        s = self.stats
        s.scored += 1
        s.inside_R += int(np.all(d <= self.R_px))
        c = uv.mean(axis=0)
        s.pixel_error_px.append(float(np.hypot(c[0] - self.camera.u0, c[1] - self.camera.v0)))

    def event(self, e) -> None:
        pass


class RunLogPeriods:
    """The run log (:class:`~scopepilot.runtime.log.RunLog`) as the loop's logger."""

    def __init__(self, log, params, camera) -> None:
        self.log, self.params, self.camera = log, params, camera

    def frame(self, t, bgr) -> None:
        self.log.frame(t, bgr)

    def period(self, p: Period) -> None:
        from scopepilot.runtime.log import PeriodTimings

        late = p.t - p.deadline if p.deadline is not None else None
        c2c = p.t + p.compute_s - p.observation.capture_time if p.observation.count else None
        self.log.period(p.t, observation=p.controller_input, measured=p.measured, memory=p.memory,
                        command=p.command, plan=p.plan, params=self.params, camera=self.camera, mode=p.mode,
                        t_capture_s=p.observation.capture_time if math.isfinite(p.observation.capture_time) else None,
                        timings=PeriodTimings(capture_to_command_s=c2c, period_error_s=late, compute_s=p.compute_s))

    def event(self, e) -> None:
        self.log.event(e.time, e.source, e.target, e.cause, e.also)


class Loggers:
    """Several loggers as one."""

    def __init__(self, *loggers) -> None:
        self.loggers = [lg for lg in loggers if lg is not None]
        self._framed = [lg for lg in self.loggers if hasattr(lg, "frame")]
        if not self._framed:
            self.frame = None  # the loop then copies no frame

    def frame(self, t, bgr) -> None:
        for lg in self._framed:
            lg.frame(t, bgr)

    def period(self, p) -> None:
        for lg in self.loggers:
            lg.period(p)

    def event(self, e) -> None:
        for lg in self.loggers:
            lg.event(e)


# ------------------------------------------------------------------ the run
@dataclass
class LiveSummary:
    """What a live run did (s, ms, px; ``rcm_error_max_mm``: the largest measured RCM error).

    ``as_json()`` for ``--summary``.
    """

    setup: str
    t_start: float
    duration_s: float
    control_rate_hz: float
    periods: int
    skipped_periods: int
    period_error_p50_ms: float
    period_error_p99_ms: float
    period_error_max_ms: float
    compute_p99_ms: float
    results: int
    camera_rate_hz: float
    frames_captured: int
    frames_dropped: int
    capture_to_command_p50_ms: float
    capture_to_command_p99_ms: float
    tracking_fraction: float
    inside_R_fraction: float
    pixel_error_mean_px: float
    final_state: str
    events: list
    motion_after_fault: int
    rcm_error_max_mm: float = math.nan
    scheduler: str = "normal"
    status: str = "ok"
    error: str | None = None

    def as_json(self) -> dict:
        out = dict(self.__dict__)
        out["events"] = [{"t": e.time, "from": e.source.value, "to": e.target.value, "cause": e.cause.value}
                         for e in self.events]
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def _pct(values, q) -> float:
    return 1e3 * float(np.percentile(values, q)) if len(values) else math.nan


class LiveRun:
    """One ``scopepilot run`` (see the module docstring).

    Parameters
    ----------
    loaded : LoadedSetup
    log_path : path, optional
        The MCAP log (default the setup's ``log.path``; none without either).
    frame_rate_hz : float, optional
        Frames kept in the log per second (default the setup's).
    console_port : int, optional
        Serve the operator console on 127.0.0.1 at this port (0: a free one) for the run's
        life (:mod:`scopepilot.runtime.console`); its heartbeat is the ``console`` enable source.
    keys : EvdevKeyReader, optional
        The pedal; default the setup's ``operator.device`` when it names one.
    threads : int
        ONNX Runtime threads of the perception process.
    clock : callable
        The monotonic clock of everything (s).
    """

    def __init__(self, loaded: LoadedSetup, *, log_path=None, frame_rate_hz: float | None = None,
                 console_port: int | None = None, keys=None, threads: int = 1,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.loaded = loaded
        self.clock = clock
        s = loaded.setup
        self.setup = s
        self.camera = loaded.camera
        self.robot = get_robot(s.backend.robot)
        # a real arm (UR, myCobot) starts where it stands: its measured joints are checked once connected (run)
        self.q0 = None if s.backend.kind in ("ur", "mycobot") else initial_joints(s, self.robot)
        self.log_path = log_path if log_path is not None else loaded.log_path
        self.frame_rate_hz = frame_rate_hz if frame_rate_hz is not None else (s.log.frame_rate_hz if s.log else None)
        self.operator_input = OperatorInput(s.operator)
        self.console_port = console_port
        self.console = None
        self.server = None
        self.keys = keys
        self.threads = threads
        self.stats = LiveStats()
        self.process: PerceptionProcess | None = None
        self.loop: ControlLoop | None = None
        self.scheduler = "normal"  # the control thread's, in words (scopepilot.runtime.realtime)

    def _spec(self, t_zero: float) -> PerceptionSpec:
        cam = self.setup.camera
        return PerceptionSpec(kind=cam.kind, source=self.loaded.source, camera=self.camera, fps=cam.fps,
                              perception=cam.perception, model=cam.model, tracks=dict(cam.tracks),
                              scenario=self.loaded.scenario, t_zero=t_zero, threads=self.threads,
                              realtime_priority=cam.realtime_priority,
                              start_at_time_zero=cam.kind in ("video", "images"))

    def _operator(self):
        s = self.setup
        if s.operator.auto_enable:
            return AutoOperator(reenable=True)
        if self.keys is None and s.operator.device is not None:
            from scopepilot.runtime.evdev_keys import open_evdev_keys

            self.keys = open_evdev_keys(s.operator.device)
        return OperatorPanel(self.operator_input, keys=self.keys, console=self.console)

    def _start_console(self) -> None:
        from scopepilot.runtime.console import ConsoleBridge, ConsoleServer

        # the page's heartbeat beats the loop's own console source, so the EnableSet sees it
        self.console = ConsoleBridge(enable=self.operator_input.console, clock=self.clock)
        self.server = ConsoleServer(self.console, port=self.console_port)
        self.server.start()

    def run(self, duration_s: float | None = None, should_stop: Callable[[], bool] = lambda: False,
            on_period: Callable[[Period], None] | None = None,
            on_start: Callable[[], None] | None = None) -> LiveSummary:
        """Run until ``duration_s`` (s) or ``should_stop()``; Ctrl-C propagates after the arm is stopped.

        ``on_start()`` is called once everything is up, just before the first period;
        ``on_period(period)`` after each period.
        """
        s = self.setup
        backend = open_backend(s.backend, self.robot, self.q0, clock=self.clock)
        if self.q0 is None:
            try:
                check_start(s, backend.model, backend.read_joints(), f"{self.loaded.path}: backend (the arm at "
                            f"{s.backend.host})")
            except Exception:
                _close(backend)
                raise
        arm = SafeArm(backend, s.trocar.geometry(), s.limits, tissue=s.tissue, cavity=s.cavity, clock=self.clock)
        log = None
        status, error, paced = "ok", None, None
        heap = contextlib.ExitStack()
        try:
            if self.console_port is not None:
                self._start_console()
            self.process = PerceptionProcess(self._spec(self.clock())).start()
            twin = s.camera.is_twin
            source = ProcessSource(self.process, self.camera, s.controller.tracking.weighting,
                                   images=self.frame_rate_hz is not None or self.console is not None,
                                   pose_sink=self.process.set_pose if twin else None,
                                   ego_motion_depth=s.camera.ego_depth)
            loggers = [self.stats]
            if twin:
                score = TwinScore(self.stats, self.loaded.scenario, self.camera, s.controller.tracking.profile.R_px)
                loggers.append(score)
            if self.log_path is not None:
                from scopepilot.runtime.log import RunLog

                log = RunLog(self.log_path, frame_rate_hz=self.frame_rate_hz)
                loggers.append(RunLogPeriods(log, s.controller, self.camera))
            if self.console is not None:
                loggers.append(_ConsolePublisher(self.console))
            supervisor = Supervisor(s.supervisor, self.clock())
            self.loop = ControlLoop(source, Controller(s.controller, self.camera), arm, supervisor, s.control.dt,
                                    psi_ref=s.psi_ref, operator=self._operator(), logger=Loggers(*loggers),
                                    jog_speed=s.control.jog_speed, watchdog_s=s.control.watchdog_s)
            _warm_up(arm, self.loop)
            heap.enter_context(frozen_heap())  # no full collection walks the set-up's objects mid-run
            if on_start is not None:
                on_start()
            t_zero = self.clock()  # the twin's scenario starts with the loop
            self.process.set_time_zero(t_zero)  # the twin's instruments start, a clip starts playing
            if twin:
                score.t_zero = t_zero
            paced = PacedRun()  # filled as the loop runs: an interrupted run keeps its figures
            with realtime_thread(s.control.realtime_priority) as self.scheduler:
                run_paced(self.loop, duration_s, clock=self.clock, should_stop=should_stop, on_period=on_period,
                          stats=paced)
        except KeyboardInterrupt:
            status, error = "interrupted", "Ctrl-C or SIGTERM"
            raise
        except Exception as exc:
            status, error = "failed", f"{type(exc).__name__}: {exc}"
            raise
        finally:
            heap.close()
            if self.loop is not None:
                self.loop.stop()  # the arm first
            else:
                try:
                    backend.stop()
                except Exception:  # noqa: BLE001
                    pass
            last = self.process.last if self.process is not None else None
            if self.process is not None:
                self.process.stop()
            if log is not None:
                log.close()
            if self.server is not None:
                self.server.stop()
            _close(backend)
            self.summary = self._summary(paced, last, status, error)
        return self.summary

    def _summary(self, paced, last, status, error) -> LiveSummary:
        st = self.stats
        dur = (st.t_end - st.t_start) if st.t_start is not None else 0.0
        lateness = paced.lateness_s if paced is not None else []
        results = last.seq + 1 if last is not None else 0
        state = self.loop.supervisor.state.state.value if self.loop is not None else State.DISABLED.value
        return LiveSummary(
            setup=str(self.loaded.path), t_start=st.t_start if st.t_start is not None else math.nan, duration_s=dur, control_rate_hz=float(self.setup.control.rate_hz),
            periods=st.periods, skipped_periods=paced.skipped if paced is not None else 0,
            period_error_p50_ms=_pct(lateness, 50), period_error_p99_ms=_pct(lateness, 99),
            period_error_max_ms=1e3 * max(lateness) if lateness else math.nan,
            compute_p99_ms=_pct(st.compute_s, 99), results=results,
            camera_rate_hz=results / dur if dur > 0 else math.nan,
            frames_captured=last.frames_captured if last is not None else 0,
            frames_dropped=last.frames_dropped if last is not None else 0,
            capture_to_command_p50_ms=_pct(st.capture_to_command_s, 50),
            capture_to_command_p99_ms=_pct(st.capture_to_command_s, 99),
            tracking_fraction=st.tracking / st.periods if st.periods else math.nan,
            inside_R_fraction=st.inside_R / st.scored if st.scored else math.nan,
            pixel_error_mean_px=float(np.mean(st.pixel_error_px)) if st.pixel_error_px else math.nan,
            final_state=state, events=list(st.events), motion_after_fault=st.nonzero_after_fault,
            rcm_error_max_mm=1e3 * st.rcm_error_max if st.periods else math.nan, scheduler=self.scheduler,
            status=status, error=error)


def _close(backend) -> None:
    """Disconnect a real arm's driver (its ``close``, where it has one); a failure to close is not the run's."""
    close = getattr(backend, "close", None)
    if close is not None:
        try:
            close()
        except Exception:  # noqa: BLE001
            pass


def _warm_up(arm: SafeArm, loop: ControlLoop) -> None:
    """One plan and one controller step on throw-away copies before the paced loop starts: numba
    loads the kinematics' compiled code on first use (tens of ms), which must not be the first period."""
    from scopepilot.robot.safe_arm import SafeArm as _SafeArm

    shadow = SimulatedRobot(arm.backend.model, arm.backend.read_state().q)
    twin = _SafeArm(shadow, arm.geometry, arm.safety.limits, tissue=arm.safety.tissue, cavity=arm.cavity)
    m = twin.measure_state(loop.psi_ref)
    c = loop.controller
    from scopepilot.runtime.sources import NO_TIPS

    cmd = c.law(NO_TIPS, m.scope, c.memory, c.camera, c.params)
    twin.execute_command(m, cmd, loop.dt)


class _ConsolePublisher:
    """The console's view of the loop: the decision and a few figures at 20 Hz, each new frame."""

    def __init__(self, bridge, every_s: float = 0.05) -> None:
        self.bridge, self.every_s = bridge, every_s
        self._next = -math.inf

    def frame(self, t, bgr) -> None:
        self.bridge.publish_frame(bgr, t)

    def period(self, p: Period) -> None:
        if p.t < self._next:
            return
        self._next = p.t + self.every_s
        from scopepilot.runtime.console import ConsoleMetrics

        m = p.measured
        fused = p.observation.fused_uv
        cam = p.observation.camera
        err = float(np.hypot(*(fused - (cam.u0, cam.v0)))) if cam is not None and p.observation.count else None
        self.bridge.publish(p.t, p.decision, ConsoleMetrics(
            tips_seen=p.observation.detected, pixel_error_px=err,
            insertion_m=m.scope.insertion if m is not None else None,
            period_ms=1e3 * p.compute_s))

    def event(self, e) -> None:
        pass


__all__ = ["OperatorPanel", "LiveStats", "TwinScore", "RunLogPeriods", "Loggers", "LiveSummary", "LiveRun"]

"""The one control loop: every source, every controller, every arm (``simulate``, ``simulate --vision``, ``track``, ``run``).

One period of :meth:`ControlLoop.step`, at time ``now`` (s, one monotonic clock for all)::

    m        = arm.measure_state(psi_ref)                 # one backend sample → joints, lens, ScopeState
    obs      = source.observe(now, m)                     # the newest observation (built once per frame)
    decision = supervisor.update(inputs(now, obs, m), now)  # what may move: none / hold / track / jog
    cmd      = controller(obs.tips if track else NO_TIPS, m.scope)   # every period, with or without tips
    plan     = arm.execute_command(m, cmd, dt)            # safety layer → joint velocity (none: zero)
    logger.period(Period(...))                            # and one event per transition

The arm is measured *before* the source is asked, because the simulated sources (the
truth, the rendered view, the digital twin) look from the measured lens. The controller
runs in every period that may move: in TRACKING on the tips, in ENABLED and HOLDING on no
tip, so that the Theorem 2 depth band, AEHR's insertion safety and the roll still act when
the tips are lost, and a lens that left the cavity is brought back. Mode ``none``
(DISABLED, FAULT) sends zero joint velocity and nothing else; MANUAL sends nothing at all
(the operator moves the arm by hand). A backend that raises is reported to the supervisor
as ``error`` in the period it raised in (reading) or the next one (sending), and the arm
is stopped at once.

The logger and the operator are small protocols (:class:`PeriodLogger`,
:class:`OperatorPort`), both optional: without an operator the loop runs as a simulation
does, consent given (:class:`AutoOperator`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Callable, Protocol

import numpy as np

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.control.depth import LOOP_WIDENING, next_zoom_mode, widen_speed
from scopepilot.control.registry import control_law
from scopepilot.control.state import ControllerMemory, LensCommand, ScopeState, TipObservation
from scopepilot.robot.backend import ArmState, ConnectionLost
from scopepilot.robot.rcm import LensState
from scopepilot.robot.safe_arm import ArmMeasurement, RcmViolation
from scopepilot.robot.safety import MotionPlan
from scopepilot.runtime.jog import JOG_DIRECTIONS
from scopepilot.runtime.sources import CAVITY_TOLERANCE_M, NO_TIPS, Observation, ObservationSource
from scopepilot.runtime.states import Cause, MotionMode, State
from scopepilot.runtime.supervisor import Decision, Event, Supervisor, SupervisorState
from scopepilot.runtime.supervisor_inputs import BackendStatus, OperatorCommands, SupervisorInputs


# ------------------------------------------------------------------ the controller
class Controller:
    """A control law with its parameters and camera, and the memory it carries between periods.

    Parameters
    ----------
    params : controller parameters
        ``SpaceVectorControllerParams``, ``AehrParams`` or ``IbvsParams``; their ``kind``
        picks the law.
    camera : PinholeCamera
        Intrinsics (px).
    law : callable, optional
        ``law(tips, scope, memory, camera, params) → LensCommand``; default the law of ``params.kind``.
    widen : ZoomParams or None, optional
        **[R]** Widening for a law that has none of its own (IBVS): when a tip's distance
        from the image centre passes ``out_start·R`` the lens retracts within the world's
        cavity band ``[L_1, λ·r]`` at ``speed`` (the widening wins on the axial axis, the
        law keeps its lateral part), until every tip is back inside ``out_stop·R``; it
        advances again, back to the insertion it began widening from (never further: a
        centring law has no zoom-in of its own to undo), once every tip is inside
        ``in_start·r``. A lens found below ``L_1`` advances at ``speed``, as a depth law
        would bring it back into the cavity. Default
        :data:`~scopepilot.control.depth.LOOP_WIDENING` for the laws without widening
        (space-vector and AEHR widen themselves), ``None`` for none. It acts only when the
        scope state carries the cavity.
    """

    #: the laws that widen the view themselves
    WIDENING_LAWS = ("space-vector", "aehr")

    def __init__(self, params, camera: PinholeCamera, law: Callable | None = None, widen="default") -> None:
        self.params = params
        self.camera = camera
        self.law = law if law is not None else control_law(params.kind)
        self.memory = ControllerMemory()
        if isinstance(widen, str):
            widen = None if params.kind in self.WIDENING_LAWS else LOOP_WIDENING
        self.widen = widen

    def __call__(self, tips: TipObservation, scope: ScopeState) -> LensCommand:
        """One step of the law; its memory (zoom mode, focus search) is kept for the next."""
        command = self.law(tips, scope, self.memory, self.camera, self.params)
        if self.widen is not None and scope.cavity_L1 is not None:
            command = self._widened(command, tips, scope)
        self.memory = command.memory
        return command

    def _widened(self, command: LensCommand, tips: TipObservation, scope: ScopeState) -> LensCommand:
        """The law's command with the loop's widening on the axial axis (see the class docstring)."""
        cam = self.camera
        mode = "hold"
        if tips.count:
            reach = float(np.max(np.hypot(tips.uv[:, 0] - cam.u0, tips.uv[:, 1] - cam.v0)))
            nearest = float(tips.cam_p[:, 2].min()) if tips.cam_p is not None else math.inf
            profile = self.params.tracking.profile
            mode = next_zoom_mode(self.memory.zoom, reach, reach, nearest, profile.r_px, profile.R_px, self.widen)
        l = scope.insertion
        origin = self.memory.widened_from
        if mode == "out" and origin is None:
            origin = l  # where the widening began: the advance comes back to it
        elif mode == "in" and (origin is None or l >= origin - 1e-4):
            mode, origin = "hold", None  # back where it began (or never widened): nothing to undo
        memory = command.memory
        if memory.zoom != mode or memory.widened_from != origin:
            memory = replace(memory, zoom=mode, widened_from=origin)
        lo = scope.cavity_L1
        hi = scope.band_ratio * scope.tissue_distance if scope.band_ratio is not None else math.inf
        if mode == "in":
            hi = min(hi, origin)
        if l < lo - CAVITY_TOLERANCE_M:  # outside the cavity (a scope inserted by hand): back in, as a depth law would
            w = self.widen.speed
            memory = replace(memory, zoom="hold", widened_from=None)
        else:
            w = widen_speed(mode, l, lo, hi, self.widen)
        if w == 0.0:
            return command if memory is command.memory else replace(command, memory=memory)
        z = scope.z_eef
        along = float(command.p_cam_dot @ z)
        axial = w if (w * along <= 0.0 or abs(w) > abs(along)) else along  # the widening wins on the axial axis
        return replace(command, p_cam_dot=command.p_cam_dot + (axial - along) * z, axial_speed=axial, memory=memory)


# ------------------------------------------------------------------ the two optional protocols
class OperatorPort(Protocol):
    """Where the operator's consent and commands come from (pedal, console, or a simulation's stand-in)."""

    def poll(self, now: float, state: State) -> tuple[bool, OperatorCommands]:
        """``(every required enable source active at now, the command edges that arrived since the last poll)``."""
        ...


class PeriodLogger(Protocol):
    """Where each period goes (a run log, the console, a simulator's time series).

    ``frame(t, bgr)`` is optional: when present, it gets each new frame of a source that shares them.
    """

    def period(self, period: "Period") -> None:
        """One control period (:class:`Period`)."""
        ...

    def event(self, event: Event) -> None:
        """One supervisor transition, with its cause."""
        ...


class AutoOperator:
    """The operator of a run that has none (``simulate``, ``track``): consent is given.

    Parameters
    ----------
    reenable : bool
        Press *enable* whenever the supervisor is DISABLED (after a long loss of the tips),
        as an attentive operator would; never a *reset*: a FAULT ends the motion.
    """

    def __init__(self, reenable: bool = True) -> None:
        self.reenable = reenable

    def poll(self, now: float, state: State) -> tuple[bool, OperatorCommands]:
        if self.reenable and state is State.DISABLED:
            return True, _ENABLE
        return True, _NO_COMMAND


_ENABLE = OperatorCommands(enable=True)
_NO_COMMAND = OperatorCommands()


def consent_given(now: float) -> SupervisorState:
    """The supervisor of a run whose operator enabled tracking at ``now`` (s): ENABLED, armed.

    It tracks from the first period that has tips (row ``tips_found``), as a simulation
    starts; ENABLED never times out on lost tips.
    """
    return SupervisorState(State.ENABLED, since=now, cause=Cause.ENABLE, tracking_armed=True)


# ------------------------------------------------------------------ one period, as logged
@dataclass(frozen=True, eq=False)
class Period:
    """What one control period saw, decided and did.

    Attributes
    ----------
    index : int
        Periods before this one.
    t : float
        Its time (s, the loop's clock).
    observation : Observation
        The newest observation (the same object while no newer frame came).
    measured : ArmMeasurement or None
        The arm at the start of the period; ``None`` when it could not be read.
    inputs : SupervisorInputs
        What the supervisor weighed (a log of these replays every decision).
    decision : Decision
        The supervisor's state, motion mode, events and jog.
    command : LensCommand or None
        The controller's output (``None`` in mode ``none``).
    plan : MotionPlan or None
        What the safety layer let the arm do; zero velocity in mode ``none``.
    qd : (6,) ndarray or None
        The joint velocity sent (rad/s); ``None`` when nothing was sent.
    error : str or None
        A backend failure of this period (reading, sending, the watchdog kick).
    controller_input : TipObservation or None
        What the controller was given: the observation's tips in ``track``, no tip in
        ``hold`` and ``jog``; ``None`` when it did not run (mode ``none``).
    memory : ControllerMemory or None
        The memory passed *into* the controller (a replay checks it).
    deadline : float or None
        When the period was due (s), for a paced run; its start minus this is the period error.
    compute_s : float
        From the start of the period to the command sent (s, wall clock).
    """

    index: int
    t: float
    observation: Observation
    measured: ArmMeasurement | None
    inputs: SupervisorInputs
    decision: Decision
    command: LensCommand | None
    plan: MotionPlan | None
    qd: np.ndarray | None
    error: str | None = None
    controller_input: TipObservation | None = None
    memory: ControllerMemory | None = None
    deadline: float | None = None
    compute_s: float = 0.0

    @property
    def mode(self) -> MotionMode:
        return self.decision.mode

    @property
    def state(self) -> State:
        return self.decision.state.state


@lru_cache(maxsize=64)
def _status(connected: bool, protective: bool, emergency: bool, program: bool, error: bool) -> BackendStatus:
    # 32 combinations: built once each instead of once per period
    return BackendStatus(connected=connected, protective_stop=protective, emergency_stop=emergency,
                         program_running=program, error=error)


def _reraise_interrupt(exc: Exception) -> None:
    """Ctrl-C or SIGTERM that lands inside compiled code (numba's kinematics) comes back as a
    ``SystemError`` caused by the :class:`KeyboardInterrupt`: that is the operator's interrupt,
    not a backend fault, and must end the run as one (marked interrupted), not as a FAULT."""
    if isinstance(exc.__cause__, KeyboardInterrupt):
        raise exc.__cause__


def _idle_plan(q: np.ndarray) -> MotionPlan:
    """The plan of a period that moves nothing."""
    return MotionPlan(q_target=q, qd=np.zeros(6), fraction=0.0, cause=None, insertion_limited=False,
                      speed_limited=False, unreachable=False)


# ------------------------------------------------------------------ the loop
class ControlLoop:
    """The single control loop (see the module docstring).

    Parameters
    ----------
    source : ObservationSource
        Geometric truth, rendered-and-perceived, recorded video, a live camera.
    controller : Controller
        The law and its parameters.
    arm : SafeArm or OpenLoopArm
        The backend behind the safety layer (``measure_state``, ``execute_command``,
        ``backend``), or the open-loop stand-in of ``track``.
    supervisor : Supervisor
        The safety supervisor (thresholds and state).
    dt : float
        Control period (s): 0.002 on a UR e-Series (500 Hz), 0.008 on a CB3 (125 Hz).
    psi_ref : float
        Roll reference ψ_ref (rad).
    operator : OperatorPort, optional
        Consent and commands; default :class:`AutoOperator` (a simulation's).
    logger : PeriodLogger, optional
        Gets every period and every transition.
    jog_speed : float
        Lens speed of a jog (m/s).
    watchdog_s : float, optional
        Arm the backend's watchdog with this timeout (s) at the first period and kick it
        every period; a loop that overran it reports ``watchdog_missed``.
    """

    def __init__(self, source: ObservationSource, controller: Controller, arm, supervisor: Supervisor, dt: float, *,
                 psi_ref: float = 0.0, operator: OperatorPort | None = None, logger: PeriodLogger | None = None,
                 jog_speed: float = 0.01, watchdog_s: float | None = None) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        self.source = source
        self.controller = controller
        self.arm = arm
        self.backend = arm.backend
        self.supervisor = supervisor
        self.dt = float(dt)
        self.psi_ref = float(psi_ref)
        self.operator = operator if operator is not None else AutoOperator()
        self.logger = logger
        self.jog_speed = float(jog_speed)
        self.watchdog_s = watchdog_s
        self.index = 0
        self._frame_logger = getattr(logger, "frame", None)
        self._tips_time = -math.inf  # capture time of the last frame with a tip found (s)
        self._flags = (True, False, False, True)  # the last status read: connected, stops, program
        self._error: str | None = None  # a failure after this period's decision, reported in the next
        self._last_step: float | None = None
        self._moving = False  # a motion command is being held by the arm
        self._last_frame = None

    # -------------------------------------------------------------- one period
    def step(self, now: float, deadline: float | None = None) -> Period:
        """Run one control period at ``now`` (s; ``deadline``: when it was due); see the module docstring."""
        w0 = time.perf_counter()
        measured, status, rcm_alarm, error = self._measure()
        obs = self.source.observe(now, measured)
        if obs.detected and obs.capture_time > self._tips_time:
            self._tips_time = obs.capture_time
        enabled, commands = self.operator.poll(now, self.supervisor.state.state)
        if commands.reset and self.supervisor.state.state is State.FAULT and self._recover(status):
            measured, status, rcm_alarm, again = self._measure()  # the reset then sees the arm as it now is
            error = again or error
        inputs = SupervisorInputs(enabled=enabled, frame_age_s=now - obs.capture_time,
                                  tips_age_s=now - self._tips_time, perception_error=obs.error is not None,
                                  backend=status, watchdog_missed=self._watchdog_missed(now),
                                  rcm_alarm=rcm_alarm, commands=commands)
        decision = self.supervisor.update(inputs, now)
        mode = decision.mode if measured is not None else MotionMode.NONE
        memory = self.controller.memory
        tips = None if mode is MotionMode.NONE else obs.tips if mode is MotionMode.TRACK else NO_TIPS
        command = self._command(mode, decision, tips, measured)
        plan, qd = self._execute(mode, decision.state.state, measured, command)
        compute_s = time.perf_counter() - w0
        self._kick(now)
        period = Period(self.index, now, obs, measured, inputs, decision, command, plan, qd, error or self._error,
                        tips, memory if tips is not None else None, deadline, compute_s)
        self._log(period)
        self.index += 1
        return period

    def _measure(self):
        """One backend sample: (measurement or None, BackendStatus, rcm_alarm, error text)."""
        error, self._error = self._error, None  # a send or kick that failed last period is reported now
        rcm_alarm = False
        connected = None
        try:
            measured = self.arm.measure_state(self.psi_ref)
            s = measured.state
            self._flags = (s.connected, s.protective_stop, s.emergency_stop, s.program_running)
        except RcmViolation as exc:  # SafeArm stopped the arm already; the alarm, not a backend error
            self._moving = False
            return None, _status(*self._flags, error is not None), True, error or str(exc)
        except Exception as exc:  # noqa: BLE001  a backend that raises is a fault, whatever it raised
            _reraise_interrupt(exc)
            measured, error = None, f"{type(exc).__name__}: {exc}"
            if isinstance(exc, ConnectionLost):
                connected = False
        flags = self._flags if connected is None else (False, *self._flags[1:])
        return measured, _status(*flags, error is not None), rcm_alarm, error

    def _recover(self, status: BackendStatus) -> bool:
        """An operator's reset of a FAULT that the arm itself holds first asks the arm to recover.

        The backend's ``recover()`` (a UR: wait out the protective stop, unlock it through the
        dashboard, re-upload the script, re-arm the watchdog; a myCobot: reopen the link, clear
        a collision) is called only from here, so recovery is always operator-initiated. It
        blocks the loop (seconds; the periods it spans are skipped, the arm stands still in
        FAULT). It raises for an e-stop, which software never clears: its message is reported
        and the FAULT stays. True when the arm was recovered.
        """
        recover = getattr(self.backend, "recover", None)
        held_by_arm = (not status.connected or status.protective_stop or status.emergency_stop
                       or not status.program_running or bool(getattr(self.backend, "watchdog_expired", False)))
        if recover is None or not held_by_arm:
            return False
        try:
            recover()
        except Exception as exc:  # noqa: BLE001  the FAULT stays; the operator reads why
            _reraise_interrupt(exc)
            self._error = f"recovery refused: {type(exc).__name__}: {exc}"
            return False
        self._last_step = None  # the pause was the operator's, not a missed watchdog kick
        return True

    def _watchdog_missed(self, now: float) -> bool:
        if self.watchdog_s is None:
            return False
        overran = self._last_step is not None and now - self._last_step > self.watchdog_s
        return overran or bool(getattr(self.backend, "watchdog_expired", False))

    def _command(self, mode: MotionMode, decision: Decision, tips: TipObservation | None,
                 measured: ArmMeasurement | None) -> LensCommand | None:
        """The controller's command for the mode: tracking only in ``track`` (``tips`` are then the
        observation's, else none), the law's depth, safety and roll terms in every mode that
        moves, the jog added in ``jog``."""
        if tips is None:
            return None
        command = self.controller(tips, measured.scope)
        if mode is MotionMode.JOG:
            v_cam = self.jog_speed * np.asarray(JOG_DIRECTIONS[decision.jog], dtype=float)
            command = replace(command, p_cam_dot=command.p_cam_dot + measured.scope.base_R_cam @ v_cam,
                              v_track_cam=v_cam)
        return command

    def _execute(self, mode: MotionMode, state: State, measured: ArmMeasurement | None,
                 command: LensCommand | None) -> tuple[MotionPlan | None, np.ndarray | None]:
        if mode is MotionMode.NONE:
            if self._moving:  # leaving motion: the arm must not keep the last velocity it holds
                self._moving = False
                self._call(self.backend.stop)
            if measured is None or state is State.MANUAL or not measured.state.can_move:
                return (None if measured is None else _idle_plan(measured.q)), None
            qd = np.zeros(6)
            if not self._call(self.backend.send_joint_velocity, qd, self.dt):
                return _idle_plan(measured.q), None
            return _idle_plan(measured.q), qd
        try:
            plan = self.arm.execute_command(measured, command, self.dt)
        except Exception as exc:  # noqa: BLE001  planned or sent, it failed: stop now, fault next period
            _reraise_interrupt(exc)
            self._error = f"{type(exc).__name__}: {exc}"
            self._call(self.backend.stop)
            self._moving = False
            return _idle_plan(measured.q), None
        self._moving = True
        return plan, plan.qd

    def _call(self, fn, *args) -> bool:
        """Call a backend member; a failure is kept for the next period's status (never raised here)."""
        try:
            fn(*args)
            return True
        except Exception as exc:  # noqa: BLE001
            _reraise_interrupt(exc)
            self._error = self._error or f"{type(exc).__name__}: {exc}"
            return False

    def _kick(self, now: float) -> None:
        if self.watchdog_s is not None:
            if self._last_step is None:
                self._call(self.backend.arm_watchdog, self.watchdog_s)
            else:
                self._call(self.backend.kick)
        self._last_step = now

    def _log(self, period: Period) -> None:
        if self.logger is None:
            return
        obs = period.observation
        if self._frame_logger is not None and obs.frame_key != self._last_frame and obs.image is not None:
            self._frame_logger(obs.capture_time, obs.image)
        self._last_frame = obs.frame_key
        self.logger.period(period)
        for event in period.decision.events:
            self.logger.event(event)

    # -------------------------------------------------------------- stopping
    def stop(self) -> None:
        """Bring the arm to rest now (Ctrl-C, SIGTERM, the end of a run); a failure is only recorded."""
        self._moving = False
        self._call(self.backend.stop)


# ------------------------------------------------------------------ at the control rate
@dataclass
class PacedRun:
    """How a paced run kept its rate (s)."""

    periods: int = 0
    #: start of each period minus its deadline (s): the period error
    lateness_s: list[float] = field(default_factory=list)
    #: periods skipped because the loop fell more than one period behind
    skipped: int = 0

    def percentile_ms(self, q: float) -> float:
        return 1e3 * float(np.percentile(self.lateness_s, q)) if self.lateness_s else math.nan


def run_paced(loop: ControlLoop, duration_s: float | None = None, *, clock: Callable[[], float] = time.monotonic,
              sleep: Callable[[float], None] = time.sleep, should_stop: Callable[[], bool] = lambda: False,
              on_period: Callable[[Period], None] | None = None, stats: PacedRun | None = None) -> PacedRun:
    """Run ``loop`` at its rate on a monotonic clock until ``duration_s`` (s) or ``should_stop()``.

    Each period starts at its deadline ``t_0 + k·dt``: the loop sleeps until then, so a
    period that took longer than usual does not shift the ones after it. A loop more than
    one period late skips the deadlines it missed (counted) instead of running them back to
    back. ``now`` is the clock's own reading, the clock the perception process stamps
    frames with. ``stats``, when given, is filled as the loop runs, so the caller keeps the
    figures of a run that an exception or Ctrl-C ended.
    """
    dt = loop.dt
    stats = PacedRun() if stats is None else stats
    t0 = clock()
    k = 0
    while not should_stop():
        deadline = t0 + k * dt
        now = clock()
        if now < deadline:
            sleep(deadline - now)
            now = clock()
        if duration_s is not None and now - t0 >= duration_s:
            break
        stats.lateness_s.append(now - deadline)
        period = loop.step(now, deadline)
        stats.periods += 1
        if on_period is not None:
            on_period(period)
        k += 1
        behind = math.floor((clock() - t0) / dt)
        if behind > k:  # more than a period late: skip the deadlines missed
            stats.skipped += behind - k
            k = behind
    return stats


# ------------------------------------------------------------------ track's arm: none
class OpenLoopArm:
    """The arm ``track`` has not got: a fixed scope state; commands are computed and logged, not executed.

    Parameters
    ----------
    insertion : float
        Insertion depth of the lens past the RCM (m).
    tissue_distance : float
        RCM to tissue along the shaft, ``r(θ, φ)`` (m); ``inf`` for none.
    psi : float
        Roll of the scope (rad).

    Notes
    -----
    The camera frame is the base frame and the shaft its optical axis (a 0° scope), so a
    command's lens velocity reads directly in the camera frame. It is its own backend:
    healthy, connected, every command recorded (``commands``) and never executed.
    """

    model = None

    def __init__(self, insertion: float, tissue_distance: float = math.inf, psi: float = 0.0) -> None:
        if not (math.isfinite(insertion) and insertion > 0):
            raise ValueError(f"insertion must be a positive length (m), got {insertion}")
        if not tissue_distance > insertion:
            raise ValueError(f"tissue_distance ({tissue_distance} m) must exceed the insertion ({insertion} m)")
        self.backend = self
        self.scope = ScopeState(base_R_cam=np.eye(3), z_eef=np.array([0.0, 0.0, 1.0]), insertion=float(insertion),
                                tissue_distance=float(tissue_distance), psi=float(psi), psi_ref=float(psi))
        T = np.eye(4)
        T[2, 3] = insertion
        self.lens = LensState(p_cam=T[:3, 3].copy(), z_eef=self.scope.z_eef, psi=psi, insertion=insertion,
                              rcm_error=0.0, base_T_eef=T, base_T_cam=T)
        self._state = ArmState(q=np.zeros(6), qd=np.zeros(6), timestamp=0.0)
        self.commands = 0

    def measure_state(self, psi_ref: float = 0.0, tissue=None) -> ArmMeasurement:
        scope = self.scope if psi_ref == self.scope.psi_ref else replace(self.scope, psi_ref=psi_ref)
        return ArmMeasurement(q=self._state.q, lens=self.lens, scope=scope, state=self._state)

    def execute_command(self, measured: ArmMeasurement, command: LensCommand | None, dt: float) -> MotionPlan:
        self.commands += 1
        return _idle_plan(measured.q)

    # its own backend: nothing to send, nothing to stop
    def read_state(self) -> ArmState:
        return self._state

    def send_joint_velocity(self, qd: np.ndarray, dt: float) -> None:
        pass

    def stop(self) -> None:
        pass

    def arm_watchdog(self, timeout_s: float | None) -> None:
        pass

    def kick(self) -> None:
        pass


__all__ = ["Controller", "OperatorPort", "PeriodLogger", "AutoOperator", "consent_given", "Period", "ControlLoop",
           "PacedRun", "run_paced", "OpenLoopArm"]

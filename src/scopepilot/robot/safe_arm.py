"""The only path from a controller to a robot backend: measure, plan safely, execute.

One control period, without carrying the arm's internals::

    m    = arm.measure_state(psi_ref)              # joints → lens → the ScopeState a controller takes
    cmd  = law(obs, m.scope, memory, camera, params)
    plan = arm.execute_command(m, cmd, dt)         # safety layer → joint velocity → backend
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from scopepilot.control.state import LensCommand, ScopeState
from scopepilot.robot.backend import ArmState, RobotBackend
from scopepilot.robot.rcm import LensState, RcmGeometry
from scopepilot.robot.safety import MotionPlan, SafetyLayer, SafetyLimits, TissueSurface
from scopepilot.robot.smith_predictor import SmithPredictor


class RcmViolation(RuntimeError):
    """The measured shaft has left the trocar point by more than the alarm distance."""


@dataclass(frozen=True)
class ArmMeasurement:
    """One measurement of the arm: what a controller needs and what :meth:`SafeArm.execute_command` takes back.

    Attributes
    ----------
    q : (6,) ndarray
        Measured joints (rad).
    lens : LensState
        The lens pose, roll, insertion and RCM error derived from ``q`` (base frame, SI).
    scope : ScopeState
        The controllers' view of the same: camera orientation, shaft axis, insertion (m),
        tissue distance along the shaft (m; ``inf`` without a tissue model), roll and ψ_ref (rad).
    state : ArmState
        The backend's sample: joint speeds, the controller's timestamp and its status flags.
    """

    q: np.ndarray
    lens: LensState
    scope: ScopeState
    state: ArmState

    @property
    def tissue_distance(self) -> float:
        """``r(θ, φ)``: RCM to tissue along the shaft (m)."""
        return self.scope.tissue_distance


class SafeArm:
    """A robot backend wrapped by the safety layer.

    Each step reads the joints, derives the lens state from them (so a real robot's
    tracking error and RCM error are fed back), asks the safety layer for a safe joint
    target and sends the matching joint velocity to the backend: :meth:`measure_state`
    then :meth:`execute_command` (or the lower-level :meth:`measure` / :meth:`execute`).

    Parameters
    ----------
    backend : RobotBackend
        Simulated or real arm.
    geometry : RcmGeometry
        Trocar and scope.
    limits : SafetyLimits
        Hard limits.
    tissue : TissueSurface, optional
        Tissue model for the lens clearance, and the default tissue of :meth:`measure_state`.
    cavity : Cavity, optional
        The world's cavity (``L1`` m, ``safety_ratio``): the safety layer's floor and ceiling,
        and carried into every :class:`ScopeState` (``cavity_L1``, ``band_ratio``) so that
        every controller plans with the same band.
    clock : callable
        The loop's monotonic clock (s). When a backend declares a command latency
        (``command_latency_s``, and ``command_acceleration``: its speed ramp, rad/s²), the
        commands in flight are integrated over the time that really passed between them
        (:class:`~scopepilot.robot.smith_predictor.SmithPredictor`), on the controller's
        clock: each sample's timestamp, and the loop's clock since that sample for the
        commands (a controller that falls behind real time moves its joints in its own time).

    Examples
    --------
    >>> import numpy as np
    >>> from scopepilot.robot import RcmGeometry, SafetyLimits, SimulatedRobot, UR3
    >>> ur3 = UR3()
    >>> flange = ur3.fkine(ur3.home)
    >>> geometry = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)  # lens 0.10 m in
    >>> arm = SafeArm(SimulatedRobot(ur3, ur3.home), geometry, SafetyLimits())
    >>> m = arm.measure_state(psi_ref=0.0)
    >>> round(m.scope.insertion, 6), m.scope.tissue_distance
    (0.1, inf)
    >>> plan = arm.execute_command(m, None, 0.002)     # no command: hold still (the roll is kept)
    >>> bool(np.abs(plan.qd).max() < 1e-9), plan.cause
    (True, None)
    """

    def __init__(self, backend: RobotBackend, geometry: RcmGeometry, limits: SafetyLimits,
                 tissue: TissueSurface | None = None, cavity=None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.backend = backend
        self.geometry = geometry
        self.cavity = cavity
        #: the backend's command latency (s): a real controller applies a command a cycle or two after
        #: it arrives, and its sample is older still, so the measured joints lag the commands in flight
        self.latency_s = float(getattr(backend, "command_latency_s", 0.0) or 0.0)
        self.safety = SafetyLayer(backend.model, geometry, limits, tissue, cavity, command_latency_s=self.latency_s)
        self.clock = clock
        self.predictor = (SmithPredictor(self.latency_s, getattr(backend, "command_acceleration", None))
                          if self.latency_s > 0 else None)
        self._sample: tuple[float, np.ndarray | None] = (0.0, None)  # (controller time s, q̇ rad/s) of the last read
        self._offset = 0.0  # the controller's clock minus the loop's, at the last sample (s)
        self._sent = True  # a command followed the last measurement

    def _lens(self, q: np.ndarray) -> LensState:
        lens = self.geometry.lens_state(self.backend.model.fkine(q))
        if lens.rcm_error > self.safety.limits.rcm_alarm:
            self.backend.stop()
            raise RcmViolation(
                f"measured RCM error {lens.rcm_error * 1e3:.2f} mm exceeds the alarm "
                f"{self.safety.limits.rcm_alarm * 1e3:.2f} mm: arm stopped"
            )
        return lens

    def measure(self) -> tuple[np.ndarray, LensState]:
        """Measured joints and the lens state derived from them.

        Raises :class:`RcmViolation` (after stopping the arm) when the measured shaft has
        left the trocar point by more than ``limits.rcm_alarm``.
        """
        q = self.backend.read_joints()
        self._measured(None, None)
        return q, self._lens(q)

    def _measured(self, qd: np.ndarray | None, timestamp: float | None) -> None:
        if self.predictor is None:
            return
        if not self._sent:  # a period without a command (held, stopped, refused): nothing is in flight
            self.predictor.forget()
        self._sent = False
        now = self.clock()
        if timestamp is not None and math.isfinite(timestamp):
            self._offset = timestamp - now
        self._sample = (now + self._offset, qd)

    def _controller_now(self) -> float:
        """The controller's clock now (s), estimated from the last sample and the loop's clock since."""
        return self.clock() + self._offset

    def _predicted(self, q: np.ndarray, lens: LensState) -> tuple[np.ndarray, np.ndarray | None, LensState]:
        """The joints the arm will have when this period's command takes effect (a Smith predictor).

        The measured ``q`` plus the displacement of the commands still in flight, through the
        controller's latency and speed ramp, over the time that really passed: planning from
        the measured joints alone would re-command what is already on its way, overshoot, and
        pump the RCM error up to the alarm. With no latency (the simulated arm) it is ``q``.
        Returned with the joint speeds (rad/s) of that moment (``None`` without a predictor).
        """
        if self.predictor is None:
            return q, None, lens
        t_sample, qd = self._sample
        if not self.predictor.in_flight:
            return q, (np.zeros(6) if qd is None else qd), lens
        q_pred, qd_pred = self.predictor.predict(t_sample, q, qd, self._controller_now() + self.latency_s)
        return q_pred, qd_pred, self.geometry.lens_state(self.backend.model.fkine(q_pred))

    def measure_state(self, psi_ref: float = 0.0, tissue: TissueSurface | None = None) -> ArmMeasurement:
        """Everything one control period needs, from one backend sample.

        Parameters
        ----------
        psi_ref : float
            Roll reference ψ_ref (rad), copied into the :class:`ScopeState`.
        tissue : TissueSurface, optional
            Tissue for ``r(θ, φ)`` (the distance from the RCM along the shaft); default the
            tissue of the safety layer. Without either, ``tissue_distance`` is ``inf``.

        Raises :class:`RcmViolation` (after stopping the arm) as :meth:`measure` does;
        backend errors propagate (:class:`~scopepilot.robot.backend.BackendError`).
        """
        state = self.backend.read_state()
        self._measured(state.qd, state.timestamp)
        q = state.q
        lens = self._lens(q)
        tissue = tissue if tissue is not None else self.safety.tissue
        r_tissue = tissue.distance_along(self.geometry.p_rcm, lens.z_eef) if tissue is not None else math.inf
        scope = ScopeState(base_R_cam=lens.base_T_cam[:3, :3], z_eef=lens.z_eef, insertion=lens.insertion,
                           tissue_distance=r_tissue, psi=lens.psi, psi_ref=psi_ref,
                           cavity_L1=None if self.cavity is None else self.cavity.L1,
                           band_ratio=None if self.cavity is None else self.cavity.safety_ratio)
        return ArmMeasurement(q=q, lens=lens, scope=scope, state=state)

    def execute(self, q: np.ndarray, lens: LensState, p_cam_dot: np.ndarray, dt: float,
                psi_rate: float | None = None, psi_target: float | None = None) -> MotionPlan:
        """Move the lens at ``ṗ_cam`` (base frame, m/s) for one period ``dt`` (s) from the
        measured ``(q, lens)`` of :meth:`measure`.

        The roll follows ``psi_target`` (absolute, rad) when given, else ``psi_rate`` (rad/s),
        else it is kept.
        """
        q, qd_now, lens = self._predicted(q, lens)
        if psi_target is None:
            psi_target = lens.psi + (psi_rate or 0.0) * dt
        plan = self.safety.plan(q, lens, lens.p_cam + np.asarray(p_cam_dot, dtype=float) * dt, psi_target, dt)
        if qd_now is not None and self.predictor.acceleration is not None:  # a ramping controller: what it can do
            plan = self.safety.limit_acceleration(plan, q, lens, qd_now, self.predictor.acceleration, dt)
        t_send = self._controller_now()
        self.backend.send_joint_velocity(plan.qd, dt)
        if self.predictor is not None:
            self.predictor.sent(t_send, plan.qd)
            self._sent = True
        return plan

    def execute_command(self, measured: ArmMeasurement, command: LensCommand | None, dt: float) -> MotionPlan:
        """Execute a controller's :class:`LensCommand` for one period ``dt`` (s) from ``measured``.

        ``command=None`` holds the lens still (zero velocity, roll kept): the safety layer
        still plans the step, so a measured RCM error is still corrected.
        """
        if command is None:
            return self.execute(measured.q, measured.lens, np.zeros(3), dt, psi_rate=0.0)
        return self.execute(measured.q, measured.lens, command.p_cam_dot, dt, psi_target=command.psi_target,
                            psi_rate=command.psi_rate)

    def step(self, p_cam_dot: np.ndarray, dt: float, psi_rate: float | None = None,
             psi_target: float | None = None) -> MotionPlan:
        """:meth:`measure` then :meth:`execute`."""
        q, lens = self.measure()
        return self.execute(q, lens, p_cam_dot, dt, psi_rate=psi_rate, psi_target=psi_target)

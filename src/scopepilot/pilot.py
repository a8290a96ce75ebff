"""The control loop as one Python object: tips in, a safe arm motion out.

:class:`Pilot` holds an arm, the trocar/scope geometry, the camera and a controller, and
each :meth:`Pilot.step` runs one control period, exactly as the simulator's loop does:

1. measure the arm (joints → lens pose, roll, insertion, RCM error → ``ScopeState``);
2. run the controller (``space-vector``, ``aehr`` or ``ibvs``) on the instrument tips;
3. pass its lens command through the safety layer (insertion band, tissue clearance, joint
   position and speed limits, the RCM) and send the joint velocity to the backend;
4. return what happened (:class:`PilotStep`).

The arm is a backend (a real driver or :class:`~scopepilot.robot.simulated.SimulatedRobot`)
or a kinematic model, which is then simulated. Any 6-joint D-H arm works: a
:class:`~scopepilot.robot.dh.URTypeRobot` plans with its closed-form IK, another
:class:`~scopepilot.robot.dh.DHRobot` with the numerical one.

Examples
--------
A UR3 holding a 35 cm scope 10 cm through a trocar, one tip seen at the image's corner:

>>> import math, numpy as np
>>> from scopepilot import Pilot, PinholeCamera, RcmGeometry
>>> from scopepilot.robot import UR3
>>> ur3 = UR3()
>>> flange = ur3.fkine(ur3.home)
>>> trocar = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)
>>> pilot = Pilot(ur3, trocar, PinholeCamera.from_hfov(640, 480, math.radians(70)))
>>> step = pilot.step([[600.0, 420.0]], dt=0.002)
>>> step.command.tracking_point_uv.tolist(), step.plan.fraction, step.plan.cause
([600.0, 420.0], 1.0, None)
>>> bool(np.linalg.norm(step.command.p_cam_dot) > 0), step.lens.rcm_error < 1e-12
(True, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.control.registry import CONTROLLERS, control_law
from scopepilot.control.state import ControllerMemory, LensCommand, TipObservation
from scopepilot.robot.backend import RobotBackend
from scopepilot.robot.dh import DHRobot
from scopepilot.robot.rcm import LensState, RcmGeometry
from scopepilot.robot.safe_arm import ArmMeasurement, SafeArm
from scopepilot.robot.safety import MotionPlan, SafetyLimits, TissueSurface
from scopepilot.robot.simulated import SimulatedRobot


@dataclass(frozen=True)
class PilotStep:
    """What one :meth:`Pilot.step` did.

    Attributes
    ----------
    measured : ArmMeasurement
        The arm as measured at the start of the period (joints, lens, ``ScopeState``, the
        backend's status).
    observation : TipObservation
        The tips the controller saw (rows with a NaN dropped).
    command : LensCommand or None
        The controller's output: lens velocity (base frame, m/s), roll, tracking point (px),
        the terms; ``None`` for a :meth:`Pilot.jog`.
    plan : MotionPlan
        What the safety layer let the arm do: joint target and velocity, the share of the
        requested step executed, and why it was cut (``cause``).
    """

    measured: ArmMeasurement
    observation: TipObservation
    command: LensCommand | None
    plan: MotionPlan

    @property
    def lens(self) -> LensState:
        """The lens state measured at the start of the period (pose, roll, insertion, RCM error)."""
        return self.measured.lens

    @property
    def q(self) -> np.ndarray:
        """The joints measured at the start of the period (rad)."""
        return self.measured.q


class Pilot:
    """One controller driving one arm under the RCM, a step at a time.

    Parameters
    ----------
    arm : RobotBackend or DHRobot
        A backend (real driver or simulated arm), or a kinematic model, which is then
        simulated by a :class:`~scopepilot.robot.simulated.SimulatedRobot` started at ``q0``.
    geometry : RcmGeometry
        Trocar point (base frame, m), scope length (m) and viewing angle.
    camera : PinholeCamera
        Intrinsics of the laparoscope's camera (px).
    params : controller parameters or str, optional
        ``SpaceVectorControllerParams``, ``AehrParams`` or ``IbvsParams`` (their ``kind``
        picks the controller), or a kind (``"space-vector"``, ``"aehr"``, ``"ibvs"``) for its
        defaults; default the space-vector controller with default parameters.
    q0 : (6,) array, optional
        Initial joints (rad) of a simulated arm; default the model's ``home``. Not used
        with a backend.
    tissue : TissueSurface, optional
        Tissue model: the safety layer keeps ``limits.tissue_clearance`` from it, and the
        depth band plans with its distance along the shaft. Without one only the hard
        insertion band bounds the depth.
    limits : SafetyLimits, optional
        Hard limits; default ``SafetyLimits()``.
    psi_ref : float, optional
        Roll reference ψ_ref (rad, about the shaft from seed 001's B.4 frame); default the
        roll the scope has when the pilot is made, so that the image keeps its orientation.

    Attributes
    ----------
    arm : SafeArm
        The backend behind the safety layer (``arm.backend``, ``arm.safety``).
    memory : ControllerMemory
        What the controller carries from one step to the next (zoom mode, focus search).
    steps : int
        Control periods run so far.

    Raises
    ------
    ValueError
        When the measured lens is not under the trocar (an RCM error beyond
        ``limits.rcm_alarm``): the arm and the geometry disagree.
    """

    def __init__(self, arm: RobotBackend | DHRobot, geometry: RcmGeometry, camera: PinholeCamera,
                 params=None, *, q0: np.ndarray | None = None, tissue: TissueSurface | None = None,
                 limits: SafetyLimits | None = None, psi_ref: float | None = None) -> None:
        if isinstance(arm, DHRobot):
            backend = SimulatedRobot(arm, arm.home if q0 is None else np.asarray(q0, dtype=float))
        elif isinstance(arm, RobotBackend):
            backend = arm
        else:
            raise TypeError(f"arm: a DHRobot model or a RobotBackend, got {type(arm).__name__}")
        if params is None or isinstance(params, str):
            kind = params or "space-vector"
            if kind not in CONTROLLERS:
                raise ValueError(f"params: unknown controller {kind!r}; choose one of {sorted(CONTROLLERS)}")
            params = CONTROLLERS[kind][0]()
        if psi_ref is not None and not math.isfinite(psi_ref):
            raise ValueError(f"psi_ref must be finite, got {psi_ref}")
        self.geometry = geometry
        self.camera = camera
        self.params = params
        self.law = control_law(params.kind)
        self.tissue = tissue
        self.arm = SafeArm(backend, geometry, limits if limits is not None else SafetyLimits(), tissue=tissue)
        self.memory = ControllerMemory()
        self.steps = 0
        lens = geometry.lens_state(backend.model.fkine(backend.read_state().q))
        if lens.rcm_error > self.arm.safety.limits.rcm_alarm:
            raise ValueError(f"the scope's shaft passes {lens.rcm_error * 1e3:.1f} mm from the trocar point at the "
                             "arm's joints: place the arm (q0) or the trocar (geometry.p_rcm) so that it passes through")
        #: roll reference ψ_ref (rad)
        self.psi_ref = lens.psi if psi_ref is None else float(psi_ref)

    @classmethod
    def from_scenario(cls, scenario, robot: str | None = None, controller: str | None = None) -> "Pilot":
        """A simulated arm in a scenario's geometry, camera, tissue, limits and controller.

        ``scenario`` is a :class:`~scopepilot.sim.scenario.Scenario` (e.g.
        ``builtin_scenario("IV-C")``); ``robot`` and ``controller`` override its own.
        """
        from scopepilot.robot.registry import get_robot
        from scopepilot.sim.loop import initial_joints

        model = get_robot(robot or scenario.robot)
        return cls(model, scenario.geometry(), scenario.camera.pinhole(), scenario.controller_params(controller),
                   q0=initial_joints(scenario, model), tissue=scenario.tissue, limits=scenario.safety,
                   psi_ref=scenario.psi_ref)

    # ------------------------------------------------------------------ reading
    @property
    def backend(self) -> RobotBackend:
        """The arm behind the safety layer."""
        return self.arm.backend

    def measure(self) -> ArmMeasurement:
        """The arm now: joints, lens state, the controllers' ``ScopeState``, the backend's status."""
        return self.arm.measure_state(self.psi_ref)

    def see(self, points: np.ndarray) -> np.ndarray:
        """Where the scope sees base-frame points (m) now: pixels (N, 2), NaN behind the lens.

        For simulation: feed it to :meth:`step` to close the loop on known 3-D tips.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        T = self.measure().lens.base_T_cam
        return self.camera.project((pts - T[:3, 3]) @ T[:3, :3])

    # ------------------------------------------------------------------ acting
    def step(self, tips_uv, dt: float, *, confidence=None, priority=None, cam_p=None,
             sharpness: float | None = None) -> PilotStep:
        """One control period: measure, control on the tips, make safe, move.

        Parameters
        ----------
        tips_uv : (N, 2) array_like
            Instrument tips in the image (px); N may be 0. Rows with a NaN (a tip not
            detected, or behind the lens) are dropped. With no tip the controller still
            runs: the depth band and AEHR's insertion safety act, tracking does not.
        dt : float
            Control period (s): the joint velocity is held for it.
        confidence, priority : (N,) array_like, optional
            Detection confidences in [0, 1] and class priorities (≥ 0) for the tips' weights.
        cam_p : (N, 3) array_like, optional
            The tips in the camera frame (m) when known (simulation); the controllers then
            use their true depth instead of bearings.
        sharpness : float, optional
            Image sharpness, for AEHR's sharpness-driven focus.

        Returns
        -------
        PilotStep
            The measurement, the observation, the command and the safety layer's plan.

        Raises
        ------
        RcmViolation
            The measured shaft left the trocar by more than ``limits.rcm_alarm`` (the arm
            was stopped first).
        BackendError
            From the backend (a lost link, a protective stop…); nothing was executed.
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        obs = self._observation(tips_uv, confidence, priority, cam_p, sharpness)
        measured = self.measure()
        command = self.law(obs, measured.scope, self.memory, self.camera, self.params)
        plan = self.arm.execute_command(measured, command, dt)
        self.memory = command.memory
        self.steps += 1
        return PilotStep(measured=measured, observation=obs, command=command, plan=plan)

    def jog(self, velocity_cam, dt: float, psi_rate: float = 0.0) -> PilotStep:
        """Move the lens by hand for one period, through the same safety layer (no controller).

        ``velocity_cam`` (3,) is the lens velocity in the camera frame (m/s): +z advances
        along the optical axis (zoom in), x and y pan; ``psi_rate`` rolls (rad/s).
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        v = np.asarray(velocity_cam, dtype=float).reshape(3)
        measured = self.measure()
        plan = self.arm.execute(measured.q, measured.lens, measured.scope.base_R_cam @ v, dt, psi_rate=psi_rate)
        self.steps += 1
        return PilotStep(measured=measured, observation=TipObservation(uv=np.zeros((0, 2))), command=None, plan=plan)

    def reset(self) -> None:
        """Forget the controller's memory (zoom mode, focus search), e.g. after a pause."""
        self.memory = ControllerMemory()

    def stop(self) -> None:
        """Bring the arm to rest (the backend's stop)."""
        self.arm.backend.stop()

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _observation(tips_uv, confidence, priority, cam_p, sharpness) -> TipObservation:
        uv = np.asarray(tips_uv, dtype=float)
        if uv.size == 0:
            uv = uv.reshape(0, 2)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise ValueError(f"tips_uv: an (N, 2) array of pixel positions, got shape {uv.shape}")
        extra = {}
        for name, value, width in (("confidence", confidence, None), ("priority", priority, None),
                                   ("cam_p", cam_p, 3)):
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            want = (len(uv),) if width is None else (len(uv), width)
            if arr.shape != want:
                raise ValueError(f"{name}: shape {want} expected (one per tip), got {arr.shape}")
            extra[name] = arr
        keep = np.all(np.isfinite(uv), axis=1)
        if "cam_p" in extra:
            keep &= np.all(np.isfinite(extra["cam_p"]), axis=1)
        if not keep.all():
            uv = uv[keep]
            extra = {k: v[keep] for k, v in extra.items()}
        return TipObservation(uv=uv, sharpness=sharpness, **extra)

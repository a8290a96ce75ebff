"""Helpers of the control-loop tests (imported by ``test_runtime_loop*`` and ``test_runtime_run*``; no test here).

A simulated UR3 under IV-D's trocar, the one control loop around it, a camera that is the
geometric truth delivered late (:class:`~scopepilot.runtime.sources.SyntheticCamera`), and a
logger that keeps everything.
"""

from __future__ import annotations

import math

import numpy as np

from scopepilot.render.perception import PerceivedTips
from scopepilot.robot.registry import get_robot
from scopepilot.robot.safe_arm import SafeArm
from scopepilot.robot.simulated import SimulatedRobot
from scopepilot.runtime.loop import ControlLoop, Controller, consent_given
from scopepilot.runtime.sources import GeometricSource, InstrumentTips, SyntheticCamera
from scopepilot.runtime.supervisor import Supervisor
from scopepilot.runtime.supervisor_config import SupervisorConfig
from scopepilot.sim.loop import initial_joints
from scopepilot.sim.scenario import Scenario, builtin_scenario

DT = 0.002  # s: 500 Hz, a UR e-Series period


def ivd(insertion: float | None = None, duration: float = 1.0, priorities=None, weighting: str | None = None,
        depth_v_max: float | None = None, safe_v_max: float | None = None) -> Scenario:
    """IV-D (SI), changed where asked: the initial insertion (m, the flange raised or lowered along
    the shaft), the instruments' priorities, the γ weighting, the depth band's and AEHR's safe
    band's speeds (m/s)."""
    raw = builtin_scenario("IV-D").model_dump()
    raw["duration"] = duration
    if insertion is not None:
        x, y, _ = raw["initial_flange_pose"]["translation"]
        along = raw["laparoscope"]["length"] - insertion  # flange to RCM along the (vertical) shaft
        raw["initial_flange_pose"]["translation"] = [x, y, raw["rcm"][2] + along]
    if priorities is not None:
        for inst, p in zip(raw["instruments"], priorities):
            inst["priority"] = p
    if weighting is not None:
        raw["controller"]["tracking"]["weighting"] = weighting
    if depth_v_max is not None:
        raw["controller"]["depth"]["v_max"] = depth_v_max
    if safe_v_max is not None:
        raw["alternatives"]["aehr"]["safe_band"]["v_max"] = safe_v_max
    return Scenario.model_validate(raw)


class Kept:
    """A logger that keeps every period and event."""

    def __init__(self) -> None:
        self.periods = []
        self.events = []
        self.frames = []

    def period(self, p) -> None:
        self.periods.append(p)

    def event(self, e) -> None:
        self.events.append(e)

    def frame(self, t, bgr) -> None:
        self.frames.append(t)


class CommandRecorder:
    """A backend wrapper that records every joint velocity sent (time from the loop's clock)."""

    def __init__(self, backend, clock) -> None:
        self._b = backend
        self.clock = clock
        self.sent: list[tuple[float, np.ndarray]] = []
        self.stops: list[float] = []

    def __getattr__(self, name):
        return getattr(self._b, name)

    def send_joint_velocity(self, qd, dt):
        self._b.send_joint_velocity(qd, dt)
        self.sent.append((self.clock(), np.array(qd, float)))

    def stop(self):
        self.stops.append(self.clock())
        self._b.stop()


class Rig:
    """IV-D's trocar and instruments, a simulated UR3, the one loop; stepped in simulated time.

    Parameters
    ----------
    scenario : Scenario
    controller : str, optional
        ``space-vector`` (the scenario's), ``aehr`` or ``ibvs``.
    camera : {"synthetic", "truth"}
        The synthetic camera (rate, latency, faults) or geometric truth every period.
    start : {"enabled", "disabled"}
        Consent given at t = 0 (a simulation), or the live start-up state.
    """

    def __init__(self, scenario: Scenario, controller: str | None = None, camera: str = "synthetic",
                 rate: float = 30.0, latency: float = 0.05, operator=None, start: str = "enabled",
                 config: SupervisorConfig | None = None, watchdog_s: float | None = None) -> None:
        self.scenario = scenario
        self.t = 0.0
        robot = get_robot(scenario.robot)
        self.robot = robot
        self.sim = SimulatedRobot(robot, initial_joints(scenario, robot))
        self.backend = CommandRecorder(self.sim, lambda: self.t)
        self.arm = SafeArm(self.backend, scenario.geometry(), scenario.safety, tissue=scenario.tissue)
        self.camera = scenario.camera.pinhole()
        self.params = scenario.controller_params(controller)
        self.truth = GeometricSource(self.camera, InstrumentTips(scenario.instruments), self.params.tracking.weighting)
        self.source = SyntheticCamera(self.truth, rate, latency) if camera == "synthetic" else self.truth
        self.supervisor = Supervisor(config or SupervisorConfig(), 0.0)
        if start == "enabled":
            self.supervisor.state = consent_given(0.0)
        self.log = Kept()
        self.loop = ControlLoop(self.source, Controller(self.params, self.camera), self.arm, self.supervisor, DT,
                                psi_ref=scenario.psi_ref, operator=operator, logger=self.log, watchdog_s=watchdog_s)

    def run(self, seconds: float, at=None):
        """Step for ``seconds``; ``at(t)`` is called before each period (to inject faults)."""
        n = int(round(seconds / DT))
        out = []
        for _ in range(n):
            if at is not None:
                at(self.t)
            out.append(self.loop.step(self.t))
            self.t = round(self.t + DT, 9)
        return out

    def insertion(self) -> float:
        return self.arm.measure_state(self.scenario.psi_ref).scope.insertion


class Blind:
    """A perception that never finds a tip (the colour image alone, as the detector)."""

    name = "blind"
    needs_segmentation = False

    def __call__(self, frame):
        return PerceivedTips(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 4)))


def weighted_depth(z: np.ndarray, priority: np.ndarray) -> float:
    """Σ γ z over the tips in front of the lens, γ ∝ priority (the ``priority`` weighting, no confidence)."""
    seen = z > 0
    if not seen.any():
        return math.nan
    w = priority[seen] / priority[seen].sum()
    return float(w @ z[seen])

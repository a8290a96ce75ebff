"""SafeArm's latency compensation: it plans from the measured joints plus the commands still in flight."""

from __future__ import annotations

from collections import deque

import numpy as np

from scopepilot.robot import RcmGeometry, SafetyLimits, SimulatedRobot, UR3
from scopepilot.robot.safe_arm import RcmViolation, SafeArm

DT = 0.002


class LateArm(SimulatedRobot):
    """A simulated arm that applies each joint-velocity command ``late`` periods after it arrives."""

    def __init__(self, model, q0, late: int, declare: bool) -> None:
        super().__init__(model, q0)
        self._queue = deque([np.zeros(6)] * late)
        if declare:
            self.command_latency_s = late * DT

    def send_joint_velocity(self, qd, dt):  # the simulated arm moves for dt and its clock advances by dt
        self._queue.append(np.asarray(qd, float))
        super().send_joint_velocity(self._queue.popleft(), dt)


def _sideways_run(declare: bool, late: int = 2, periods: int = 600) -> float:
    ur3 = UR3()
    flange = ur3.fkine(ur3.home)
    geometry = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)
    backend = LateArm(ur3, ur3.home, late, declare)
    arm = SafeArm(backend, geometry, SafetyLimits(), clock=lambda: backend._t)  # the simulated arm's time
    worst = 0.0
    for k in range(periods):
        try:
            m = arm.measure_state()
        except RcmViolation:  # past the 2 mm alarm: the arm was stopped
            return np.inf
        worst = max(worst, m.lens.rcm_error)
        v = 0.05 * np.array([np.cos(k * DT * 3), np.sin(k * DT * 3), 0.0])  # a lens circling at 5 cm/s
        arm.execute(m.q, m.lens, v, DT, psi_rate=0.0)
    return worst


def test_with_the_latency_declared_the_shaft_stays_on_the_trocar():
    assert _sideways_run(declare=True) < 1e-9  # m: the commands in flight are predicted exactly


def test_without_it_the_same_motion_overshoots_off_the_trocar():
    assert _sideways_run(declare=False) > 1e-3  # m: 1.1 mm, past half the RCM alarm


def test_a_period_without_a_command_empties_what_is_in_flight():
    ur3 = UR3()
    flange = ur3.fkine(ur3.home)
    backend = LateArm(ur3, ur3.home, 2, True)
    arm = SafeArm(backend, RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35), SafetyLimits(),
                  clock=lambda: backend._t)
    m = arm.measure_state()
    arm.execute(m.q, m.lens, np.array([0.05, 0, 0]), DT, psi_rate=0.0)
    assert arm.predictor.in_flight == 1
    arm.measure_state()  # nothing sent in this period (held, refused, stopped)
    arm.measure_state()
    assert arm.predictor.in_flight == 0

"""The Smith predictor of a speed-commanded arm, and SafeArm on an arm that ramps, lags and misses periods.

The arm here is the UR emulator's own joint model (:class:`EmulatedArm`: commands two periods
late, speeds ramped at speedJ's acceleration) stepped in simulated time, so the figures are
exact and the same on every host. The loop misses periods as a loaded host does: the arm
then holds the last speed for longer than one period.
"""

from __future__ import annotations

import numpy as np
import pytest

from scopepilot.emulators.ur.arm import EmulatedArm
from scopepilot.robot import RcmGeometry, SafetyLimits
from scopepilot.robot.backend import ArmState
from scopepilot.robot.safe_arm import RcmViolation, SafeArm
from scopepilot.robot.smith_predictor import SmithPredictor
from scopepilot.robot.ur3e import UR3e

DT = 0.002


# ------------------------------------------------------------------ the predictor alone
def test_a_command_held_over_missed_periods_counts_for_the_time_it_ran():
    p = SmithPredictor(latency_s=0.004)
    v, w = np.full(6, 0.1), np.full(6, -0.2)
    p.sent(0.000, v)
    p.sent(0.006, w)  # two periods missed: v ran 6 ms, not 2
    q, qd = p.predict(0.006, np.zeros(6), v, t_until=0.012)
    # from the sample (v effective since 4 ms) v runs to 10 ms, then w for 2 ms
    np.testing.assert_allclose(q, 0.1 * 0.004 - 0.2 * 0.002, atol=1e-15)
    np.testing.assert_allclose(qd, w)


def test_the_ramp_follows_the_leading_joint_and_scales_the_others():
    p = SmithPredictor(latency_s=0.0, acceleration=2.0)
    p.sent(0.0, np.array([0.2, 0.1, 0, 0, 0, 0]))
    q, qd = p.predict(0.0, np.zeros(6), np.zeros(6), t_until=0.05)  # the lead needs 0.1 s to 0.2 rad/s
    np.testing.assert_allclose(qd[:2], [0.1, 0.05], atol=1e-12)  # both half-way: they arrive together
    np.testing.assert_allclose(q[:2], [0.5 * 0.1 * 0.05, 0.5 * 0.05 * 0.05], atol=1e-12)


def test_after_forget_the_sample_alone_is_the_prediction():
    p = SmithPredictor(latency_s=0.004, acceleration=5.0)
    p.sent(0.0, np.full(6, 0.3))
    p.forget()
    q, qd = p.predict(0.002, np.ones(6), np.full(6, 0.05), t_until=0.01)
    np.testing.assert_array_equal(q, np.ones(6))
    assert p.in_flight == 0


@pytest.mark.parametrize("kwargs, field", [({"latency_s": -0.001}, "latency_s"),
                                           ({"latency_s": 0.004, "acceleration": 0.0}, "acceleration")])
def test_bad_settings_are_refused_by_name(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SmithPredictor(**kwargs)


# ------------------------------------------------------------------ SafeArm on a ramping, late arm
class RampingArm:
    """A robot backend over the emulator's arm model, in simulated time (``t``, s)."""

    def __init__(self, q0, acceleration: float, declare_ramp: bool) -> None:
        self.model = UR3e()
        self.arm = EmulatedArm(self.model, q0, period_s=DT, latency_periods=2)
        self.acceleration = acceleration
        self.command_latency_s = 2 * DT
        self.command_acceleration = acceleration if declare_ramp else None
        self.t = 0.0

    def read_state(self) -> ArmState:
        return ArmState(q=self.arm.q.copy(), qd=self.arm.qd.copy(), timestamp=self.t)

    def read_joints(self) -> np.ndarray:
        return self.arm.q.copy()

    def send_joint_velocity(self, qd, dt) -> None:
        self.arm.speedj(qd, self.acceleration)

    def stop(self) -> None:
        self.arm.stopj(self.acceleration)

    def arm_watchdog(self, timeout_s) -> None:
        pass

    def steps(self, n: int) -> None:
        for _ in range(n):
            self.arm.step()
            self.t += DT


def _circling_run(declare_ramp: bool, accel: float = 4.0, seconds: float = 3.0, miss_every: int = 7,
                  rcm_correction_time: float | None = None) -> tuple[float, int]:
    """A lens circling at up to 5 cm/s, started from rest; every ``miss_every``-th period the loop misses
    two periods. Worst measured RCM error (m, ``inf`` past the alarm) and the periods run."""
    model = UR3e()
    q0 = model.home
    flange = model.fkine(q0)
    geometry = RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35)
    backend = RampingArm(q0, accel, declare_ramp)
    arm = SafeArm(backend, geometry, SafetyLimits(rcm_correction_time=rcm_correction_time), clock=lambda: backend.t)
    worst, k = 0.0, 0
    while backend.t < seconds:
        try:
            m = arm.measure_state()
        except RcmViolation:
            return np.inf, k
        worst = max(worst, m.lens.rcm_error)
        t = backend.t
        v = 0.05 * np.array([np.cos(3 * t), np.sin(3 * t), 0.0]) * min(1.0, t / 0.2)
        arm.execute(m.q, m.lens, v, DT, psi_rate=0.0)
        backend.steps(3 if k % miss_every == miss_every - 1 else 1)
        k += 1
    return worst, k


def test_the_shaft_stays_on_the_trocar_through_the_ramp_and_missed_periods():
    worst, periods = _circling_run(declare_ramp=True)  # the default: the error corrected with τ = 2 latencies
    assert periods > 1000
    assert worst < 1e-5  # m: 4 µm measured, against the 2 mm alarm


def test_correcting_the_rcm_error_at_once_needs_the_ramp_model_and_still_drifts_more():
    # deadbeat correction (τ = 0): planning as if speeds changed at once pumps the error to 1.4 mm;
    # with the ramp modelled and the commands limited to it, 0.08 mm; the gradual default above, 0.004 mm
    worst_instant, _ = _circling_run(declare_ramp=False, rcm_correction_time=0.0)
    worst_ramp, _ = _circling_run(declare_ramp=True, rcm_correction_time=0.0)
    assert worst_instant > 1e-3 and worst_ramp < 1.5e-4 and worst_ramp < worst_instant / 5


def test_a_commanded_speed_change_never_exceeds_what_the_ramp_does_in_a_period():
    model = UR3e()
    flange = model.fkine(model.home)
    backend = RampingArm(model.home, 4.0, declare_ramp=True)
    arm = SafeArm(backend, RcmGeometry(p_rcm=flange[:3, 3] + 0.25 * flange[:3, 2], L=0.35), SafetyLimits(),
                  clock=lambda: backend.t)
    sent = []
    for _ in range(50):
        m = arm.measure_state()
        plan = arm.execute(m.q, m.lens, np.array([0.3, 0.0, 0.0]), DT, psi_rate=0.0)  # a 0.3 m/s step from rest
        sent.append(plan.qd)
        backend.steps(1)
    steps = np.abs(np.diff(np.vstack([np.zeros(6), sent]), axis=0)).max(axis=1)
    assert steps.max() <= 4.0 * DT * (1 + 1e-9)  # rad/s per period: a·dt
    assert plan.speed_limited and not plan.held and np.abs(plan.qd).max() > 0.05  # still ramping up

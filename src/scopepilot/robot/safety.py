"""The one place where motion is made safe (joint limits, speeds, insertion band, tissue, RCM).

Every controller's command and every backend go through :class:`SafetyLayer`
(via :class:`scopepilot.robot.safe_arm.SafeArm`). Given the measured joints and a
requested lens target it returns a joint target that

1. keeps the shaft through the RCM: the target pose is built by the RCM map of B.3–B.5
   from the lens position, so a measured RCM error is corrected at the next step;
2. keeps the insertion depth ``l`` inside the hard band ``[insertion_min, insertion_max]``:
   a motion that would worsen ``l`` outside the band is refused (its axial part is
   removed), a motion that improves it is let through;
3. keeps the lens ``tissue_clearance`` away from the tissue by the *shortest* distance, for
   every motion, sideways ones included (an extension: DESIGN.md measures the tissue only
   along the shaft, the r(θ, φ) of Theorem 2, which the depth band still uses): a target nearer than that is pushed back out
   along the surface's normal (the lateral part of the motion is kept, so the lens slides
   along the tissue instead of freezing); a lens already nearer (a real arm pushed by
   hand) may only move away;
4. honours the joint position limits (the IK only returns branches inside them) and the
   joint speed limits, by scaling the whole lens step down uniformly (the direction of the
   lens motion is kept, and the RCM stays exact), never by clipping joints one by one; a
   measured RCM error too large to remove within one period is removed over several, at
   the speed limit, never made worse;
5. is verified after the fact: the planned pose's RCM error, tissue clearance, joint limits
   and speeds are checked again, and a plan that fails a check is replaced by holding still;
6. keeps the lens in the cavity, for every controller, when the world states one
   (``cavity``: ``L1`` and ``safety_ratio`` λ): a floor at ``L_1`` (below it the lens sits in
   the abdominal wall and sees nothing) and a ceiling at ``λ·r(θ, φ)``, the top of Theorem
   2's band along the target's shaft direction, enforced as the hard band is (a motion that
   would take ``l`` below the floor or above the ceiling has its depth clamped; a lens
   already outside may only move back in). Transient: none below ``L_1`` once ``l ≥ L_1``;
   a lens that starts below it (a scope inserted by hand) may only advance. Above the
   ceiling ``l`` can be found only after a swing of the shaft lowered ``λ·r`` under it, and
   is then pulled back to it in the same step (the clamp acts on the target's own direction).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from pydantic import Field, model_validator

from scopepilot.config import ConfigModel, Meters, MetersPerSecond, RadiansPerSecond, Ratio, Seconds
from scopepilot.robot import _kernels
from scopepilot.robot.dh import DHRobot
from scopepilot.robot.rcm import LensState, RcmGeometry, wrap_angle


class TissueSurface(Protocol):
    """A tissue model: distance along a ray (m; ``inf`` when it misses) and shortest signed distance (m)."""

    def distance_along(self, origin: np.ndarray, direction: np.ndarray) -> float: ...

    def clearance(self, point: np.ndarray) -> float: ...

    def outward_normal(self, point: np.ndarray) -> np.ndarray: ...


class SafetyLimits(ConfigModel):
    """Hard limits the safety layer enforces for every controller and backend (SI units).

    Parameters
    ----------
    insertion_min, insertion_max : float
        Hard band for the insertion depth ``l`` (m).
    tissue_clearance : float
        Smallest distance kept between the lens and the tissue surface, measured as the
        shortest distance (not only along the shaft) (m); from 1 mm (a lens touching the tissue
        smears it and may burn it under a xenon light) to 50 mm.
    joint_speed_fraction : float
        Fraction of the robot's joint speed limits that may be used, in (0, 1].
    lens_speed_max : float
        Cap on the lens speed (m/s), whatever the controller asks; at most 1 m/s.
    roll_rate_max : float
        Cap on the roll rate about the shaft (rad/s); at most 2π rad/s.
    rcm_tolerance : float
        Largest RCM error a planned pose may have (m); at most 1 mm and below ``rcm_alarm``.
    rcm_alarm : float
        Largest measured RCM error before the arm is stopped (m): on a real robot the
        trocar would be torn beyond a few millimetres; at most 10 mm.
    rcm_correction_time : float, optional
        Time constant (s) with which a measured RCM error is corrected. ``None``
        (default): within one period on an arm without command latency (the simulated
        one), twice the latency on one that declares it (a real controller: 8 ms on a UR
        e-Series), where correcting it all at once meets the latency and oscillates.

    Every value must be finite: an infinite cap or alarm would switch that protection off.
    """

    insertion_min: Meters = Field(0.02, ge=0.0)
    insertion_max: Meters = Field(0.18, gt=0.0)
    tissue_clearance: Meters = Field(0.005, ge=0.001, le=0.05)
    joint_speed_fraction: Ratio = Field(1.0, gt=0.0, le=1.0)
    lens_speed_max: MetersPerSecond = Field(0.5, gt=0.0, le=1.0)
    roll_rate_max: RadiansPerSecond = Field(math.pi, gt=0.0, le=2 * math.pi)
    rcm_tolerance: Meters = Field(1e-6, gt=0.0, le=1e-3)
    rcm_alarm: Meters = Field(0.002, gt=0.0, le=0.01)
    rcm_correction_time: Seconds | None = Field(None, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _ordered(self) -> "SafetyLimits":
        if not self.insertion_max > self.insertion_min:
            raise ValueError(
                f"insertion_max ({self.insertion_max}) must exceed insertion_min ({self.insertion_min})"
            )
        if not self.rcm_tolerance < self.rcm_alarm:
            raise ValueError(f"rcm_tolerance ({self.rcm_tolerance}) must be smaller than rcm_alarm ({self.rcm_alarm})")
        return self


@dataclass(frozen=True)
class MotionPlan:
    """What the safety layer lets the arm do during one control period."""

    q_target: np.ndarray  # joint readings at the end of the period (rad)
    qd: np.ndarray  # joint velocity to hold for the period (rad/s)
    fraction: float  # share of the requested lens step that is executed, in [0, 1]
    cause: str | None  # why the step was cut or refused (None when executed in full)
    insertion_limited: bool  # the insertion band or the tissue clearance removed motion
    speed_limited: bool  # a joint speed or the lens speed cap scaled the step down
    unreachable: bool  # the requested pose is out of reach or joint limits

    @property
    def held(self) -> bool:
        return self.fraction == 0.0


class SafetyLayer:
    """Turns a requested lens target into a safe joint target (see the module docstring).

    Parameters
    ----------
    robot : DHRobot
        Kinematic model (limits included).
    geometry : RcmGeometry
        Trocar and scope.
    limits : SafetyLimits
        Hard limits.
    tissue : TissueSurface, optional
        Tissue model; when given, the lens keeps ``tissue_clearance`` from it.
    cavity : object with ``L1`` (m) and ``safety_ratio``, optional
        The world's cavity (:class:`scopepilot.control.depth.Cavity`): the floor ``L_1`` and
        the ceiling ``λ·r(θ, φ)`` of item 6 (the ceiling needs ``tissue``).
    command_latency_s : float
        How late the arm applies a command (s; a real controller's cycle or two): a measured
        RCM error is then corrected gradually (``limits.rcm_correction_time``, default twice
        the latency; :meth:`pivot`). 0 (the simulated arm): within one period.
    """

    #: halvings tried when the full step is out of reach
    MAX_HALVINGS = 10
    #: re-solves after scaling for joint speed
    MAX_SPEED_ITERATIONS = 6
    #: τ of the RCM correction on an arm with command latency, in latencies: short enough that the error
    #: a mispredicted period leaves does not pile up (τ/dt periods of it), long enough not to oscillate
    RCM_CORRECTION_LATENCIES = 2.0

    def __init__(self, robot: DHRobot, geometry: RcmGeometry, limits: SafetyLimits,
                 tissue: TissueSurface | None = None, cavity=None, command_latency_s: float = 0.0) -> None:
        if limits.insertion_max >= geometry.L:
            raise ValueError(
                f"safety.insertion_max ({limits.insertion_max} m) must be shorter than the laparoscope "
                f"length L ({geometry.L} m): the flange would enter the trocar"
            )
        self.robot = robot
        self.geometry = geometry
        self.limits = limits
        self.tissue = tissue
        self.cavity = cavity
        self.qd_limit = robot.qd_max * limits.joint_speed_fraction
        #: τ of the RCM correction (s; see :meth:`pivot`): the limit's, else by the arm's kind
        self.rcm_correction_time = (limits.rcm_correction_time if limits.rcm_correction_time is not None
                                    else self.RCM_CORRECTION_LATENCIES * command_latency_s)
        #: the least insertion a target may have (m): the hard band's, raised to the cavity's L_1
        self.insertion_floor = max(limits.insertion_min, cavity.L1) if cavity is not None else limits.insertion_min

    # ---------------------------------------------------------------- helpers
    def insertion_bounds(self, direction: np.ndarray) -> tuple[float, float]:
        """Allowed ``[l_min, l_max]`` (m) along a shaft direction: the hard band, and the tissue met along it."""
        upper = self.limits.insertion_max
        if self.tissue is not None:
            upper = min(upper, self.tissue.distance_along(self.geometry.p_rcm, direction)
                        - self.limits.tissue_clearance)
        if self.cavity is not None and self.tissue is not None:
            upper = min(upper, self.cavity.safety_ratio * self.tissue.distance_along(self.geometry.p_rcm, direction))
        return self.insertion_floor, upper

    def _limit_insertion(self, l_now: float, p_target: np.ndarray) -> tuple[np.ndarray, bool]:
        """Clamp the target's depth into the hard band and the cavity, never worsening a depth already outside."""
        d = p_target - self.geometry.p_rcm
        l_new = math.sqrt(float(d @ d))
        if l_new < 1e-9:
            return p_target, False
        upper = self.limits.insertion_max
        if self.cavity is not None and self.tissue is not None:  # the band's top along the target's direction
            upper = min(upper, self.cavity.safety_ratio * self.tissue.distance_along(self.geometry.p_rcm, d / l_new))
        lo = min(self.insertion_floor, l_now)
        hi = max(upper, l_now)
        l_ok = min(max(l_new, lo), hi)
        if l_ok == l_new:
            return p_target, False
        return self.geometry.p_rcm + l_ok * (d / l_new), True

    def clearance_floor(self, p_now: np.ndarray) -> float:
        """The least clearance (m) a target may have: the limit, or the current one when already nearer."""
        if self.tissue is None:
            return -math.inf
        return min(self.limits.tissue_clearance, self.tissue.clearance(p_now))

    def _keep_clearance(self, floor: float, p_target: np.ndarray) -> tuple[np.ndarray, bool]:
        """Push a target nearer the tissue than ``floor`` back out along the surface's normal."""
        if self.tissue is None:
            return p_target, False
        for pushes in range(3):  # a plane needs one push; a curved surface converges in two
            deficit = floor - self.tissue.clearance(p_target)
            if deficit <= 0.0:
                return p_target, pushes > 0
            p_target = p_target + (deficit + 1e-12) * self.tissue.outward_normal(p_target)
        return p_target, True

    def safe_target(self, lens_now: LensState, p_target: np.ndarray, floor: float) -> tuple[np.ndarray, bool]:
        """``p_target`` moved into the insertion band and out of the tissue's clearance; True when moved."""
        p, banded = self._limit_insertion(lens_now.insertion, p_target)
        p, pushed = self._keep_clearance(floor, p)
        if pushed:  # the push changed the depth: back into the band (it moves towards the RCM, away from tissue)
            p, banded_again = self._limit_insertion(lens_now.insertion, p)
            banded = banded or banded_again
        return p, banded or pushed

    def pivot(self, lens_now: LensState, dt: float) -> RcmGeometry:
        """The geometry a period's pose pivots about: the trocar, or a point short of it.

        A measured RCM error ``e`` (the shaft passes ``e`` from ``p_RCM``) is corrected with the
        time constant ``rcm_correction_time`` τ: the pose pivots about the point
        ``p_RCM + (1 − dt/τ)·e`` between the trocar and the shaft, so the error shrinks by
        ``dt/τ`` each period instead of all at once.
        """
        tau = self.rcm_correction_time
        if not tau > dt or lens_now.rcm_error <= self.limits.rcm_tolerance:
            return self.geometry
        z = lens_now.z_eef
        closest = lens_now.p_cam + float((self.geometry.p_rcm - lens_now.p_cam) @ z) * z  # on the shaft
        p_pivot = self.geometry.p_rcm + (1.0 - dt / tau) * (closest - self.geometry.p_rcm)
        return dataclasses.replace(self.geometry, p_rcm=p_pivot)

    def _solve(self, q_now: np.ndarray, p: np.ndarray, psi: float, geometry: RcmGeometry) -> np.ndarray | None:
        try:
            pose = geometry.flange_pose(p, psi)
        except ValueError:
            return None
        sol = self.robot.ikine_nearest(pose, q_now)
        return sol.q if sol.success else None

    def _hold(self, q_now: np.ndarray, cause: str, **flags) -> MotionPlan:
        return MotionPlan(q_target=q_now.copy(), qd=np.zeros(6), fraction=0.0, cause=cause,
                          insertion_limited=flags.get("insertion_limited", False),
                          speed_limited=flags.get("speed_limited", False),
                          unreachable=flags.get("unreachable", False))

    # ---------------------------------------------------------------- the plan
    def plan(self, q_now: np.ndarray, lens_now: LensState, p_target: np.ndarray, psi_target: float,
             dt: float) -> MotionPlan:
        """Safe joint target for moving the lens from ``lens_now`` towards ``p_target``/``psi_target``.

        Parameters
        ----------
        q_now : (6,) array
            Measured joints (rad).
        lens_now : LensState
            The lens state of ``q_now``.
        p_target : (3,) array
            Requested lens position at the end of the period (base frame, m).
        psi_target : float
            Requested roll at the end of the period (rad).
        dt : float
            Control period (s).
        """
        q_now = np.asarray(q_now, dtype=float)
        p_target = np.asarray(p_target, dtype=float)
        if not (np.all(np.isfinite(p_target)) and math.isfinite(psi_target) and dt > 0):
            return self._hold(q_now, "non-finite lens command refused")
        p_now = lens_now.p_cam
        speed_limited = False
        step = p_target - p_now
        dist = math.sqrt(float(step @ step))
        if dist > self.limits.lens_speed_max * dt:
            step *= self.limits.lens_speed_max * dt / dist
            speed_limited = True
        dpsi = wrap_angle(psi_target - lens_now.psi)
        if abs(dpsi) > self.limits.roll_rate_max * dt:
            dpsi = math.copysign(self.limits.roll_rate_max * dt, dpsi)
            speed_limited = True
        floor = self.clearance_floor(p_now)
        p_full, insertion_limited = self.safe_target(lens_now, p_now + step, floor)
        step = p_full - p_now
        pivot = self.pivot(lens_now, dt)
        gradual = pivot is not self.geometry

        def solve(fraction: float) -> np.ndarray | None:
            # a shortened step is made safe again: on a curved tissue the chord may dip into the clearance
            p, _ = self.safe_target(lens_now, p_now + fraction * step, floor)
            return self._solve(q_now, p, lens_now.psi + fraction * dpsi, pivot)

        fraction = 1.0
        unreachable = False
        q = solve(1.0)
        halvings = 0
        while q is None and halvings < self.MAX_HALVINGS:
            unreachable = True
            fraction *= 0.5
            halvings += 1
            q = solve(fraction)
        if q is None:
            return self._hold(q_now, "lens target out of reach or joint limits", unreachable=True,
                              insertion_limited=insertion_limited)
        for _ in range(self.MAX_SPEED_ITERATIONS):
            ratio = _kernels.speed_ratio(q, q_now, self.qd_limit, dt)
            if ratio <= 1.0:
                break
            speed_limited = True
            fraction *= 0.98 / ratio
            q = solve(fraction)
            if q is None:
                return self._hold(q_now, "lens target out of reach or joint limits", unreachable=True,
                                  speed_limited=True, insertion_limited=insertion_limited)
        ratio = _kernels.speed_ratio(q, q_now, self.qd_limit, dt)
        correcting = False
        if ratio > 1.0 and lens_now.rcm_error > self.limits.rcm_tolerance:
            # A measured RCM error (real arm) is corrected by the target pose itself, so scaling the
            # lens step cannot shrink it: move towards that pose in joint space at the speed limit;
            # the error then falls step by step instead of the arm freezing.
            q = q_now + (q - q_now) * (0.98 / ratio)
            correcting = True
        qd = (q - q_now) / dt
        # Verification: whatever the planner did, these must hold, or the arm holds still.
        if _kernels.speed_ratio(q, q_now, self.qd_limit, dt) > 1.0 + 1e-9:
            return self._hold(q_now, "joint speed limit: step could not be scaled to fit", speed_limited=True)
        if not self.robot.within_limits(q):
            return self._hold(q_now, "joint position limit")
        T = self.robot.fkine(q)
        err = self.geometry.rcm_error(T)
        tol = self.limits.rcm_tolerance
        allowed = max(tol, lens_now.rcm_error) if correcting or gradual else tol
        if err > allowed:
            return self._hold(q_now, f"planned pose violates the RCM by {err:.2e} m")
        if self.tissue is not None:
            clearance = self.tissue.clearance(T[:3, 3] + self.geometry.L * T[:3, 2])
            if clearance < floor - 1e-9:
                return self._hold(q_now, f"planned lens {clearance * 1e3:.2f} mm from the tissue", insertion_limited=True)
        cause = None
        if correcting:
            cause = f"correcting a measured RCM error of {lens_now.rcm_error * 1e3:.3f} mm"
        elif unreachable:
            cause = "lens target out of reach or joint limits: step shortened"
        elif insertion_limited:
            cause = "insertion band / tissue clearance"
        elif speed_limited:
            cause = "speed limit"
        return MotionPlan(q_target=q, qd=qd, fraction=fraction, cause=cause, insertion_limited=insertion_limited,
                          speed_limited=speed_limited, unreachable=unreachable)

    def limit_acceleration(self, plan: MotionPlan, q_now: np.ndarray, lens_now: LensState, qd_now: np.ndarray,
                           acceleration: float, dt: float) -> MotionPlan:
        """``plan`` with its change of joint speed capped at what the arm's controller does in one period.

        A controller that ramps towards each new speed (UR's ``speedj``: the leading joint at
        ``acceleration`` rad/s²) does not execute a larger step of speed within the period; it
        blends from ``qd_now`` (rad/s, the speed the arm has when the command takes effect)
        towards it. Commanding that blend, ``q̇ = q̇_now + s·(q̇_plan − q̇_now)`` with the
        lead's change ``a·dt``, tells the predictor what the arm will really do, so the next
        plan does not re-command the shortfall (a planner that does pumps the RCM error
        up: its correction meets the ramp's lag).

        The trocar comes before the lens: a blend may not leave the shaft farther from the
        trocar than ``max(rcm_tolerance, now)``. If the blend towards ``plan`` would, the
        blend towards holding the lens still (the RCM still corrected) is tried, then the
        plain ramp down; of those that fail too, the one with the least error is sent. The
        result is checked for joint limits, speeds and tissue clearance, else the arm is
        held. A hold is not blended: the controller ramps down at its own deceleration.
        """
        if plan.held or not acceleration > 0.0:
            return plan
        qd_now = np.asarray(qd_now, dtype=float)
        q_now = np.asarray(q_now, dtype=float)
        cap = acceleration * dt
        if float(np.max(np.abs(plan.qd - qd_now))) <= cap:
            return plan
        allowed = max(self.limits.rcm_tolerance, lens_now.rcm_error)
        candidates = []
        for target, cause in ((plan.qd, plan.cause or "acceleration limit"), (None, "acceleration limit: lens held"),
                              (np.zeros(6), "acceleration limit: ramping down")):
            if target is None:  # the lens still, the trocar still corrected
                still = self.plan(q_now, lens_now, lens_now.p_cam, lens_now.psi, dt)
                if still.held:
                    continue
                target = still.qd
            qd = _blend(qd_now, target, cap)
            err = self.geometry.rcm_error(self.robot.fkine(q_now + qd * dt))
            candidates.append((err, qd, cause))
            if err <= allowed:
                break
        # the first within the allowance (the loop stopped there), else the least error of all
        _, qd, cause = candidates[-1] if candidates[-1][0] <= allowed else min(candidates, key=lambda c: c[0])
        q = q_now + qd * dt
        if np.any(np.abs(qd) > self.qd_limit * (1.0 + 1e-9)):
            return self._hold(q_now, "acceleration limit: the blended speed exceeds the joint speed limit",
                              speed_limited=True)
        if not self.robot.within_limits(q):
            return self._hold(q_now, "joint position limit")
        if self.tissue is not None:
            T = self.robot.fkine(q)
            floor = self.clearance_floor(lens_now.p_cam)
            if self.tissue.clearance(T[:3, 3] + self.geometry.L * T[:3, 2]) < floor - 1e-9:
                return self._hold(q_now, "acceleration-limited lens too close to the tissue", insertion_limited=True)
        moved = float(np.max(np.abs(qd - qd_now))) / max(float(np.max(np.abs(plan.qd - qd_now))), 1e-300)
        return MotionPlan(q_target=q, qd=qd, fraction=plan.fraction * min(1.0, moved), cause=cause,
                          insertion_limited=plan.insertion_limited, speed_limited=True, unreachable=plan.unreachable)


def _blend(qd_now: np.ndarray, qd_target: np.ndarray, cap: float) -> np.ndarray:
    """The speed one ramping period reaches from ``qd_now`` towards ``qd_target``: the lead changes by ``cap``."""
    dv = qd_target - qd_now
    lead = float(np.max(np.abs(dv)))
    return qd_target.copy() if lead <= cap else qd_now + dv * (cap / lead)


# ------------------------------------------------------------------ calibration mode
class CalibrationLimits(ConfigModel):
    """The safety layer's calibration mode: the arm's own small, slow pivots about an RCM *estimate*.

    The normal limits assume the trocar point is known (the RCM alarm measures the shaft's
    distance from it). While the arm refines a freedrive estimate of the RCM, the true
    trocar may lie up to ``rcm_search_radius`` from the estimate, and the abdominal wall
    pushes back on any error; so the mode allows only pivots of at most ``pivot_max``
    from the shaft direction the mode started at, at most ``insertion_travel_max`` along
    the shaft, and lens speeds of at most ``lens_speed_max``.
    """

    pivot_max: Ratio = Field(math.radians(3.0), gt=0.0, le=math.radians(10.0),
                             description="largest swing of the shaft from its start direction (rad)")
    insertion_travel_max: Meters = Field(0.002, ge=0.0, le=0.01, description="largest travel along the shaft (m)")
    lens_speed_max: MetersPerSecond = Field(0.005, gt=0.0, le=0.02, description="lens speed cap (m/s)")
    rcm_search_radius: Meters = Field(0.003, gt=0.0, le=0.01,
                                      description="how far the true trocar may lie from the estimate (m)")


class CalibrationGuard:
    """Checks each lens target of a calibration pivot against :class:`CalibrationLimits` (one place).

    Parameters
    ----------
    start : LensState
        Where the scope was when the mode began (its shaft direction and insertion).
    geometry : RcmGeometry
        The geometry with the RCM *estimate*.
    limits : CalibrationLimits
    """

    def __init__(self, start: LensState, geometry: RcmGeometry, limits: CalibrationLimits) -> None:
        if start.rcm_error > limits.rcm_search_radius:
            raise ValueError(f"calibration mode: the shaft passes {start.rcm_error * 1e3:.1f} mm from the RCM "
                             f"estimate, beyond rcm_search_radius ({limits.rcm_search_radius * 1e3:.1f} mm); "
                             "record a new freedrive estimate first")
        self.start, self.geometry, self.limits = start, geometry, limits

    def check(self, p_target: np.ndarray, speed: float) -> str | None:
        """``None`` when the target (lens position, m) at ``speed`` (m/s) is allowed, else the cause."""
        d = np.asarray(p_target, float) - self.geometry.p_rcm
        l = float(np.linalg.norm(d))
        if l <= 1e-9:
            return "calibration: lens target at the RCM estimate"
        swing = math.acos(max(-1.0, min(1.0, float(d @ self.start.z_eef) / l)))
        if swing > self.limits.pivot_max + 1e-12:
            return (f"calibration: pivot of {math.degrees(swing):.2f}° beyond pivot_max "
                    f"({math.degrees(self.limits.pivot_max):.2f}°)")
        if abs(l - self.start.insertion) > self.limits.insertion_travel_max + 1e-12:
            return (f"calibration: insertion travel {abs(l - self.start.insertion) * 1e3:.2f} mm beyond "
                    f"insertion_travel_max ({self.limits.insertion_travel_max * 1e3:.2f} mm)")
        if speed > self.limits.lens_speed_max + 1e-12:
            return (f"calibration: lens speed {speed * 1e3:.1f} mm/s beyond lens_speed_max "
                    f"({self.limits.lens_speed_max * 1e3:.1f} mm/s)")
        return None

    def plan(self, robot: DHRobot, q_now: np.ndarray, p_target: np.ndarray, psi: float, dt: float,
             joint_speed_fraction: float = 0.5, speed: float | None = None) -> MotionPlan:
        """One period of the calibration mode's own motion: the lens to ``p_target`` (m) pivoting about the estimate.

        The step pivots the *measured* flange pose about the estimate: the rotation that
        turns the estimate-to-lens direction from the measured lens to ``p_target`` (the
        smallest, so the roll is kept), then the insertion change along the turned shaft. It
        is incremental because the shaft may pass up to ``rcm_search_radius`` from the
        estimate (the port steers a compliant arm): an absolute pose about the estimate would
        ask to turn the whole shaft onto it within one period. The step's speed is its
        length over ``dt`` (s), or ``speed`` (m/s), the speed of the commanded path, when given
        (noisy joint readings then do not count as lens speed; the joint speed check still
        bounds the step sent), and the target is checked by :meth:`check` first. The normal
        RCM alarm is not used.

        Raises
        ------
        CalibrationRefused
            The target breaks the calibration limits (the cause says which); nothing may move.

        Returns
        -------
        MotionPlan
            Held (zero velocity, ``cause`` set) when the pose is out of reach, outside the
            joint limits, or needs joint speeds above ``joint_speed_fraction`` of the maximum.
        """
        q_now = np.asarray(q_now, dtype=float)
        p_target = np.asarray(p_target, dtype=float)
        T = robot.fkine(q_now)
        p_now = self.geometry.lens_state(T).p_cam
        if speed is None:
            speed = float(np.linalg.norm(p_target - p_now)) / dt
        cause = self.check(p_target, speed)
        if cause is not None:
            raise CalibrationRefused(cause)
        c = self.geometry.p_rcm
        a, b = p_now - c, p_target - c
        R = _rotation_between(a, b)
        pose = np.eye(4)
        pose[:3, :3] = R @ T[:3, :3]
        shaft = (pose @ self.geometry.f6_T_eef)[:3, 2]
        pose[:3, 3] = c + R @ (T[:3, 3] - c) + (np.linalg.norm(b) - np.linalg.norm(a)) * shaft
        sol = robot.ikine_nearest(pose, q_now)
        if not sol.success or not robot.within_limits(sol.q):
            return MotionPlan(q_now.copy(), np.zeros(6), 0.0, "calibration: pivot out of reach or joint limits",
                              insertion_limited=False, speed_limited=False, unreachable=True)
        if _kernels.speed_ratio(sol.q, q_now, robot.qd_max * joint_speed_fraction, dt) > 1.0:
            return MotionPlan(q_now.copy(), np.zeros(6), 0.0, "calibration: joint speed limit",
                              insertion_limited=False, speed_limited=True, unreachable=False)
        return MotionPlan(q_target=sol.q, qd=(sol.q - q_now) / dt, fraction=1.0, cause=None, insertion_limited=False,
                          speed_limited=False, unreachable=False)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation turning direction ``a`` onto direction ``b`` (Rodrigues)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    s, c = float(np.linalg.norm(v)), float(a @ b)
    if s < 1e-15:
        return np.eye(3)
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


class CalibrationRefused(ValueError):
    """A calibration-mode target beyond :class:`CalibrationLimits`; the message is the cause."""


def plan_joint_move(robot: DHRobot, q_now: np.ndarray, q_goal: np.ndarray, dt: float,
                    joint_speed_fraction: float = 0.1) -> MotionPlan:
    """One period of a slow free-space joint move towards ``q_goal`` (rad): the hand-eye recording's motion.

    Out of the patient (no trocar, no RCM): the scope in its clamp, a board on the table.
    The step is the straight joint-space line towards the goal, scaled so that no joint
    exceeds ``joint_speed_fraction`` of its speed limit; a goal outside the joint limits is
    held (``cause`` set), never clipped.
    """
    q_now = np.asarray(q_now, dtype=float)
    q_goal = np.asarray(q_goal, dtype=float)
    if not (np.all(np.isfinite(q_goal)) and robot.within_limits(q_goal)):
        return MotionPlan(q_now.copy(), np.zeros(6), 0.0, "calibration: pose outside the joint limits",
                          insertion_limited=False, speed_limited=False, unreachable=True)
    ratio = _kernels.speed_ratio(q_goal, q_now, robot.qd_max * joint_speed_fraction, dt)
    fraction = 1.0 if ratio <= 1.0 else 1.0 / ratio
    q = q_now + fraction * (q_goal - q_now)
    return MotionPlan(q_target=q, qd=(q - q_now) / dt, fraction=fraction, cause=None, insertion_limited=False,
                      speed_limited=fraction < 1.0, unreachable=False)

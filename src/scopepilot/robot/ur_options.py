"""The UR driver's options in a setup file (``backend.ur``), and the factory calibration of the D-H table.

Kept apart from the driver so that a setup validates without ur-rtde installed::

    backend:
      kind: ur
      robot: ur3e                  # ur3e: e-Series, 500 Hz; ur3: CB3, 125 Hz
      host: 192.168.1.10
      ur:
        command: speedj            # or servoj
        acceleration: 1.4          # rad/s², speedJ's leading-joint acceleration
        stop_deceleration: 10.0    # rad/s², speedStop
        stale_after_s: 0.05        # a timestamp that has not advanced this long is a lost link
        safety_check_s: null       # or s: isJointsWithinSafetyLimits that often too (a round trip)
        read_calibration: true     # no calibration below: read it from the controller (port 30001)
        calibration:               # the arm's factory calibration (delta D-H), none: the controller's
          delta_a: [0, 0, 0, 0, 0, 0]        # m
          delta_d: [0, 0, 0, 0, 0, 0]        # m
          delta_alpha: [0, 0, 0, 0, 0, 0]    # rad
          delta_theta: [0, 0, 0, 0, 0, 0]    # rad

Examples
--------
>>> from scopepilot.robot.ur3e import UR3e
>>> cal = DHCalibration(delta_d=(0.0002, 0, 0, 0.0001, 0, 0))
>>> model = calibrated_model(UR3e(), cal)
>>> type(model).__name__, round(float(model.d[0]), 5)
('URTypeRobot', 0.15205)
>>> type(calibrated_model(UR3e(), DHCalibration(delta_alpha=(0, 0.001, 0, 0, 0, 0)))).__name__
'DHRobot'
>>> series_of("ur3e"), CONTROLLER_RATE_HZ[series_of("ur3")]
('e-series', 125.0)
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from scopepilot.config import ConfigModel, Meters, Radians, Ratio, Seconds, Unit
from scopepilot.robot.dh import DHRobot, URTypeRobot, is_ur_type

RadiansPerSecondSquared = Annotated[float, Unit("rad/s²")]

#: which controller each UR model has
SERIES = {"ur3": "cb3", "ur3e": "e-series"}
#: the controller's cycle (Hz)
CONTROLLER_RATE_HZ = {"cb3": 125.0, "e-series": 500.0}


def series_of(robot: str) -> str:
    """``e-series`` or ``cb3`` for a UR model name; ``ValueError`` for another arm."""
    try:
        return SERIES[robot]
    except KeyError:
        raise ValueError(f"robot: {robot!r} is not a UR arm the ur driver knows; choose one of {sorted(SERIES)}") from None


class DHCalibration(ConfigModel):
    """The factory calibration of one arm: deltas added to the nominal D-H table.

    The controller holds it (PolyScope's ``calibration.conf``; the primary interface's
    "kinematics info" package, which the driver reads at connect:
    :mod:`scopepilot.robot.ur_primary`); ur-rtde does not read it. A setup may carry it too.
    """

    delta_a: tuple[Meters, Meters, Meters, Meters, Meters, Meters] = (0.0,) * 6
    delta_d: tuple[Meters, Meters, Meters, Meters, Meters, Meters] = (0.0,) * 6
    delta_alpha: tuple[Radians, Radians, Radians, Radians, Radians, Radians] = (0.0,) * 6
    delta_theta: tuple[Radians, Radians, Radians, Radians, Radians, Radians] = (0.0,) * 6


class URDriverOptions(ConfigModel):
    """How the UR driver commands the arm (see the module docstring)."""

    command: Literal["speedj", "servoj"] = Field("speedj", description="joint-velocity (speedJ) or servoJ streaming")
    acceleration: RadiansPerSecondSquared = Field(1.4, gt=0.0, le=40.0,
                                                  description="speedJ acceleration of the leading joint (rad/s²)")
    stop_deceleration: RadiansPerSecondSquared = Field(10.0, gt=0.0, le=40.0,
                                                       description="speedStop deceleration (rad/s²)")
    servo_lookahead_s: Seconds = Field(0.1, ge=0.03, le=0.2, description="servoJ lookahead time (s)")
    servo_gain: Ratio = Field(300.0, ge=100.0, le=2000.0, description="servoJ proportional gain")
    stale_after_s: Seconds = Field(0.05, gt=0.0, le=1.0,
                                   description="a controller timestamp unchanged this long is stale data (s)")
    safety_check_s: Seconds | None = Field(
        None, gt=0.0, le=10.0, description="also guard commands with isJointsWithinSafetyLimits every this long (s); "
        "none: only when the watchdog is armed and at recovery (over a silent link the call blocks for ur-rtde's "
        "execution timeout)")
    unlock_wait_s: Seconds = Field(5.0, ge=5.0, le=60.0,
                                   description="recovery waits this long after a protective stop (s; UR: ≥ 5)")
    command_latency_periods: int = Field(
        2, ge=0, le=20, description="controller cycles between a command and its effect in the joints read back: "
        "the safety layer plans from the measured joints plus the commands in flight (robot/safe_arm.py)")
    read_calibration: bool = Field(True, description="without calibration: read the arm's factory calibration "
                                   "from the controller's primary interface (port 30001) at connect")
    calibration: DHCalibration | None = None


def calibrated_model(model: DHRobot, calibration: DHCalibration | None) -> DHRobot:
    """``model`` with the factory calibration added (itself when ``None``).

    A calibration that keeps the UR geometry (zero twist deltas, no a1, a4–a6, d2, d3) keeps the
    closed-form IK; any other is a :class:`~scopepilot.robot.dh.DHRobot` with numerical IK.
    """
    if calibration is None:
        return model
    alpha = model.alpha + np.asarray(calibration.delta_alpha)
    a = model.a + np.asarray(calibration.delta_a)
    d = model.d + np.asarray(calibration.delta_d)
    offset = model.offset + np.asarray(calibration.delta_theta)
    cls = URTypeRobot if is_ur_type(alpha, a, d) else DHRobot
    return cls(model.name, alpha, a, d, offset, model.qlim, model.qd_max,
               description=f"{model.description} (factory calibration applied)", home=model.home)


__all__ = ["SERIES", "CONTROLLER_RATE_HZ", "series_of", "DHCalibration", "URDriverOptions", "calibrated_model"]

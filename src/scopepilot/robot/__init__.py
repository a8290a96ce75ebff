"""Robots: D-H models with closed-form and numerical IK, the RCM map, backends and the safety layer."""

from scopepilot.robot.backend import ArmState, BackendError, ConnectionLost, MotionRefused, RobotBackend
from scopepilot.robot.dh import DHRobot, IKSolution, URTypeRobot
from scopepilot.robot.mycobot_pro600 import MyCobotPro600
from scopepilot.robot.rcm import LensState, RcmGeometry, joint_velocity
from scopepilot.robot.registry import ROBOTS, get_robot
from scopepilot.robot.safe_arm import ArmMeasurement, RcmViolation, SafeArm
from scopepilot.robot.safety import MotionPlan, SafetyLayer, SafetyLimits, TissueSurface
from scopepilot.robot.simulated import FaultInjector, SimulatedRobot
from scopepilot.robot.ur3 import UR3

__all__ = [
    "ArmMeasurement", "ArmState", "BackendError", "ConnectionLost", "DHRobot", "FaultInjector", "IKSolution",
    "LensState", "MotionPlan", "MotionRefused", "MyCobotPro600", "ROBOTS", "RcmGeometry", "RcmViolation",
    "RobotBackend", "SafeArm", "SafetyLayer", "SafetyLimits", "SimulatedRobot", "TissueSurface", "UR3",
    "URTypeRobot", "get_robot", "joint_velocity",
]

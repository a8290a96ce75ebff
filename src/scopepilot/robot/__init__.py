"""Robots: D-H models with closed-form IK, the RCM map, backends and the safety layer."""

from scopepilot.robot.backend import RobotBackend
from scopepilot.robot.dh import DHRobot
from scopepilot.robot.mycobot_pro600 import MyCobotPro600
from scopepilot.robot.rcm import LensState, RcmGeometry, joint_velocity
from scopepilot.robot.registry import ROBOTS, get_robot
from scopepilot.robot.safe_arm import RcmViolation, SafeArm
from scopepilot.robot.safety import MotionPlan, SafetyLayer, SafetyLimits
from scopepilot.robot.simulated import SimulatedRobot
from scopepilot.robot.ur3 import UR3

__all__ = [
    "DHRobot", "LensState", "MotionPlan", "MyCobotPro600", "ROBOTS", "RcmGeometry", "RcmViolation",
    "RobotBackend", "SafeArm", "SafetyLayer", "SafetyLimits", "SimulatedRobot", "UR3", "get_robot",
    "joint_velocity",
]

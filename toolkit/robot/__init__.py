"""The robot in the loop (§II inner loop, §IV): Pinocchio model, kinematics, computed torque, contact."""

from .model import ROBOTS, Robot, load_robot
from .loop import RobotOptions, RobotTrace, simulate_robot

__all__ = ["ROBOTS", "Robot", "load_robot", "RobotOptions", "RobotTrace", "simulate_robot"]

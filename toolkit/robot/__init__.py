"""The robot in the loop (§II inner loop, §IV): Pinocchio model, kinematics, computed torque, the
adaptive inner loop, the Panda, contact and admittance, the plant the critic sees.

Names are imported on first use (PEP 562), so ``toolkit.robot.cli_args`` stays cheap to import.
"""

import importlib

__all__ = ["ROBOTS", "Robot", "load_robot", "RobotOptions", "RobotTrace", "simulate_robot"]

_WHERE = {"ROBOTS": "catalog", "Robot": "model", "load_robot": "catalog",
          "RobotOptions": "loop", "RobotTrace": "loop", "simulate_robot": "loop"}


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

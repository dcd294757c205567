"""Optimal critic learning for robot interaction control (Wang, Li, Ge, Lee): ground truth, critics, metrics."""

__version__ = "0.1.0"

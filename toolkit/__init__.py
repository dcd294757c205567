"""Optimal critic learning for robot interaction control (Wang, Li, Ge, Lee): ground truth, critics, metrics."""

from .version import __version__

__all__ = ["__version__"]

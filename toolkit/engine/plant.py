"""The plant of Algorithm 2's loop: what the loop steps between the impedance law (50) and the utility (51).

A plant takes the force command ``f*(k) = -K(k) eta(k) + e(k)`` of every run of a batch and returns
what the learner measures: the force ``f(k)`` it applied over the step and the position ``x(k+1)``.
The loop around it (:func:`toolkit.engine.stepwise.run_plant`) is the same for every plant: the
gain, the exploration factor, (50), the plant, (51), the method's step. Two plants exist:

* :class:`IdealPlant`: the environment (1) itself, ``x(k+1) = Ae(k) x(k) + Be(k) f*(k)``; for a
  compiled method the same loop runs compiled (:func:`toolkit.engine.fused.run_range`), and the two
  agree (tests/test_plant_loop.py);
* the robot in the loop (:class:`toolkit.robot.loop.ArmPlant`): the admittance, the inner loop at
  1 kHz and the arm's dynamics; the learner sees the encoders' forward kinematics and the force sensor.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..model.environment import Environment
from .loop import environment_batch

__all__ = ["Plant", "IdealPlant"]


class Plant(Protocol):
    """What :func:`toolkit.engine.stepwise.run_plant` steps. ``n`` the measured position's size, ``m``
    the force's."""

    n: int
    m: int

    def start(self, x0: np.ndarray) -> np.ndarray:
        """Put every run at ``x0`` (B, n); return the measured position ``x(0)`` (B, n)."""

    def step(self, k: int, f_star: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply the command ``f_star`` (B, m) over step k; return the force applied as the learner
        measures it ``f(k)`` (B, m) and the measured position ``x(k+1)`` (B, n)."""


class IdealPlant:
    """The environment (1): the force applied is the command, ``x(k+1) = Ae(k) x(k) + Be(k) f(k)``,
    measured exactly. ``env.Ae`` (N, n, n), ``env.Be`` (N, n, m) are indexed by the step of the run."""

    def __init__(self, env: Environment):
        self.Ae = np.ascontiguousarray(env.Ae, dtype=float)
        self.Be = np.ascontiguousarray(env.Be, dtype=float)
        self.n, self.m = env.n, env.m
        self._no_reference = np.zeros((self.Ae.shape[0], 0))  # (1) alone: the reference is the loop's
        self.x = np.zeros((1, self.n))

    def start(self, x0: np.ndarray) -> np.ndarray:
        self.x = np.array(x0, dtype=float)
        return self.x

    def step(self, k: int, f_star: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x_next = np.empty_like(self.x)
        environment_batch(self.x, f_star, self.Ae, self.Be, self._no_reference, k, x_next)  # (1), compiled
        self.x = x_next
        return f_star, x_next

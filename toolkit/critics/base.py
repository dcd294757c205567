"""What every method shares: the gain it applies at each step, and, for the compiled critics, the
state and settings the engine runs (:mod:`toolkit.engine.protocol`)."""

from __future__ import annotations

import numpy as np

from ..engine.protocol import CriticKernel, observe_for
from ..errors import InputError

__all__ = ["Method", "CompiledMethod", "refuse_measurement"]


class Method:
    """A policy ``f = -K(k) eta + e`` for a batch of ``batch`` runs, stepped from Python.

    ``gain(k)`` is the gain (B or 1, m, l) applied at step k; ``observe`` receives the transition
    ``eta(k), f(k) -> eta(k+1)`` with its utility ``g(k)`` (51); ``valid`` is False where the
    transition is not one of the system (a reference re-trigger) and must not be learned from.

    Attributes
    ----------
    name : str
        The method's name in the registry.
    batch : int
        The number of runs stepped together.

    References
    ----------
    The utility (51) of the paper, the behaviour policy (43) and the impedance law (52).

    Examples
    --------
    >>> from toolkit import Method
    >>> Method().diagnostics(), Method().exploration_scale()
    ([{}], None)
    """

    name = "method"
    batch = 1

    def gain(self, k: int) -> np.ndarray:
        raise NotImplementedError

    def observe(self, k: int, eta: np.ndarray, f: np.ndarray, g: np.ndarray, eta_next: np.ndarray,
                valid: bool) -> None:
        """Model-based methods ignore the data."""

    def diagnostics(self) -> list[dict]:
        """One dict per run of the batch, for ``summary.json``."""
        return [{} for _ in range(self.batch)]

    def exploration_scale(self) -> np.ndarray | None:
        """The factor (B,) by which each run's next exploration noise (43) is multiplied (the method
        decides its excitation; the run's sigma scales it), or None: the noise as drawn."""
        return None


class CompiledMethod(Method):
    """A method whose state lives in arrays and whose step is compiled: the one step of Algorithm 2.

    The state is a ``NamedTuple`` of :data:`kernel`'s class and the step is compiled
    (:class:`toolkit.engine.protocol.CriticKernel`): the loop of Algorithm 2
    (:func:`toolkit.engine.fused.run_range`, traced or in the ensemble) runs ``kernel.step`` on
    ``state`` and ``settings``; a Python loop (the robot's) steps it with ``observe``. The Python view
    is derived from the kernel: the gain is ``state.K``, the exploration its factor.

    Parameters
    ----------
    state : NamedTuple
        The arrays of the method's state, each with a leading batch axis (``state.K``: (B, m, l)).
    settings : NamedTuple
        The method's settings (validated by the subclass).
    batch : int
        The number of runs B.

    Attributes
    ----------
    kernel : CriticKernel
        The compiled step and exploration of the class.
    K : (B, m, l) ndarray
        The gain now applied.

    Examples
    --------
    >>> from toolkit import CompiledMethod, PaperCritic
    >>> critic = PaperCritic(l=2, m=1, batch=2)
    >>> isinstance(critic, CompiledMethod), critic.K.shape, critic.exploration_scale()
    (True, (2, 1, 2), array([1., 1.]))
    """

    kernel: CriticKernel

    def __init__(self, state, settings, batch: int):
        self.state, self.settings, self.batch = state, settings, batch

    @property
    def K(self) -> np.ndarray:
        return self.state.K

    def gain(self, k: int) -> np.ndarray:
        return self.state.K

    def observe(self, k, eta, f, g, eta_next, valid):
        """The kernel's step for every run (:func:`toolkit.engine.protocol.observe`); a non-finite
        measurement is refused with an :class:`InputError`."""
        if not valid:
            return
        if not observe_for(self.state)(k, eta, f, g, eta_next, self.state, self.settings):
            refuse_measurement(k, eta, f, g, eta_next)

    def exploration_scale(self) -> np.ndarray | None:
        """The kernel's exploration factor (B,) of each run's next noise, or None for a kernel without one."""
        exploration = self.kernel.exploration
        if exploration is None:
            return None
        return np.array([exploration(self.state, b) for b in range(self.batch)])


def refuse_measurement(k: int, eta, f, g, eta_next) -> None:
    """A learning method refuses a non-finite measurement instead of learning NaN from it."""
    for name, value in (("eta(k) = [x; p]", eta), ("f(k)", f), ("g(k)", g), ("eta(k+1) = [x; p]", eta_next)):
        if not np.all(np.isfinite(value)):
            raise InputError(f"measurement {name} at step {k}: expected finite numbers, got {np.asarray(value).tolist()}")

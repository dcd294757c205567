"""Errors the toolkit raises: bad input names the argument; a divergence names the step."""

__all__ = ["InputError", "DivergenceError"]


class InputError(ValueError):
    """An argument is malformed: the message names it, what was expected and what was given."""


class DivergenceError(RuntimeError):
    """A simulation left the region where its numbers mean anything (non-finite or exploding state).

    ``step`` is the time step at which it was detected, ``reason`` says what was seen and ``state_size``
    (when known) is the size of the state there (its largest entry in absolute value).
    """

    def __init__(self, step: int, reason: str, state_size: float | None = None):
        self.step = int(step)
        self.reason = reason
        self.state_size = None if state_size is None else float(state_size)
        size = "" if state_size is None else f" (state size max|eta| = {self.state_size:.3g})"
        super().__init__(f"diverged at step {step}{size}: {reason}")

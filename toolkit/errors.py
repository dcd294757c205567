"""Errors the toolkit raises: bad input names the argument; a divergence names the step."""

__all__ = ["InputError", "DivergenceError"]


class InputError(ValueError):
    """An argument is malformed: the message names it, what was expected and what was given."""


class DivergenceError(RuntimeError):
    """A simulation left the region where its numbers mean anything (non-finite or exploding state).

    ``step`` is the time step at which it was detected and ``reason`` says what was seen.
    """

    def __init__(self, step: int, reason: str):
        self.step = int(step)
        self.reason = reason
        super().__init__(f"diverged at step {step}: {reason}")

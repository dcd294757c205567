"""Errors the toolkit raises: bad input names the argument; a divergence names the step."""

__all__ = ["InputError", "DivergenceError"]


class InputError(ValueError):
    """An argument is malformed: the message names it, what was expected and what was given.

    A ``ValueError``, so code that catches those catches it too.

    Parameters
    ----------
    message : str
        ``"<argument>: expected <what>, got <value>"``.

    Examples
    --------
    >>> from toolkit import InputError, build_scenario
    >>> try:
    ...     build_scenario("nowhere")
    ... except InputError as error:
    ...     print(error)
    scenario: expected one of ['episodic', 'paper'], got 'nowhere'
    """


class DivergenceError(RuntimeError):
    """A simulation left the region where its numbers mean anything (non-finite or exploding state).

    Parameters
    ----------
    step : int
        The time step at which it was detected.
    reason : str
        What was seen.
    state_size : float or None, optional
        The size of the state there (its largest entry in absolute value), when known.

    Attributes
    ----------
    step : int
        The step.
    reason : str
        What was seen.
    state_size : float or None
        The size of the state.

    Examples
    --------
    >>> from toolkit import DivergenceError
    >>> error = DivergenceError(11, "the position is beyond 1e100", state_size=4e109)
    >>> print(error)
    diverged at step 11 (state size max|eta| = 4e+109): the position is beyond 1e100
    >>> error.step
    11
    """

    def __init__(self, step: int, reason: str, state_size: float | None = None):
        self.step = int(step)
        self.reason = reason
        self.state_size = None if state_size is None else float(state_size)
        size = "" if state_size is None else f" (state size max|eta| = {self.state_size:.3g})"
        super().__init__(f"diverged at step {step}{size}: {reason}")

    def __reduce__(self):  # pickled by its fields: a worker process's error reaches its parent whole
        return (type(self), (self.step, self.reason, self.state_size))

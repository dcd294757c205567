"""Named scenarios of Section IV (``paper``, ``episodic``) and the per-method defaults that reach the targets."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from ..validation import as_matrix, as_vector, check_memory, check_nonnegative_int, check_positive
from .augmented import AugmentedProblem, Weights, augment
from .environment import Environment, bytes_per_step, from_csv, paper_profile
from .reference import Reference

__all__ = ["ScenarioSpec", "Scenario", "SCENARIOS", "build_scenario"]


@dataclass(frozen=True)
class ScenarioSpec:
    """Everything a run needs besides the method. Choices the paper leaves open are fields here.

    Parameters
    ----------
    name : str
        The scenario's name (a key of :data:`SCENARIOS`).
    steps : int
        Number of steps N.
    U, G : float or array_like, optional
        The reference generator (46): ``U`` 0.99, ``G`` 1 (Section IV).
    x0 : float or array_like, optional
        The initial position ``x(0)``, 0.4 m.
    p0 : float or array_like, optional
        The reference's initial state, 0.4: with ``G = 1`` the reference starts where the arm starts.
    S1, R1 : float or array_like, optional
        The weights of (44): 1 and 0.2 (the first case of Section IV).
    sample_time : float, optional
        0.1 s: 500 steps are the 50 s of Fig. 8 (the paper gives no sample time).
    retrigger : int or None, optional
        ``episodic`` sets ``p`` back to ``p0`` every 300 steps so that K2 stays excited (None: never).
    warmup : int, optional
        Steps excluded from the gain-error and suboptimality statistics (at most half the run), 50.
    env_file : str or None, optional
        A CSV environment (:func:`toolkit.model.environment.from_csv`) in place of (53).

    Examples
    --------
    >>> from toolkit.model.scenarios import SCENARIOS
    >>> SCENARIOS["episodic"].steps, SCENARIOS["episodic"].retrigger
    (26000, 300)
    """

    name: str
    steps: int
    U: object = 0.99
    G: object = 1.0
    x0: object = 0.4
    p0: object = 0.4
    S1: object = 1.0
    R1: object = 0.2
    sample_time: float = 0.1
    retrigger: int | None = None
    warmup: int = 50
    env_file: str | None = None


SCENARIOS = {
    "paper": ScenarioSpec(name="paper", steps=500, warmup=50),
    "episodic": ScenarioSpec(name="episodic", steps=26000, retrigger=300, warmup=500),
}


@dataclass(frozen=True)
class Scenario:
    """A built scenario: its spec and the environment, reference, weights and problem made from it.

    Attributes
    ----------
    spec : ScenarioSpec
        The settings it was built from.
    env : Environment
        The environment (1).
    ref : Reference
        The reference generator (46).
    weights : Weights
        The weights of (44).
    problem : AugmentedProblem
        The augmented problem (47)-(49).
    x0 : ndarray
        The initial position ``x(0)``.

    Examples
    --------
    >>> from toolkit import build_scenario
    >>> scenario = build_scenario("paper", steps=50)
    >>> scenario.steps, scenario.problem.l
    (50, 2)
    """
    spec: ScenarioSpec
    env: Environment
    ref: Reference
    weights: Weights
    problem: AugmentedProblem
    x0: np.ndarray

    @property
    def steps(self) -> int:
        return self.env.steps


def build_scenario(name: str, *, steps: int | None = None, env_file: str | None = None, S1=None, R1=None,
                   x0=None, p0=None, U=None, G=None, sample_time: float | None = None, retrigger: int | None = None,
                   warmup: int | None = None) -> Scenario:
    """The named scenario (:data:`SCENARIOS`) with any of its :class:`ScenarioSpec` fields replaced.

    ``None`` keeps the scenario's value. With ``env_file`` the file's rows replace the environment and
    set the number of steps; the scenario keeps the rest (reference, re-triggering, initial state). A
    warm-up longer than half the run is cut to half.

    Parameters
    ----------
    name : str
        ``"paper"`` (500 steps of (53)) or ``"episodic"`` (26000 steps, re-triggered every 300).
    steps : int, optional
        Number of steps (not with ``env_file``, whose rows set it).
    env_file : str, optional
        A CSV environment (:func:`toolkit.model.environment.from_csv`).
    S1, R1, x0, p0, U, G : float or nested list, optional
        The fields of :class:`ScenarioSpec` (numbers, or nested lists for matrices).
    sample_time, retrigger, warmup : optional
        The fields of :class:`ScenarioSpec`.

    Returns
    -------
    Scenario
        The environment, reference, weights and augmented problem (47)-(49).

    Raises
    ------
    InputError
        If the name is unknown, a value is malformed, the weights or the environment make the gain
        errors 0/0 (``S1 = 0``, ``Be(k) = 0``, ``Ae(k) = 0``), or the run would not fit in memory.

    Examples
    --------
    >>> from toolkit import build_scenario
    >>> scenario = build_scenario("paper", steps=50, R1=0.01)
    >>> scenario.steps, float(scenario.weights.R1[0, 0]), scenario.spec.warmup
    (50, 0.01, 25)
    """
    if name not in SCENARIOS:
        raise InputError(f"scenario: expected one of {sorted(SCENARIOS)}, got {name!r}")
    given = dict(steps=steps, env_file=env_file, S1=S1, R1=R1, x0=x0, p0=p0, U=U, G=G, sample_time=sample_time,
                 retrigger=retrigger, warmup=warmup)
    spec = replace(SCENARIOS[name], **{k: v for k, v in given.items() if v is not None})
    check_positive("sample_time", spec.sample_time)
    if spec.env_file is not None:
        env = from_csv(spec.env_file)
        if steps is not None and steps != env.steps:  # the file's rows set the steps: never a silent relabel
            raise InputError(f"steps: the environment file {spec.env_file!r} sets the number of steps ({env.steps} "
                             f"rows); expected no steps or {env.steps}, got {steps!r}")
        spec = replace(spec, steps=env.steps)
    else:
        steps = check_nonnegative_int("steps", spec.steps, minimum=1)
        check_memory("steps", steps, steps * bytes_per_step(1, as_matrix("U", spec.U).shape[0], 1))
        env = paper_profile(steps)
    warmup = check_nonnegative_int("warmup", spec.warmup)
    if warmup > env.steps // 2:  # a short run keeps at least half its steps in the statistics
        spec = replace(spec, warmup=env.steps // 2)
    U = as_matrix("U", spec.U)
    G = as_matrix("G", spec.G, shape=(env.n, U.shape[0]))
    ref = Reference(U=U, G=G, p0=as_vector("p0", spec.p0), retrigger=spec.retrigger)
    weights = Weights(S1=spec.S1, R1=spec.R1)
    x0 = as_vector("x0", spec.x0)
    if x0.shape != (env.n,):
        raise InputError(f"x0: expected {env.n} entries to match the environment, got {x0.shape[0]}")
    _check_metrics_defined(env, weights)
    return Scenario(spec=spec, env=env, ref=ref, weights=weights, problem=augment(env, ref, weights), x0=x0)


PRECISION = float(np.finfo(float).eps)
"""The rounding of double precision: a quantity below it relative to its scale is 0 in every sum it enters."""


def _check_metrics_defined(env: Environment, weights: Weights) -> None:
    """Refuse the weights and environments for which the study's metrics are 0/0, judged relative to the
    problem's own scale (the weights matter only through their ratio; ``Ae`` is a factor of the state).

    With ``S1 = 0`` the cost (44) is minimised by ``f = 0``: every optimal gain is 0, so the relative
    gain errors ``|K - K*| / |K*|`` and the frozen suboptimality ``J(K) / J(K_dare) - 1`` (``J(K_dare) = 0``)
    are undefined; an ``S1`` below :data:`PRECISION` x ``R1`` (in norm) is 0 at double precision in the
    Riccati sum ``R1 + B' P B`` (and an ``R1`` below ``PRECISION`` x ``S1`` is the singular ``R1 = 0``).
    With ``Be(k) = 0`` the force has no effect at step k and ``K*(k) = 0`` likewise: the force's effect on
    the cost, ``|Be(k)|^2 |S1| / |R1|``, must reach :data:`PRECISION`. With ``Ae(k) = 0`` the position
    does not carry to the next step and the optimal ``K1*(k) = 0``: ``|Ae(k)|`` must reach ``PRECISION``.
    """
    s1 = float(np.linalg.norm(weights.S1, 2))
    r1 = float(np.linalg.norm(weights.R1, 2))
    if not s1 > PRECISION * r1:
        raise InputError(f"S1: expected a tracking weight that is not 0 beside R1 at double precision (|S1| > "
                         f"{PRECISION:.3g} |R1|; with S1 = 0 the optimal gain is 0 and the gain errors and the frozen "
                         f"suboptimality are 0/0), got |S1| = {s1:.3g} beside |R1| = {r1:.3g}")
    if not r1 > PRECISION * s1:
        raise InputError(f"R1: expected a force weight that is not 0 beside S1 at double precision (|R1| > "
                         f"{PRECISION:.3g} |S1|), got |R1| = {r1:.3g} beside |S1| = {s1:.3g}")
    steps = env.steps
    with np.errstate(under="ignore", over="ignore"):
        effect = np.linalg.norm(env.Be.reshape(steps, -1), axis=1) ** 2 * (s1 / r1)
        carry = np.linalg.norm(env.Ae.reshape(steps, -1), axis=1)
    weak = np.flatnonzero(~(effect >= PRECISION))
    if weak.size:
        k = int(weak[0])
        raise InputError(f"Be: expected a force that acts at every step (|Be(k)|^2 |S1| / |R1| >= {PRECISION:.3g}; "
                         f"with Be(k) = 0 the force has no effect, the optimal gain is 0 and its relative error 0/0), "
                         f"got {effect[k]:.3g} at {weak.size} steps, the first {k} (Be = {env.Be[k].tolist()})")
    still = np.flatnonzero(~(carry >= PRECISION))
    if still.size:
        k = int(still[0])
        raise InputError(f"Ae: expected |Ae(k)| >= {PRECISION:.3g} at every step (with Ae(k) = 0 the position does "
                         f"not carry to the next step, the optimal K1 is 0 and its relative error 0/0), got "
                         f"{carry[k]:.3g} at {still.size} steps, the first {k}")

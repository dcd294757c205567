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

    * ``sample_time`` 0.1 s: 500 steps are the 50 s of Fig. 8 (the paper gives no sample time).
    * ``p0`` 0.4: with ``G = 1`` the reference starts where the arm starts, ``x(0) = 0.4`` m.
    * ``retrigger``: ``episodic`` sets ``p`` back to ``p0`` every 300 steps so that K2 stays excited.
    * ``warmup``: steps excluded from the gain-error and suboptimality statistics (at most half the run).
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
    """The named scenario (:data:`SCENARIOS`) with any of its :class:`ScenarioSpec` fields replaced;
    ``None`` keeps the scenario's value.

    With ``env_file`` (a CSV, :func:`toolkit.model.environment.from_csv`) the file's rows replace the
    environment and set the number of steps; the scenario keeps the rest (reference, re-triggering,
    initial state). ``S1``, ``R1``, ``x0``, ``p0``, ``U``, ``G`` take numbers or nested lists (matrices).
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

"""A seeded family of tasks: environments (1), weights (44) and initial states drawn from plausible contacts.

Every task is the paper's contact model behind (53) with its coefficients drawn at random: a damper
``D(k)`` (diagonal, one damping per axis) in parallel with a spring ``Ks`` and driven through a force
gain ``F``, integrated by Euler's step::

    Ae(k) = I - D(k)^-1 Ks,     Be(k) = -D(k)^-1 F,
    Ks = 0.004 diag(sqrt s) C_s diag(sqrt s),   F = 0.01 diag(sqrt g) C_f diag(sqrt g),

with ``C = [[1, rho], [rho, 1]]`` the coupling of two axes (``C = 1`` for n = 1). For n = 1 with
``s = g = 1`` this is (53): ``Ae = 1 - 0.004 / d``, ``Be = -0.01 / d``. The damping of axis i is

.. math::

    d_i(k) = d_0 \\, e^{\\delta_i k / N} \\, (1 + a_i \\sin(2 \\pi k / T_i + \\phi_i)) \\, c(k) \\, r(k)

a sine of period ``T_i`` (slow or fast variation), amplitude ``a_i`` and phase ``phi_i`` around a mean
``d_0`` that drifts by the factor ``e^delta`` over the N steps; ``c(k)`` an abrupt step of the
damping by a factor at one step (some tasks), ``r(k)`` a ramp from 1 to a factor over a window (some
tasks). (53) is the member ``d_0 = 0.11``, ``a = 1/1.1``, ``T = 2 pi / 5e-4 = 12 566``, ``phi = 0``,
no drift, step or ramp.

Because ``Ks`` is symmetric positive definite and ``D > 0``, ``D^-1 Ks`` has real positive eigenvalues,
so every frozen ``Ae(k)`` has real eigenvalues below 1 (the contact is passive). A draw is redrawn
(from the same generator) while an eigenvalue of some ``Ae(k)`` falls below :attr:`TaskFamily.ae_floor`:
there ``Ks / D`` times the sample time exceeds ``1 - ae_floor``, where Euler's step of a stiff contact
stops being a model of it. ``Task.draws`` counts the draws.

The reference (46) is the paper's (``U = 0.99 I``, ``G = I``), re-triggered every
:attr:`TaskFamily.retrigger` steps, with ``x(0) = p(0)`` (the arm starts on the reference, as in §IV)
and ``p(0)`` drawn per axis; the weights are ``S1 = s1 I``, ``R1 = r1 I``. Task ``i`` of the family
``family_seed`` is drawn from ``np.random.default_rng([family_seed, i])`` alone: the same task on any
machine and in any order, independent of the global generator and of the other tasks.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from ..errors import InputError
from ..validation import check_nonnegative_int
from .augmented import Weights, augment
from .environment import Environment
from .reference import Reference
from .scenarios import Scenario, ScenarioSpec

__all__ = ["TaskFamily", "Task", "draw_task", "draw_tasks", "NOISE_SEED_BASE"]

NOISE_SEED_BASE = 1_000_000
"""Each task's exploration-noise seeds start at ``NOISE_SEED_BASE + draw``: above the evaluation seeds
0-19 and the tuning seeds 1000-1009 of :mod:`toolkit.study.tune`, so no task reuses their noise."""

_RANGES = ("period", "amplitude", "drift", "step_factor", "step_at", "ramp_factor", "ramp_length", "stiffness",
           "force_gain", "coupling", "force_coupling", "S1", "R1", "p0")
_LOG = ("period", "step_factor", "ramp_factor", "stiffness", "force_gain", "S1", "R1")
"""The ranges drawn log-uniformly (scale factors and weights: x0.5 as likely as x2); the others uniformly."""


@dataclass(frozen=True)
class TaskFamily:
    """The distribution of tasks; every range is ``(low, high)``, drawn as the module docstring says.

    Parameters
    ----------
    steps, retrigger, warmup : int, optional
        6000, 300, 500: the run, the re-trigger period of p and the steps left out of the statistics
        (as ``episodic``); the warm-up at most half the run.
    two_axis_fraction : float, optional
        0.25: the probability of a task with n = 2 coupled axes (else n = 1).
    damping_mean : float, optional
        0.11: ``d_0`` ((53)'s mean damping).
    period : (float, float), optional
        1250-31000 steps (log-uniform; (53): 12 566); the phase is uniform in [0, 2 pi).
    amplitude : (float, float), optional
        0.1-0.95 ((53): 0.909).
    drift : (float, float), optional
        -0.7..0.7: ``delta``, the log of the mean's factor over the run (up to x2 either way).
    step_probability, step_factor, step_at : optional
        0.5, 0.3-3 (log-uniform), 0.2-0.8 of the run: the abrupt step of the damping.
    ramp_probability, ramp_factor, ramp_length : optional
        0.25, 0.5-2 (log-uniform), 200-2000 steps (at most the run), starting uniformly where it ends
        within the run.
    stiffness, force_gain : (float, float), optional
        0.5-2 (log-uniform, per axis): ``s``, ``g``.
    coupling, force_coupling : (float, float), optional
        -0.5..0.5 and -0.3..0.3: ``rho`` of ``C_s`` and ``C_f`` (n = 2).
    S1, R1 : (float, float), optional
        0.5-2, 0.01-1 (log-uniform): the weights of (44).
    p0 : (float, float), optional
        0.2-0.6 per axis: the reference's start, and the arm's.
    ae_floor : float, optional
        0.2: the smallest eigenvalue of a frozen ``Ae(k)`` (the rejection rule of the module docstring).
    max_draws : int, optional
        200: the draws tried before the rejection rule gives up.

    Raises
    ------
    InputError
        If a setting is out of its range (the message names it and the range).

    Examples
    --------
    >>> from toolkit import TaskFamily
    >>> family = TaskFamily(steps=1000, warmup=100)
    >>> family.steps, family.R1
    (1000, (0.01, 1.0))
    """

    steps: int = 6000
    retrigger: int = 300
    warmup: int = 500
    two_axis_fraction: float = 0.25
    damping_mean: float = 0.11
    period: tuple = (1250.0, 31000.0)
    amplitude: tuple = (0.1, 0.95)
    drift: tuple = (-0.7, 0.7)
    step_probability: float = 0.5
    step_factor: tuple = (0.3, 3.0)
    step_at: tuple = (0.2, 0.8)
    ramp_probability: float = 0.25
    ramp_factor: tuple = (0.5, 2.0)
    ramp_length: tuple = (200.0, 2000.0)
    stiffness: tuple = (0.5, 2.0)
    force_gain: tuple = (0.5, 2.0)
    coupling: tuple = (-0.5, 0.5)
    force_coupling: tuple = (-0.3, 0.3)
    S1: tuple = (0.5, 2.0)
    R1: tuple = (0.01, 1.0)
    p0: tuple = (0.2, 0.6)
    ae_floor: float = 0.2
    max_draws: int = 200

    def __post_init__(self):
        """Every parameter checked once, here; the error names it and its expected range."""
        steps = check_nonnegative_int("TaskFamily.steps", self.steps, minimum=2)
        check_nonnegative_int("TaskFamily.retrigger", self.retrigger, minimum=2)
        warmup = check_nonnegative_int("TaskFamily.warmup", self.warmup)
        if warmup > steps // 2:
            raise InputError(f"TaskFamily.warmup: expected at most half the steps ({steps // 2}), got {warmup}")
        check_nonnegative_int("TaskFamily.max_draws", self.max_draws, minimum=1)
        for name in ("two_axis_fraction", "step_probability", "ramp_probability"):
            _unit(name, getattr(self, name))
        if not (isinstance(self.damping_mean, (int, float)) and math.isfinite(self.damping_mean)
                and self.damping_mean > 0):
            raise InputError(f"TaskFamily.damping_mean: expected a positive number, got {self.damping_mean!r}")
        if not (isinstance(self.ae_floor, (int, float)) and -1.0 < self.ae_floor < 1.0):
            raise InputError(f"TaskFamily.ae_floor: expected a number in (-1, 1), got {self.ae_floor!r}")
        bounds = {"amplitude": (0.0, 1.0, "in [0, 1) (the damping stays positive)"),
                  "step_at": (0.0, 1.0, "fractions of the run in [0, 1]"),
                  "coupling": (-1.0, 1.0, "in (-1, 1) (Ks positive definite)"),
                  "force_coupling": (-1.0, 1.0, "in (-1, 1) (F invertible)"),
                  "p0": (0.0, math.inf, "positive (a reference to track)")}
        for name in _RANGES:
            value = getattr(self, name)
            try:
                low, high = (float(v) for v in value)
            except (TypeError, ValueError):
                raise InputError(f"TaskFamily.{name}: expected a range (low, high) of two numbers, got {value!r}") from None
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise InputError(f"TaskFamily.{name}: expected finite low <= high, got {value!r}")
            if name in _LOG and low <= 0:
                raise InputError(f"TaskFamily.{name}: expected a positive range (drawn log-uniformly), got {value!r}")
            if name in bounds:
                lo, hi, what = bounds[name]
                open_ends = name in ("coupling", "force_coupling")
                ok = (lo < low and high < hi) if open_ends else (
                    (lo <= low and high < hi) if name == "amplitude" else
                    (lo < low) if name == "p0" else (lo <= low and high <= hi))
                if not ok:
                    raise InputError(f"TaskFamily.{name}: expected {what}, got {value!r}")
            object.__setattr__(self, name, (low, high))
        if self.ramp_length[0] < 1:
            raise InputError(f"TaskFamily.ramp_length: expected at least 1 step, got {self.ramp_length!r}")
        if self.period[0] < 2:
            raise InputError(f"TaskFamily.period: expected periods of at least 2 steps, got {self.period!r}")

    def task(self, family_seed: int, index: int) -> "Task":
        return draw_task(self, family_seed, index)


def _unit(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise InputError(f"TaskFamily.{name}: expected a probability in [0, 1], got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Task:
    """One task of a :class:`TaskFamily`: the drawn coefficients (tuples: one entry per axis), enough
    to rebuild its environment and scenario. ``step_at`` / ``ramp_start`` are ``None`` without a step
    / ramp (their factors then 1). Invariant: every frozen ``Ae(k)`` has eigenvalues in
    ``[family.ae_floor, 1)``."""

    family: TaskFamily = field(repr=False)
    family_seed: int
    index: int
    draws: int
    n: int
    period: tuple
    amplitude: tuple
    phase: tuple
    drift: tuple
    stiffness: tuple
    force_gain: tuple
    coupling: float
    force_coupling: float
    step_at: int | None
    step_factor: float
    ramp_start: int | None
    ramp_length: int
    ramp_factor: float
    S1: float
    R1: float
    p0: tuple
    noise_offset: int = 0

    @property
    def name(self) -> str:
        return f"family{self.family_seed}-task{self.index}"

    @property
    def noise_seed(self) -> int:
        """The first exploration-noise seed of the task (:data:`NOISE_SEED_BASE` plus a draw)."""
        return NOISE_SEED_BASE + self.noise_offset

    def damping(self) -> np.ndarray:
        """``d(k)`` of shape (N, n): the formula of the module docstring."""
        N = self.family.steps
        k = np.arange(N, dtype=float)[:, None]
        T, a, phi, delta = (np.asarray(v, dtype=float) for v in (self.period, self.amplitude, self.phase, self.drift))
        d = self.family.damping_mean * np.exp(delta * k / N) * (1.0 + a * np.sin(2.0 * np.pi * k / T + phi))
        if self.step_at is not None:
            d[self.step_at:] *= self.step_factor  # c(k): the abrupt step
        if self.ramp_start is not None:  # r(k): geometric from 1 to the factor over the window
            frac = np.clip((k[:, 0] - self.ramp_start) / self.ramp_length, 0.0, 1.0)
            d *= (self.ramp_factor ** frac)[:, None]
        return d

    def environment(self) -> Environment:
        """(1): ``Ae(k) = I - D(k)^-1 Ks``, ``Be(k) = -D(k)^-1 F``."""
        Ks, F = _coupled(0.004, self.stiffness, self.coupling), _coupled(0.01, self.force_gain, self.force_coupling)
        inv_d = 1.0 / self.damping()
        Ae = np.eye(self.n) - inv_d[:, :, None] * Ks[None]
        Be = -inv_d[:, :, None] * F[None]
        return Environment(Ae, Be, name=self.name)

    def scenario(self) -> Scenario:
        """The task as a :class:`toolkit.model.scenarios.Scenario` every command of the toolkit runs."""
        fam, n = self.family, self.n
        eye = np.eye(n)
        p0 = np.asarray(self.p0, dtype=float)
        spec = ScenarioSpec(name=self.name, steps=fam.steps, U=0.99 * eye, G=eye, x0=p0, p0=p0, S1=self.S1 * eye,
                            R1=self.R1 * eye, retrigger=fam.retrigger, warmup=fam.warmup)
        env = self.environment()
        ref = Reference(U=0.99 * eye, G=eye, p0=p0, retrigger=fam.retrigger)
        weights = Weights(S1=self.S1 * eye, R1=self.R1 * eye)
        return Scenario(spec=spec, env=env, ref=ref, weights=weights, problem=augment(env, ref, weights), x0=p0.copy())

    def parameters(self) -> dict:
        """The task's coefficients as scalars (the slowest axis's period, the mean over axes of the
        rest), for tables and the pass/fail figures."""
        return {"n": self.n, "period": float(min(self.period)), "amplitude": float(np.mean(self.amplitude)),
                "drift": float(np.mean(self.drift)), "step_factor": self.step_factor, "ramp_factor": self.ramp_factor,
                "stiffness": float(np.mean(self.stiffness)), "force_gain": float(np.mean(self.force_gain)),
                "S1": self.S1, "R1": self.R1, "S1_over_R1": self.S1 / self.R1, "p0": float(np.mean(self.p0)),
                "coupling": self.coupling}

    def record(self) -> dict:
        """Everything drawn, JSON-ready (the family's settings under ``family``)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "family"}
        out["family"] = asdict(self.family)
        out["name"], out["noise_seed"] = self.name, self.noise_seed
        return out


def _coupled(scale: float, gains, rho: float) -> np.ndarray:
    """``scale diag(sqrt g) C diag(sqrt g)``, ``C = [[1, rho], [rho, 1]]`` (1 x 1: ``scale g``)."""
    root = np.sqrt(np.asarray(gains, dtype=float))
    n = root.size
    C = np.eye(n) + rho * (np.ones((n, n)) - np.eye(n))
    return scale * root[:, None] * C * root[None, :]


def _draw(rng, low_high, log: bool, size=None):
    low, high = low_high
    if log:
        return np.exp(rng.uniform(math.log(low), math.log(high), size))
    return rng.uniform(low, high, size)


def _axes(values) -> tuple:
    return tuple(float(v) for v in np.atleast_1d(values))


def draw_task(family: TaskFamily, family_seed: int, index: int) -> Task:
    """Task ``index`` of the family ``family_seed``: drawn from ``default_rng([family_seed, index])``.

    Raises :class:`toolkit.errors.InputError` for a negative seed or index, or when ``family.max_draws``
    draws all break the rejection rule (the family's ranges leave almost no passive contact)."""
    if not isinstance(family, TaskFamily):
        raise InputError(f"family: expected a TaskFamily, got {type(family).__name__}")
    family_seed = check_nonnegative_int("family_seed", family_seed)
    index = check_nonnegative_int("index", index)
    rng = np.random.default_rng([family_seed, index])
    f = family
    for draw in range(1, f.max_draws + 1):
        n = 2 if rng.uniform() < f.two_axis_fraction else 1
        has_step, has_ramp = rng.uniform() < f.step_probability, rng.uniform() < f.ramp_probability
        ramp_length = min(int(round(_draw(rng, f.ramp_length, False))), f.steps)  # a short run: the whole run
        task = Task(
            family=f, family_seed=family_seed, index=index, draws=draw, n=n,
            period=_axes(_draw(rng, f.period, True, n)), amplitude=_axes(_draw(rng, f.amplitude, False, n)),
            phase=_axes(rng.uniform(0.0, 2.0 * np.pi, n)), drift=_axes(_draw(rng, f.drift, False, n)),
            stiffness=_axes(_draw(rng, f.stiffness, True, n)), force_gain=_axes(_draw(rng, f.force_gain, True, n)),
            coupling=float(_draw(rng, f.coupling, False)) if n == 2 else 0.0,
            force_coupling=float(_draw(rng, f.force_coupling, False)) if n == 2 else 0.0,
            step_at=int(round(f.steps * _draw(rng, f.step_at, False))) if has_step else None,
            step_factor=float(_draw(rng, f.step_factor, True)) if has_step else 1.0,
            ramp_start=int(rng.integers(0, max(1, f.steps - ramp_length + 1))) if has_ramp else None,
            ramp_length=ramp_length, ramp_factor=float(_draw(rng, f.ramp_factor, True)) if has_ramp else 1.0,
            S1=float(_draw(rng, f.S1, True)), R1=float(_draw(rng, f.R1, True)),
            p0=_axes(_draw(rng, f.p0, False, n)), noise_offset=int(rng.integers(0, 2**30)))
        if _passive_floor(task) >= f.ae_floor:
            return task
    raise InputError(f"family: {f.max_draws} draws of task {index} (family seed {family_seed}) all have a frozen Ae "
                     f"eigenvalue below ae_floor = {f.ae_floor}; widen the damping or narrow the stiffness ranges")


def _passive_floor(task: Task) -> float:
    """The smallest eigenvalue of any frozen ``Ae(k)`` (real: ``D^-1 Ks`` is similar to an SPD matrix)."""
    Ae = task.environment().Ae
    if task.n == 1:
        return float(Ae.min())
    return float(np.linalg.eigvals(Ae).real.min())


def draw_tasks(family: TaskFamily, family_seed: int, count: int, start: int = 0) -> list[Task]:
    """The tasks numbered ``start`` to ``start + count - 1`` of the family ``family_seed``.

    Task i depends only on ``(family, family_seed, i)``, so any slice of a family can be drawn alone.

    Parameters
    ----------
    family : TaskFamily
        The distribution.
    family_seed : int
        The seed of the family.
    count : int
        Number of tasks (at least 1).
    start : int, optional
        Index of the first task (0).

    Returns
    -------
    list of Task
        The drawn coefficients of each task, enough to rebuild its environment and scenario.

    Raises
    ------
    InputError
        If ``count`` or ``start`` is not a non-negative integer (``count`` at least 1).

    Examples
    --------
    >>> from toolkit import TaskFamily, draw_tasks
    >>> family = TaskFamily(steps=100, warmup=10)
    >>> tasks = draw_tasks(family, family_seed=7, count=3)
    >>> [t.index for t in tasks], draw_tasks(family, 7, 1, start=2)[0] == tasks[2]
    ([0, 1, 2], True)
    """
    count = check_nonnegative_int("count", count, minimum=1)
    start = check_nonnegative_int("start", start)
    return [draw_task(family, family_seed, i) for i in range(start, start + count)]


def with_options(family: TaskFamily = TaskFamily(), **options) -> TaskFamily:
    """The family with some parameters replaced (unknown names refused, naming them)."""
    known = {f.name for f in fields(TaskFamily)}
    unknown = sorted(set(options) - known)
    if unknown:
        raise InputError(f"TaskFamily: unknown parameters {unknown}; expected some of {sorted(known)}")
    return replace(family, **options)

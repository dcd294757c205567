"""The methods by name: how each is built, its parameters and their defaults, and the exploration
noise its runs use by default. Adding a method is its module plus one entry of :data:`METHODS`."""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import InputError
from ..truth.riccati import frozen_dare, q_matrix
from ..validation import check_nonnegative_int, check_positive
from .base import Method
from .baselines import IndirectMethod, LQRMethod, TimeInvariantMethod
from .drift import DriftCritic
from .lstdq import LSTDQCritic
from .paper import PaperCritic
from .self_tuning import SelfTuningCritic

__all__ = ["MethodSpec", "METHODS", "ALIASES", "NAMES", "RECOMMENDED", "PROPOSED", "OPTIMUM", "FROZEN", "names", "help_text",
           "resolve", "spec", "defaults", "check_params", "make"]


@dataclass(frozen=True)
class MethodSpec:
    """One method of the registry (:data:`METHODS`): how to build it, its defaults and its tuning space.

    Attributes
    ----------
    name : str
        The method's name (the CLI's choice).
    summary : str
        One line on what it is.
    build : callable
        ``build(scenario, truth, batch, params)`` makes the method for a batch of runs (``truth`` is
        the scenario's :class:`toolkit.truth.ground_truth.GroundTruth`, needed by the model-based ones
        only).
    defaults : dict
        Its parameters.
    default_noise : float
        The standard deviation of (43) its runs use when the run does not set one (the noise is a
        setting of the run, never of the method).
    learns : bool
        Whether it learns from the data.
    matrix_params : tuple of str
        The parameters that take matrices (``H0``).
    search : dict
        The tuning protocol's search space (``occ tune``: every free parameter, the noise included,
        as ``(low, high, log)``).
    domains : dict
        The values each parameter may take (a range must lie inside).
    kind : str
        ``"critic"`` (model-free, learns a Q-function), ``"identification"`` (learns a model of the
        environment) or ``"model"`` (the model known: learns nothing).
    label : str
        The few words ``occ --help`` shows beside the name.

    Examples
    --------
    >>> from toolkit.critics.registry import spec
    >>> lqr = spec("lqr")
    >>> lqr.kind, lqr.learns, lqr.default_noise
    ('model', False, 0.0)
    """

    name: str
    summary: str
    build: Callable
    defaults: dict
    default_noise: float
    learns: bool
    matrix_params: tuple = field(default=())
    search: dict = field(default_factory=dict)
    domains: dict = field(default_factory=dict)
    kind: str = "critic"
    label: str = ""

    @property
    def parameters(self) -> set:
        return set(self.defaults) | set(self.matrix_params)


def _signature_defaults(cls) -> dict:
    """A method's parameters: the keyword-only arguments of its constructor (those before the ``*`` are the
    problem's dimensions and matrices, which the build supplies), each with its default; a matrix parameter
    (default None, such as ``H0``) is not among them: see ``MethodSpec.matrix_params``."""
    return {k: p.default for k, p in inspect.signature(cls.__init__).parameters.items()
            if p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is not None}


def _critic(cls):
    return lambda sc, truth, batch, params: cls(sc.problem.l, sc.problem.m, batch=batch, **_initial_h(params, sc))


def _initial_h(params: dict, sc) -> dict:
    """``h0_scale`` (a scalar the tuning protocol searches) as the initial Q-matrix ``H0 = h0_scale I``
    unless ``H0`` itself is given."""
    params = dict(params)
    scale = params.pop("h0_scale", 1.0)
    if params.get("H0") is None and scale != 1.0:
        params["H0"] = check_positive("h0_scale", scale) * np.eye(sc.problem.l + sc.problem.m)
    return params


_DOMAINS = {"forgetting": (0.0, 1.0), "rho0": (0.0, math.inf), "rho1": (0.0, math.inf), "reg": (0.0, math.inf),
            "noise": (0.0, math.inf), "h0_scale": (0.0, math.inf)}


PAPER_TUNED = {"forgetting": 0.8144, "rho0": 434.9, "rho1": 0.04836, "h0_scale": 0.1542}
PAPER_TUNED_NOISE = 0.1665
"""The paper's critic's defaults: the paper gives none of lambda, rho0, rho1, sigma or H(0) (§III-B
only bounds them: 0 < lambda < 1, rho0, rho1 > 0), so they come from the tuning record
``benchmarks/tuning/paper_paper/best.json`` (``occ tune --method paper --scenario paper --trials 100``,
seeds 1000-1009, the rule of :mod:`toolkit.study.tune`), to four digits. ``gain_limit``, ``watchdog``,
``require_h_pd`` and ``max_gain_step`` (the safe policy) are our choice, the same for every critic."""

def nominal_h0(problem, step: int):
    """The paper's §IV-A prior: ``H`` (17)-(19) of the frozen-time DARE of the environment at ``step``
    (a nominal environment the user knows). Model-based, so never the default of a model-free critic."""
    k = check_nonnegative_int("prior_step", step)
    if k >= problem.A.shape[0]:
        raise InputError(f"prior_step: expected a step of the run (below {problem.A.shape[0]}), got {step!r}")
    P = frozen_dare(problem.A[k], problem.B[k], problem.S, problem.R).P
    return q_matrix(problem.A[k], problem.B[k], problem.S, problem.R, P)


def _drift(sc, truth, batch, params):
    """The drift critic; ``prior_step >= 0`` (off by default) starts it from the nominal prior
    :func:`nominal_h0` of that step's environment instead of the identity."""
    params = dict(params)
    prior_step = params.pop("prior_step", -1)
    if prior_step != -1 and params.get("H0") is None:
        params["H0"] = nominal_h0(sc.problem, prior_step)
    return DriftCritic(sc.problem.l, sc.problem.m, sc.problem.n, batch=batch, **params)


METHODS: dict[str, MethodSpec] = {s.name: s for s in (
    # drift: each default's provenance is written beside it in DriftCritic.__init__ (the calibration over every
    # gated case, benchmarks/calibration/drift_gates, for the 15 settings it searched; docs/studies/critic11.md, the
    # prototype or ours for the rest); its noise 0.01638 N (the same calibration) is the floor of its
    # exploration schedule, and the run's --noise scales the whole schedule
    MethodSpec("drift", "LSTD-Q with Q-parameters linear in time over its window, a change detector and its own "
               "exploration schedule, calibrated on the cases of occ verify (the recommended critic before self-tuning)",
               _drift, {**_signature_defaults(DriftCritic), "prior_step": -1}, 0.01638, True, ("H0",),
               search={"forgetting": (0.9, 0.995, False), "forgetting_fast": (0.8, 0.97, False),
                       "explore_start": (1.0, 8.0, False), "explore_info": (1.0, 4.0, False),
                       "noise": (0.002, 0.1, True)},  # its main settings; the rest keep their calibration
               domains={**_DOMAINS, "forgetting_fast": (0.0, 1.0), "explore_start": (0.0, 1e3),
                        "explore_info": (0.0, 1e3)}, label="LSTD-Q with a drift model and a change detector"),
    # self-tuning: its settings are a memory, a target accuracy, an exploration budget and a false-alarm rate,
    # each chosen on the tuning family seeds 0-99 (docs/studies/self-tuning.md); its noise is the floor of the
    # exploration it decides from the standard error of its gain
    MethodSpec("self-tuning", "the recommended critic: drift LSTD-Q whose exploration, change test and fallback follow "
               "from a memory, a target accuracy, an exploration budget and a false-alarm rate",
               lambda sc, truth, batch, params: SelfTuningCritic(sc.problem.l, sc.problem.m, sc.problem.n, batch=batch,
                                                                 **params),
               _signature_defaults(SelfTuningCritic), 0.005, True, ("H0",),
               search={"memory": (0.5, 8.0, True), "accuracy": (1e-3, 3e-2, True), "noise": (0.001, 0.05, True)},
               domains={**_DOMAINS, "memory": (0.0, 1e8), "accuracy": (0.0, math.inf), "explore_max": (1.0, 1e4), "explore_min": (0.0, 1.0),
                        "false_alarm": (0.0, 0.5)}, label="settings from the problem"),
    MethodSpec("lstdq", "exponentially weighted LSTD-Q, policy iteration per step (frozen Q over its window)",
               _critic(LSTDQCritic), _signature_defaults(LSTDQCritic), 0.1, True, ("H0",),
               search={"forgetting": (0.5, 0.9999, False), "reg": (1e-9, 1e-2, True), "noise": (0.005, 1.0, True)},
               domains=_DOMAINS, label="LSTD-Q"),
    MethodSpec("paper", "the paper's critic: EWRLS (39)-(41) with the reset (42), exploration (43), gain (52)",
               _critic(PaperCritic), {**_signature_defaults(PaperCritic), **PAPER_TUNED}, PAPER_TUNED_NOISE, True,
               ("H0",),
               search={"forgetting": (0.5, 0.9999, False), "rho0": (1.0, 1e4, True), "rho1": (1e-6, 1e-1, True),
                       "noise": (0.01, 1.0, True), "h0_scale": (1e-2, 1e2, True)},
               domains=_DOMAINS, label="the paper's critic as stated"),
    MethodSpec("lqr", "the time-varying optimum, model known: backward Riccati (9) gains",
               lambda sc, truth, batch, params: LQRMethod(truth.K_opt, batch=batch), {}, 0.0, False, kind="model",
               label="the optimum, model known"),
    MethodSpec("time-invariant", "gains from the DARE of the initial environment, fixed (Section IV-B)",
               lambda sc, truth, batch, params: TimeInvariantMethod(sc.problem.A[0], sc.problem.B[0], sc.problem.S,
                                                                    sc.problem.R, sc.steps, batch=batch),
               {}, 0.0, False, kind="model", label="Section IV-B"),
    MethodSpec("indirect", "recursive least squares of [Ae Be] with forgetting, and the DARE gain of the estimate",
               lambda sc, truth, batch, params: IndirectMethod(sc.problem.n, sc.problem.m, sc.ref.U, sc.problem.S,
                                                               sc.problem.R, batch=batch, **params),
               _signature_defaults(IndirectMethod), 0.1, True,
               search={"forgetting": (0.5, 0.9999, False), "noise": (0.005, 1.0, True)}, domains=_DOMAINS,
               kind="identification", label="RLS + DARE"),
)}
"""The default noise per method: ``python benchmarks/tune.py`` shows how it was chosen; the
model-based methods need no exploration."""

ALIASES = {"critic": "self-tuning"}
"""``critic`` is the project's recommended model-free critic: ``self-tuning``, whose settings are a memory,
a target accuracy, an exploration budget and a false-alarm rate, each chosen on tuning seeds and tasks only
(docs/studies/self-tuning.md). It passes every weight case of ``occ verify`` on seeds 0-19 and 300-339, and
on 200 tasks of the family that no choice saw (seed 208) 174, against 111 for ``drift``, the recommended
critic before it (calibrated on the verify cases themselves). ``lstdq``, the one before that, keeps its own
verify cases: as accurate, at 2-5 times the realised cost."""

NAMES = tuple(METHODS) + tuple(ALIASES)
"""Every name a command accepts (the CLI's choices): the methods, then the aliases."""

RECOMMENDED = "critic"
"""The name under which the toolkit recommends its model-free critic (an alias of :data:`ALIASES`)."""
PROPOSED = "paper"
"""The paper's own method: "proposed" in Figs. 2-10 and the method whose tuned noise every comparison uses."""
OPTIMUM = "lqr"
"""The ground truth every learner is scored against: the time-varying optimum (9)."""
FROZEN = "time-invariant"
"""The paper's comparison of Section IV-B: the DARE gain of the initial environment, kept for the run."""


def names(kind: str | None = None) -> tuple:
    """The methods (not the aliases), in the order of :data:`METHODS`; of one ``kind`` where given."""
    return tuple(n for n, s in METHODS.items() if kind is None or s.kind == kind)


def help_text() -> str:
    """``name (label)`` for every name, for the CLI's help: the aliases say what they stand for."""
    parts = [f"{a} (= {r}, the recommended critic)" for a, r in ALIASES.items()]
    parts += [f"{n} ({s.label})" if s.label else n for n, s in METHODS.items()]
    return ", ".join(parts)


def resolve(name: str) -> str:
    """The method's own name (aliases resolved), or an :class:`InputError` listing the methods."""
    real = ALIASES.get(name, name)
    if real not in METHODS:
        raise InputError(f"method: expected one of {list(NAMES)}, got {name!r}")
    return real


def spec(name: str) -> MethodSpec:
    return METHODS[resolve(name)]


def defaults(name: str) -> dict:
    """The method's parameters with their defaults (not the noise: a setting of the run)."""
    return dict(spec(name).defaults)


def _check_names(name: str, params: dict) -> None:
    s = spec(name)
    if "noise" in params:
        raise InputError("noise: the exploration noise (43) is a setting of the run (occ simulate --noise, a sweep's "
                         f"noise column), not a parameter of the method {s.name!r}")
    unknown = set(params) - s.parameters
    if unknown:
        raise InputError(f"method {s.name!r}: unknown parameters {sorted(unknown)}; expected some of "
                         f"{sorted(s.parameters) or 'none'}")


def check_params(name: str, scenario, params: dict) -> None:
    """Raise :class:`InputError` unless the method can be built with ``params`` for ``scenario`` (names
    and ranges), without the ground truth or any run."""
    _check_names(name, params)
    if spec(name).learns:
        make(name, scenario, None, 1, params)


def make(name: str, scenario, truth, batch: int, params: dict) -> Method:
    """The method ``name`` for a batch of ``batch`` runs, its defaults filled in."""
    _check_names(name, params)
    s = spec(name)
    return s.build(scenario, truth, batch, {**s.defaults, **params})

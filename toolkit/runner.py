"""Run a named method on a scenario for one or more seeds, and score it against the ground truth."""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field
from functools import lru_cache

from .critics.base import Method
from .critics.baselines import IndirectMethod, LQRMethod, TimeInvariantMethod
from .critics.lstdq import LSTDQCritic
from .critics.paper import PaperCritic
from .errors import InputError
from .metrics import gain_metrics, tracking_cost
from .progress import Progress
from .scenarios import Scenario
from .simulate import Trace, exploration_noise, simulate
from .truth import GroundTruth, ground_truth
from .validation import check_nonnegative

__all__ = ["METHODS", "ALIASES", "METHOD_DEFAULTS", "resolve_method", "check_method_params", "make_method", "RunResult", "run"]

ALIASES = {"critic": "lstdq"}
"""``critic`` is the project's recommended model-free critic."""

def _signature_defaults(cls, skip=("l", "m", "n", "batch", "H0", "U", "S", "R", "K_opt", "A0", "B0")) -> dict:
    sig = inspect.signature(cls.__init__)
    return {k: p.default for k, p in sig.parameters.items()
            if k != "self" and k not in skip and p.default is not inspect.Parameter.empty}


METHOD_DEFAULTS: dict[str, dict] = {
    "lstdq": {"noise": 0.1, **_signature_defaults(LSTDQCritic)},
    "paper": {"noise": 0.3, **_signature_defaults(PaperCritic)},
    "lqr": {"noise": 0.0},
    "time-invariant": {"noise": 0.0},
    "indirect": {"noise": 0.1, **_signature_defaults(IndirectMethod)},
}
"""Each method's defaults: the constructor's, plus ``noise``, the standard deviation of (43), chosen
per method (``python benchmarks/tune.py`` reproduces the choice). The model-based methods need no
exploration."""

METHODS = tuple(METHOD_DEFAULTS) + tuple(ALIASES)


def resolve_method(name: str) -> str:
    real = ALIASES.get(name, name)
    if real not in METHOD_DEFAULTS:
        raise InputError(f"method: expected one of {list(METHODS)}, got {name!r}")
    return real


def _check_param_names(name: str, params: dict) -> None:
    allowed = set(METHOD_DEFAULTS[name]) | ({"H0"} if name in ("lstdq", "paper") else set())
    unknown = set(params) - allowed
    if unknown:
        raise InputError(f"method {name!r}: unknown parameters {sorted(unknown)}; expected some of {sorted(allowed)}")


def check_method_params(name: str, scenario: Scenario, params: dict) -> None:
    """Raise :class:`InputError` unless ``method(**params)`` can be built for ``scenario`` (names and
    ranges), without the ground truth or any run."""
    name = resolve_method(name)
    _check_param_names(name, params)
    if name in ("lstdq", "paper", "indirect"):
        make_method(name, scenario, None, 1, params)
    elif "noise" in params:
        check_nonnegative("noise", params["noise"])


def make_method(name: str, scenario: Scenario, truth: GroundTruth, batch: int, params: dict) -> Method:
    """The method ``name`` with ``params`` (its defaults filled in; ``noise`` is not the method's)."""
    name = resolve_method(name)
    _check_param_names(name, params)
    kw = {**METHOD_DEFAULTS[name], **params}
    kw.pop("noise")
    pb = scenario.problem
    if name == "lstdq":
        return LSTDQCritic(pb.l, pb.m, batch=batch, **kw)
    if name == "paper":
        return PaperCritic(pb.l, pb.m, batch=batch, **kw)
    if name == "lqr":
        return LQRMethod(truth.K_opt, batch=batch)
    if name == "time-invariant":
        return TimeInvariantMethod(pb.A[0], pb.B[0], pb.S, pb.R, batch=batch)
    return IndirectMethod(pb.n, pb.m, scenario.ref.U, pb.S, pb.R, batch=batch, **kw)


@lru_cache(maxsize=8)
def _truth_cached(key) -> GroundTruth:
    return ground_truth(_TRUTH_PROBLEMS.pop(key))


_TRUTH_PROBLEMS: dict = {}


def truth_for(scenario: Scenario) -> GroundTruth:
    """The ground truth of the scenario's problem, cached per process (it does not depend on the seed)."""
    pb = scenario.problem
    key = (pb.A.tobytes(), pb.B.tobytes(), pb.S.tobytes(), pb.R.tobytes())
    _TRUTH_PROBLEMS[key] = pb
    return _truth_cached(key)


@dataclass(frozen=True)
class RunResult:
    """One batch of runs: the trace, the ground truth, and per seed the metrics and diagnostics."""

    method: str
    seeds: tuple
    noise_sigma: float
    params: dict
    trace: Trace
    truth: GroundTruth
    lqr_trace: Trace
    metrics: list = field(default_factory=list)
    diagnostics: list = field(default_factory=list)
    wall_s: float = 0.0
    robot: object = None           # robot.RobotTrace when the robot was in the loop
    robot_settings: dict | None = None


def run(scenario: Scenario, method: str, seeds=(0,), params: dict | None = None, noise: float | None = None,
        show_progress: bool = False, robot=None, robot_options=None) -> RunResult:
    """Simulate ``method`` for each seed (as one batch), then the ``lqr`` method under the same noise, and score it.

    With ``robot`` (a :class:`toolkit.robot.Robot`) and ``robot_options`` (:class:`toolkit.robot.RobotOptions`)
    the method runs with the robot in the loop (one seed); the ``lqr`` reference stays the ideal loop.
    """
    start = time.perf_counter()
    name = resolve_method(method)
    params = dict(params or {})
    sigma = METHOD_DEFAULTS[name]["noise"] if noise is None else check_nonnegative("noise", noise)
    seeds = tuple(int(s) for s in seeds)
    truth = truth_for(scenario)
    batch = len(seeds)
    pb, spec = scenario.problem, scenario.spec
    e = exploration_noise(seeds, scenario.steps, pb.m, sigma)
    runner = make_method(name, scenario, truth, batch, params)
    robot_trace = None
    if robot is not None and batch != 1:
        raise InputError(f"seeds: the robot loop runs one seed at a time, got {batch}")
    bar = Progress(2 * scenario.steps, label=f"{name} on {spec.name}" + (f" with {robot.name}" if robot else ""),
                   enabled=show_progress)
    try:
        if robot is not None:
            from .robot.loop import simulate_robot

            trace, robot_trace = simulate_robot(scenario, runner, robot, robot_options, e, progress=bar)
        else:
            trace = simulate(pb, scenario.env, scenario.ref, runner, scenario.x0, e, progress=bar)
        lqr_trace = trace if name == "lqr" else simulate(pb, scenario.env, scenario.ref, LQRMethod(truth.K_opt, batch),
                                                         scenario.x0, e, progress=bar)
    finally:
        bar.close()
    S1, R1 = scenario.weights.S1, scenario.weights.R1
    cost = tracking_cost(trace.x, trace.xd, trace.f, S1, R1)
    cost_lqr = tracking_cost(lqr_trace.x, lqr_trace.xd, lqr_trace.f, S1, R1)
    metrics = []
    for b in range(batch):
        mb = gain_metrics(pb, truth, trace.K[:, b], trace.p, scenario.ref.p0, spec.warmup)
        mb["cost"] = float(cost[b])
        mb["cost_lqr"] = float(cost_lqr[b])
        metrics.append(mb)
    return RunResult(method=name, seeds=seeds, noise_sigma=sigma, params={**METHOD_DEFAULTS[name], **params},
                     trace=trace, truth=truth, lqr_trace=lqr_trace, metrics=metrics,
                     diagnostics=runner.diagnostics(), wall_s=time.perf_counter() - start, robot=robot_trace,
                     robot_settings=None if robot is None else {"robot": robot.name, **_options_dict(robot_options)})


def _options_dict(options) -> dict:
    from dataclasses import asdict

    return asdict(options)

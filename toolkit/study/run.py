"""Run a named method on a scenario for one or more seeds and score it against the ground truth: the
one run path of the toolkit, with traces (``occ simulate``, the figures) or without (ensembles, sweeps).

* ``traces=True``: the per-step path (:func:`toolkit.engine.stepwise.simulate`) for the seeds as one
  batch, then the ``lqr`` reference run under the same noise; each seed's gains are scored after
  the run (:func:`toolkit.study.metrics.step_scores`). With ``robot`` the arm is in the loop.
* ``traces=False``: blocks of ``block`` seeds; a compiled method runs in the fused ensemble
  (:func:`toolkit.engine.fused.run_block`: all steps of a block in one call, the seeds across threads,
  scored on the fly, no trace kept), any other method through the per-step path, its traces dropped
  once scored. A seed that diverges stops; its metrics are ``None`` and ``diverged_step`` says where.

Both score with the same compiled functions and draw the noise (43) per seed from the same
generator, so seed s gives the same metrics whichever path runs it (tests/test_ensemble.py, 1e-12).
"""

from __future__ import annotations

import functools
import hashlib
import time
from dataclasses import asdict, dataclass, field, replace

import numba
import numpy as np

from ..critics import registry
from ..critics.base import CompiledMethod
from ..critics.baselines import LQRMethod
from ..engine import fused, scratch, soa
from ..engine.noise import exploration_noise
from ..engine.stepwise import Trace, simulate
from ..errors import InputError
from ..model.scenarios import Scenario
from ..progress import Progress
from ..truth.ground_truth import GroundTruth, cached_ground_truth
from ..validation import check_method_params, check_nonnegative, check_nonnegative_int
from .metrics import (METRIC_KEYS, SETTLE_THRESHOLD, across_seeds, quantile_ranks, score_truth,
                      scored_steps, step_scores, summarise_scores, summary_rows, tracking_cost)

__all__ = ["DEFAULT_BLOCK", "RunResult", "run", "engine_inputs", "fused_block"]

DEFAULT_BLOCK = 128
"""Seeds per fused call without traces (the noise of 128 seeds x 26000 steps is 27 MB)."""


@dataclass(frozen=True)
class RunResult:
    """One method on one scenario for ``seeds``: the metrics and diagnostics of each seed.

    Attributes
    ----------
    method : str
        The method's name in :data:`toolkit.critics.registry.METHODS`.
    seeds : tuple of int
        The seeds, one run each.
    noise_sigma : float
        The standard deviation of the exploration noise (43).
    params : dict
        The method's parameters (its defaults with what the call replaced).
    truth : GroundTruth
        The scenario's ground truth the metrics are scored against.
    metrics : list of dict
        Per seed the metrics (the keys of :data:`toolkit.study.metrics.METRIC_KEYS` and more); a seed
        that diverged has ``diverged_step`` set.
    diagnostics : list of dict
        Per seed the method's own counts (resets, fallbacks, ...).
    wall_s : float
        The wall time of the call, seconds.
    trace, lqr_trace : Trace or None
        With traces: the first seed's trace and the ``lqr`` reference trace under the same noise.
    scores : list or None
        With traces: the per-step scores of each seed.
    robot : RobotTrace or None
        The robot's side of the run when the robot was in the loop.
    robot_settings : dict or None
        The robot options of that run.

    Examples
    --------
    >>> from toolkit import build_scenario, run
    >>> result = run(build_scenario("paper", steps=50), "lqr", seeds=(0, 1), traces=False)
    >>> result.across_seeds()["K1_relerr_median"]
    0.0
    """

    method: str
    seeds: tuple
    noise_sigma: float
    params: dict
    truth: GroundTruth
    metrics: list = field(default_factory=list)
    diagnostics: list = field(default_factory=list)
    wall_s: float = 0.0
    trace: Trace | None = None
    lqr_trace: Trace | None = None
    scores: list | None = None
    robot: object = None           # robot.RobotTrace when the robot was in the loop
    robot_settings: dict | None = None

    def across_seeds(self) -> dict:
        """:func:`toolkit.study.metrics.across_seeds` over the seeds that did not diverge."""
        ok = [m for m in self.metrics if m["diverged_step"] is None]
        out = across_seeds(ok) if ok else {}
        out["diverged_seeds"] = len(self.metrics) - len(ok)
        return out


NOISE_PEAK = 10.0
"""A bound on the largest of a run's standard normal draws in units of their deviation (over 1e6 draws the
largest is about 5)."""


DIVERGENCE_BOUND = 1e100
"""The size of the state beyond which a run is declared diverged, by default."""


def _check_noise_scale(sigma: float, scenario: Scenario) -> None:
    """The exploration noise (43) must leave the run's numbers meaningful: its largest force, about
    ``NOISE_PEAK sigma``, and that force's effect on the state, ``|Be| NOISE_PEAK sigma``, stay below
    :data:`DIVERGENCE_BOUND` (else the noise alone, not the closed loop, is what diverges). A caller's
    smaller ``divergence_bound`` is a choice to stop runs early, not a limit on the noise."""
    divergence_bound = DIVERGENCE_BOUND
    limit = divergence_bound / (NOISE_PEAK * max(1.0, float(np.max(np.abs(scenario.env.Be)))))
    if not sigma < limit:
        raise InputError(f"noise: expected a standard deviation whose forces and their effect on the state stay "
                         f"below the divergence bound {divergence_bound:g} ({NOISE_PEAK:g} sigma max(1, |Be|) < "
                         f"{divergence_bound:g}, i.e. sigma < {limit:.3g}), got {sigma:g}")


def run(scenario: Scenario, method: str, seeds=(0,), params: dict | None = None, noise: float | None = None, *,
        traces: bool = True, block: int = DEFAULT_BLOCK, threads: int | None = None,
        progress: Progress | None = None, divergence_bound: float = DIVERGENCE_BOUND, robot=None,
        robot_options=None, lanes: bool = True) -> RunResult:
    """``method`` on ``scenario`` for every seed, scored against the ground truth: Algorithm 2.

    Each seed draws its exploration noise (43) from its own generator, so seed s gives the same
    metrics whichever path runs it (the module docstring). A seed that diverges stops; its metrics
    are ``None`` and ``diverged_step`` says where.

    Parameters
    ----------
    scenario : Scenario
        The scenario (:func:`toolkit.model.scenarios.build_scenario`).
    method : str
        A name of :data:`toolkit.critics.registry.METHODS` (``"drift"``, ``"lstdq"``, ``"paper"``,
        ``"lqr"``, ``"time-invariant"``, ``"indirect"``).
    seeds : iterable of int, optional
        The seeds (``(0,)``).
    params : dict, optional
        The method's parameters to replace (checked against their domains).
    noise : float, optional
        The standard deviation of (43) (default: the method's, :data:`toolkit.critics.registry.METHODS`).
    traces : bool, optional
        Keep the first seed's trace and the per-step scores (True); False runs blocks of seeds, a
        compiled method in the fused ensemble, and keeps no trace.
    block : int, optional
        Seeds per fused call without traces (:data:`DEFAULT_BLOCK`).
    threads : int, optional
        Numba's thread count for the fused calls (default: one per core).
    progress : Progress, optional
        A progress bar advanced per block.
    divergence_bound : float, optional
        The size of the state beyond which a seed is declared diverged (``DIVERGENCE_BOUND``, 1e100).
    robot : Robot, optional
        With ``robot_options``, the method runs with the robot in the loop (one seed, traces); the
        ``lqr`` reference stays the ideal loop.
    robot_options : RobotOptions, optional
        The robot's inner loop and sensors.
    lanes : bool, optional
        Without traces, run a method that has a tile step (``lstdq``, ``drift``) in the lanes' driver
        (:func:`toolkit.engine.soa.run_block_lanes`, the same numbers, faster) where the block has the tile
        step's ``min_batch`` seeds for its sizes (``toolkit.engine.soa.LaneKernel``) (True); False: the
        per-run driver :func:`toolkit.engine.fused.run_block`.

    Returns
    -------
    RunResult
        Per seed the metrics and diagnostics; with traces the trace and the scores.

    Raises
    ------
    InputError
        If the method or a parameter is unknown or out of its domain, there is no seed, the noise is
        too large for the state to stay finite, or the robot loop is given several seeds.

    References
    ----------
    Algorithm 2 of the paper, with the exploration ``e(k)`` of the behaviour policy (43).

    Examples
    --------
    The optimum (9) applied, scored against itself: no gain error, a cost ratio of 1.

    >>> from toolkit import build_scenario, run
    >>> result = run(build_scenario("paper", steps=50), "lqr", seeds=(0,))
    >>> m = result.metrics[0]
    >>> m["K1_relerr_median"], m["cost_ratio"], result.trace.x.shape[0]
    (0.0, 1.0, 50)
    """
    start = time.perf_counter()
    name = registry.resolve(method)
    params = dict(params or {})
    sigma = registry.spec(name).default_noise if noise is None else check_nonnegative("noise", noise)
    _check_noise_scale(sigma, scenario)
    seeds = tuple(check_nonnegative_int("seed", s) for s in seeds)
    if not seeds:
        raise InputError("seeds: expected at least one seed, got none")
    check_method_params(name, params, registry.defaults(name))
    registry.check_params(name, scenario, params)  # bad parameters fail before any work
    truth = cached_ground_truth(scenario.problem)
    common = dict(method=name, seeds=seeds, noise_sigma=sigma, params={**registry.defaults(name), **params},
                  truth=truth)
    if traces or robot is not None:
        if robot is not None and len(seeds) != 1:
            raise InputError(f"seeds: the robot loop runs one seed at a time, got {len(seeds)}")
        out = _traced(scenario, name, truth, seeds, params, sigma, progress, robot, robot_options)
        robot_settings = None if robot is None else {"robot": robot.name, **asdict(robot_options)}
        return RunResult(**common, **out, wall_s=time.perf_counter() - start, robot_settings=robot_settings)
    block = check_nonnegative_int("block", block, minimum=1)
    if threads is not None:
        numba.set_num_threads(min(check_nonnegative_int("threads", threads, minimum=1), numba.config.NUMBA_NUM_THREADS))
    inputs, scoring = engine_inputs(scenario, truth)
    c_opt = optimum_cost(scenario, truth)
    metrics, diagnostics = [], []
    pool = scratch.ScratchPool()  # the tiles' scratch, reused from block to block, freed on return
    noise_buffer = None  # the same: the blocks' noise drawn into one buffer (the compiled path keeps none of it)
    for i in range(0, len(seeds), block):
        chunk = seeds[i:i + block]
        runner = registry.make(name, scenario, truth, len(chunk), params)
        compiled = isinstance(runner, CompiledMethod)
        if compiled and noise_buffer is None:
            noise_buffer = np.empty((min(block, len(seeds)), scenario.steps, scenario.problem.m))
        noise_b = exploration_noise(chunk, scenario.steps, scenario.problem.m, sigma, out=noise_buffer)
        if compiled:
            with fused.KERNEL_LOCK:
                rows, cost, cost_lqr, diverged = fused_block(runner, inputs, scoring, noise_b, divergence_bound,
                                                             reference=name != "lqr", lanes=lanes, pool=pool)
            if name == "lqr":
                cost_lqr = cost
        else:
            rows, cost, cost_lqr, diverged = _stepwise_block(scenario, truth, runner, noise_b, divergence_bound)
        for b, row in enumerate(rows):
            row.update(cost=float(cost[b]), cost_lqr=float(cost_lqr[b]), diverged_step=None, cost_opt=c_opt,
                       cost_ratio=float(cost[b]) / c_opt)
            if diverged[b] >= 0:
                row = {key: None for key in (*row, *METRIC_KEYS)}
                row["diverged_step"] = int(diverged[b])
            metrics.append(row)
        diagnostics.extend(runner.diagnostics())
        if progress is not None:
            progress.advance(len(chunk) * scenario.steps)
    return RunResult(**common, metrics=metrics, diagnostics=diagnostics, wall_s=time.perf_counter() - start)


def _traced(scenario, name, truth, seeds, params, sigma, progress, robot, robot_options) -> dict:
    """The per-step path for the seeds as one batch, the ``lqr`` reference run, and the scores."""
    pb, spec = scenario.problem, scenario.spec
    batch = len(seeds)
    e = np.ascontiguousarray(exploration_noise(seeds, scenario.steps, pb.m, sigma).transpose(1, 0, 2))
    runner = registry.make(name, scenario, truth, batch, params)
    robot_trace = None
    if robot is not None:
        from ..robot.loop import simulate_robot  # lazy: the robot loop imports Pinocchio (1 s)
        from .plant_gains import plant_report  # lazy: SciPy's DARE (0.8 s to import)

        trace, robot_trace = simulate_robot(scenario, runner, robot, robot_options, e, progress=progress)
        if robot_options.plant_report:
            robot_trace = replace(robot_trace, **plant_report(scenario, robot, robot_options, trace.K[:, 0]))
    else:
        trace = simulate(pb, scenario.env, scenario.ref, runner, scenario.x0, e, progress=progress)
    lqr_trace = trace if name == "lqr" else simulate(pb, scenario.env, scenario.ref, LQRMethod(truth.K_opt, batch),
                                                     scenario.x0, trace.e, progress=progress)  # the noise applied
    S1, R1 = scenario.weights.S1, scenario.weights.R1
    cost = tracking_cost(trace.x, trace.xd, trace.f, S1, R1)
    cost_lqr = tracking_cost(lqr_trace.x, lqr_trace.xd, lqr_trace.f, S1, R1)
    scores = [step_scores(pb, truth, trace.K[:, b]) for b in range(batch)]
    after, excited = scored_steps(trace.p, scenario.ref.p0, spec.warmup)
    metrics = summarise_scores(scores, after, excited)
    c_opt = optimum_cost(scenario, truth)
    for b, m in enumerate(metrics):
        m.update(cost=float(cost[b]), cost_lqr=float(cost_lqr[b]), diverged_step=None, cost_opt=c_opt,
                 cost_ratio=float(cost[b]) / c_opt)
    return dict(trace=trace, lqr_trace=lqr_trace, scores=scores, metrics=metrics, diagnostics=runner.diagnostics(),
                robot=robot_trace)


_OPTIMUM_COSTS: dict = {}


def optimum_cost(scenario: Scenario, truth: GroundTruth) -> float:
    """``cost_opt``: the cost (44) of the noise-free time-varying LQR (9) from the scenario's initial
    state and reference over its steps: what the optimal impedance would have cost (no exploration, the
    model known). The same for every seed and method; kept per process for the last 64 scenarios."""
    pb = scenario.problem
    digest = hashlib.sha256(np.ascontiguousarray(truth.K_opt).tobytes())
    for a in (scenario.x0, scenario.ref.p0, scenario.ref.U, scenario.ref.G, pb.A, pb.B, scenario.weights.S1,
              scenario.weights.R1, scenario.ref.states(scenario.steps)[1]):
        digest.update(np.ascontiguousarray(a, dtype=float).tobytes())
    key = digest.digest()
    if key not in _OPTIMUM_COSTS:
        zero = np.zeros((scenario.steps, 1, pb.m))
        tr = simulate(pb, scenario.env, scenario.ref, LQRMethod(truth.K_opt, 1), scenario.x0, zero)
        value = float(tracking_cost(tr.x, tr.xd, tr.f, scenario.weights.S1, scenario.weights.R1)[0])
        if not (np.isfinite(value) and value > 0.0):
            raise InputError(f"S1, R1, x0: the noise-free LQR cost of the scenario is {value}; the cost ratio needs "
                             "a positive cost (a weight S1 or R1 of zero with x(0) = xd leaves nothing to optimise)")
        if len(_OPTIMUM_COSTS) >= 64:
            _OPTIMUM_COSTS.pop(next(iter(_OPTIMUM_COSTS)))
        _OPTIMUM_COSTS[key] = value
    return _OPTIMUM_COSTS[key]


def engine_inputs(scenario: Scenario, truth: GroundTruth) -> tuple[fused.LoopInputs, tuple]:
    """What every seed of the scenario shares, as the contiguous arrays of the fused driver: the loop's
    inputs, and the ground truth with the steps the statistics count."""
    c = fused.contiguous  # writable too: a read-only array would be another compiled variant
    pb, ref = scenario.problem, scenario.ref
    N, n = scenario.steps, pb.n
    p, valid = ref.states(N)
    after, excited = scored_steps(p[:N], ref.p0, scenario.spec.warmup)
    tr = score_truth(pb, truth)
    inputs = fused.LoopInputs(x0=c(scenario.x0.reshape(1, n), dtype=float), P=c(p[:N]), UP=c(p[:N] @ ref.U.T),
                              valid=c(valid), Ae=tr.Ae, Be=tr.Be, S=c(pb.S), R=c(pb.R), xd=c(p[:N] @ ref.G.T),
                              S1=c(scenario.weights.S1), R1=c(scenario.weights.R1))
    scoring = fused.Scoring(after=c(after), scored2=c(after & excited), ranks=quantile_ranks(after, excited),
                            threshold=SETTLE_THRESHOLD)
    return inputs, (tr, scoring)


def fused_block(runner: CompiledMethod, inputs: fused.LoopInputs, scoring: tuple, noise: np.ndarray,
                bound: float, score: bool = True, reference: bool = True, lanes: bool = True,
                pool: scratch.ScratchPool | None = None):
    """One call of :func:`toolkit.engine.fused.run_block` for the block (with the ``lqr`` reference run
    in the same pass when ``reference``); the runner's state is updated in place. Returns the rows, the
    costs, the reference costs (NaN without) and the divergence steps. A method with a tile step runs
    in the lanes' driver :func:`toolkit.engine.soa.run_block_lanes` (the same numbers; its tiles' scratch
    from ``pool``, default a new one) unless ``lanes`` is False."""
    B = noise.shape[0]
    x0 = np.ascontiguousarray(np.broadcast_to(inputs.x0[0], (B, inputs.x0.shape[1])))
    outputs = fused.new_outputs(B)
    truth, steps = scoring
    lanes = lanes and soa.has_lanes(runner.state, runner.settings, B)
    driver = functools.partial(soa.run_block_lanes, pool=pool) if lanes else fused.run_block
    n, m = inputs.x0.shape[1], noise.shape[2]
    q = inputs.P.shape[1]
    c = fused.contiguous_fields  # read-only arrays would be another compiled variant
    driver(runner.state, runner.settings, c(inputs._replace(x0=x0)), fused.Block(fused.contiguous(noise), float(bound), 0),
           c(truth) if score else fused.no_truth(n, q, m), c(steps),
           fused.contiguous(truth.K_opt) if reference else fused.no_reference(m, n + q), outputs)
    return summary_rows(outputs.summary), outputs.cost, outputs.cost_ref, outputs.diverged


def _stepwise_block(scenario: Scenario, truth: GroundTruth, runner, noise: np.ndarray, bound: float):
    """A block through the per-step path (a method without a compiled kernel); its trace is dropped once scored."""
    pb = scenario.problem
    e = np.ascontiguousarray(noise.transpose(1, 0, 2))
    tr = simulate(pb, scenario.env, scenario.ref, runner, scenario.x0, e, divergence_bound=bound)
    lqr = simulate(pb, scenario.env, scenario.ref, LQRMethod(truth.K_opt, e.shape[1]), scenario.x0, tr.e)
    scores = [step_scores(pb, truth, tr.K[:, b]) for b in range(e.shape[1])]
    after, excited = scored_steps(tr.p, scenario.ref.p0, scenario.spec.warmup)
    S1, R1 = scenario.weights.S1, scenario.weights.R1
    cost, cost_lqr = tracking_cost(tr.x, tr.xd, tr.f, S1, R1), tracking_cost(lqr.x, lqr.xd, lqr.f, S1, R1)
    return summarise_scores(scores, after, excited), cost, cost_lqr, np.full(e.shape[1], -1)


"""The ensemble engine: many seeds of one setting at once, reduced to metrics on the fly.

:func:`run_ensemble` runs a method on a scenario for B seeds in blocks of ``block`` seeds. Each
block is one call of the fused kernel :func:`toolkit.kernels.ensemble_run` (all steps, the seeds
split across threads); it keeps no trace: each seed's per-step scores live in its thread while it
runs and are reduced to its metrics when it ends (:func:`toolkit.kernels.summarise_rows` is the
same reduction for a finished trace). Memory is that of one block's noise whatever the number of seeds.

The kernel calls the same per-run functions as the step-by-step path (:func:`toolkit.simulate.simulate`),
and each seed draws its exploration noise (43) from its own generator, so seed s of an ensemble
gives the numbers of ``occ simulate --seed s`` (tests/test_ensemble.py checks it to 1e-12). Methods
without a fused kernel (``indirect``) run block by block through :func:`toolkit.simulate.simulate`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import kernels
from .critics.baselines import LQRMethod
from .errors import InputError
from .metrics import (SETTLE_THRESHOLD, across_seeds, quantile_ranks, score_inputs, scored_steps, step_scores,
                      summarise_scores, summary_rows, tracking_cost)
from .progress import Progress
from .runner import METHOD_DEFAULTS, make_method, resolve_method, truth_for
from .scenarios import Scenario
from .simulate import simulate
from .validation import check_nonnegative, check_nonnegative_int

__all__ = ["DEFAULT_BLOCK", "METRIC_KEYS", "EnsembleResult", "run_ensemble", "FUSED"]

DEFAULT_BLOCK = 128
"""Seeds per kernel call (the noise of 128 seeds x 26000 steps is 27 MB)."""

FUSED = {"lstdq": kernels.LSTDQ, "paper": kernels.PAPER, "lqr": kernels.FIXED, "time-invariant": kernels.FIXED}
"""The methods the fused kernel runs, and how."""

METRIC_KEYS = ("K1_relerr_median", "K1_relerr_p95", "K2_relerr_median_excited", "K2_relerr_p95_excited",
               "K2_excited_steps", "settle_step", "frozen_subopt_median", "frozen_subopt_p95", "unstable_steps",
               "first_unstable_step", "cost", "cost_lqr", "diverged_step")
"""The per-seed metrics: those of ``summary.json`` (same names, same values), and ``diverged_step``."""


@dataclass(frozen=True)
class EnsembleResult:
    """Per seed the metrics (:data:`METRIC_KEYS`) and the method's diagnostics; no traces."""

    method: str
    seeds: tuple
    noise_sigma: float
    params: dict
    metrics: list = field(default_factory=list)
    diagnostics: list = field(default_factory=list)
    wall_s: float = 0.0

    def across_seeds(self) -> dict:
        """:func:`toolkit.metrics.across_seeds` over the seeds that did not diverge."""
        ok = [m for m in self.metrics if m["diverged_step"] is None]
        out = across_seeds(ok) if ok else {}
        out["diverged_seeds"] = len(self.metrics) - len(ok)
        return out


def run_ensemble(scenario: Scenario, method: str, seeds, params: dict | None = None, noise: float | None = None,
                 block: int = DEFAULT_BLOCK, threads: int | None = None, progress: Progress | None = None,
                 divergence_bound: float = 1e100) -> EnsembleResult:
    """``method`` on ``scenario`` for every seed in ``seeds``, scored like :func:`toolkit.runner.run`.

    ``threads`` sets Numba's thread count for the kernel (default: Numba's, one per core). Calls
    from several threads at once take turns (:data:`_KERNEL_LOCK`).
    A seed whose state becomes non-finite or exceeds ``divergence_bound`` stops there; its metrics
    are ``None`` and ``diverged_step`` says where (the other seeds are unaffected). The ``lqr``
    reference run (for ``cost_lqr``) is bounded only by 1e100, as in :func:`toolkit.runner.run`.
    """
    start = time.perf_counter()
    name = resolve_method(method)
    params = dict(params or {})
    sigma = METHOD_DEFAULTS[name]["noise"] if noise is None else check_nonnegative("noise", noise)
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise InputError("seeds: expected at least one seed, got none")
    block = check_nonnegative_int("block", block, minimum=1)
    if threads is not None:
        import numba

        numba.set_num_threads(min(check_nonnegative_int("threads", threads, minimum=1), numba.config.NUMBA_NUM_THREADS))
    truth = truth_for(scenario)
    make_method(name, scenario, truth, 1, params)  # bad parameters fail before any work
    shared = _Shared.of(scenario, truth)
    metrics, diagnostics = [], []
    for i in range(0, len(seeds), block):
        chunk = seeds[i:i + block]
        noise_b = np.stack([sigma * np.random.default_rng(s).standard_normal((shared.N, shared.m)) for s in chunk])
        runner = make_method(name, scenario, truth, len(chunk), params)
        if name in FUSED:
            with _KERNEL_LOCK:
                rows, cost, diverged = _fused(name, runner, shared, noise_b, divergence_bound)
                cost_lqr = cost if name == "lqr" else _fused("lqr", LQRMethod(truth.K_opt, len(chunk)), shared,
                                                             noise_b, 1e100, score=False)[1]
        else:
            rows, cost, cost_lqr, diverged = _stepwise(scenario, truth, runner, noise_b, divergence_bound)
        for b, row in enumerate(rows):
            row["cost"], row["cost_lqr"] = float(cost[b]), float(cost_lqr[b])
            row["diverged_step"] = None
            if diverged[b] >= 0:
                row = {key: None for key in METRIC_KEYS}
                row["diverged_step"] = int(diverged[b])
            metrics.append(row)
        diagnostics.extend(runner.diagnostics())
        if progress is not None:
            progress.advance(len(chunk) * shared.N)
    return EnsembleResult(method=name, seeds=seeds, noise_sigma=sigma, params={**METHOD_DEFAULTS[name], **params},
                          metrics=metrics, diagnostics=diagnostics, wall_s=time.perf_counter() - start)


@dataclass(frozen=True)
class _Shared:
    """What every seed of a scenario shares, as contiguous arrays for the kernel."""

    N: int
    m: int
    x0: np.ndarray
    P: np.ndarray
    UP: np.ndarray
    valid: np.ndarray
    Ae: np.ndarray
    Be: np.ndarray
    S: np.ndarray
    R: np.ndarray
    xd: np.ndarray
    S1: np.ndarray
    R1: np.ndarray
    K_opt: np.ndarray
    U: np.ndarray
    u_stable: bool
    frozen_cost: np.ndarray
    after: np.ndarray
    scored2: np.ndarray  # after the warm-up and p excited: where K2 is scored
    ranks: np.ndarray

    @classmethod
    def of(cls, scenario: Scenario, truth) -> "_Shared":
        c = np.ascontiguousarray
        pb, ref = scenario.problem, scenario.ref
        N = scenario.steps
        p, valid = ref.states(N)
        after, excited = scored_steps(pb, p[:N], ref.p0, scenario.spec.warmup)
        Ae, Be, U, u_stable = score_inputs(pb)
        return cls(N=N, m=pb.m, x0=c(scenario.x0, dtype=float), P=c(p[:N]), UP=c(p[:N] @ ref.U.T), valid=c(valid),
                   Ae=Ae, Be=Be, S=c(pb.S), R=c(pb.R), xd=c(p[:N] @ ref.G.T),
                   S1=c(scenario.weights.S1), R1=c(scenario.weights.R1), K_opt=c(truth.K_opt), U=U, u_stable=u_stable,
                   frozen_cost=c(truth.frozen_cost), after=c(after), scored2=c(after & excited),
                   ranks=quantile_ranks(after, excited))


def _fused(name: str, runner, sh: _Shared, noise: np.ndarray, bound: float, score: bool = True):
    """One call of :func:`toolkit.kernels.ensemble_run` for the block (its seeds split across Numba's
    threads); the runner's state is updated in place."""
    B = noise.shape[0]
    m, l = sh.m, sh.K_opt.shape[2]
    kind = FUSED[name]
    x0 = np.ascontiguousarray(np.broadcast_to(sh.x0, (B, sh.x0.shape[0])))
    fout, iout = np.full((B, 6), np.nan), np.zeros((B, 3), dtype=np.int64)
    cost = np.zeros(B)
    diverged = np.full(B, -1, dtype=np.int64)
    z3, z2, zi = np.zeros((B, 1, 1)), np.zeros((B, 1)), np.zeros(B, np.int64)
    K_sched = np.zeros((1, m, l))
    if kind == kernels.FIXED:
        K_sched = np.ascontiguousarray(np.broadcast_to(runner.gain(0)[0], (sh.N, m, l)) if name == "time-invariant"
                                       else runner.K_opt[:, 0])
        K = np.zeros((B, m, l))
        settings, rows, cols = np.zeros(8), np.zeros(1, np.int64), np.zeros(1, np.int64)
        state = (K, z3, z2, z3, zi, np.zeros(B), np.zeros((B, 6), np.int64), K, np.zeros(B))
    elif kind == kernels.LSTDQ:
        g = runner.guard
        settings, rows, cols = runner.settings, runner.basis.rows, runner.basis.cols
        state = (runner.K, runner.stats, runner.theta, z3, zi, np.zeros(B), g.counters, g.K0, g.limit)
    else:
        g, est = runner.guard, runner.estimator
        settings, rows, cols = runner.settings, runner.basis.rows, runner.basis.cols
        state = (runner.K, z3, est.theta, est.W, est.resets, runner.info_bound, g.counters, g.K0, g.limit)
    kernels.ensemble_run(kind, x0, sh.P, sh.UP, sh.valid, noise, sh.Ae, sh.Be, sh.S, sh.R, sh.xd, sh.S1, sh.R1,
                         K_sched, score, sh.K_opt, sh.U, sh.u_stable, sh.frozen_cost, float(bound), *state[:4],
                         settings, rows, cols, *state[4:], sh.after, sh.scored2, sh.ranks,
                         SETTLE_THRESHOLD, fout, iout, cost, diverged)
    return summary_rows(fout, iout, int(np.sum(sh.scored2))), cost, diverged


_KERNEL_LOCK = threading.Lock()
"""Numba's default threading layer (workqueue) must not run two parallel kernels at once: callers on
several threads (a Dask worker's) take turns; each call uses all of Numba's threads anyway."""


def _stepwise(scenario: Scenario, truth, runner, noise: np.ndarray, bound: float):
    """A block through the step-by-step path (methods without a fused kernel); the block's trace is dropped after scoring."""
    pb = scenario.problem
    e = np.ascontiguousarray(noise.transpose(1, 0, 2))
    tr = simulate(pb, scenario.env, scenario.ref, runner, scenario.x0, e, divergence_bound=bound)
    lqr = simulate(pb, scenario.env, scenario.ref, LQRMethod(truth.K_opt, e.shape[1]), scenario.x0, e)
    scores = [step_scores(pb, truth, tr.K[:, b]) for b in range(e.shape[1])]
    E1, E2, SUB = (np.stack([s[i] for s in scores]) for i in range(3))
    after, excited = scored_steps(pb, tr.p, scenario.ref.p0, scenario.spec.warmup)
    S1, R1 = scenario.weights.S1, scenario.weights.R1
    cost, cost_lqr = tracking_cost(tr.x, tr.xd, tr.f, S1, R1), tracking_cost(lqr.x, lqr.xd, lqr.f, S1, R1)
    return summarise_scores(E1, E2, SUB, after, excited), cost, cost_lqr, np.full(e.shape[1], -1)

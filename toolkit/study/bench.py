"""Benchmarks that print their figures, one JSON object per line (not timed tests: CI machines are noisy).

``occ bench core``: microseconds per step of every method on ``episodic`` and the wall time of a
whole ``occ simulate`` process on ``paper``. ``occ bench longrun --steps N``: a long run of the
recommended critic, streamed in chunks, with its memory and the boundedness of its estimates.
``occ bench robot``: the arm in the loop. ``occ bench ensemble [--batch B] [--steps N]``: seed-steps
per second and peak memory of the ensemble engine. ``occ bench dimension``: the cost of one critic's
step against the dimension of the environment, with the measured exponent.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from dataclasses import replace

import numba
import numpy as np

from ..critics import registry
from ..engine.lanes import TILE
from ..engine.noise import exploration_noise
from ..engine.stepwise import simulate, simulate_chunks
from ..model.augmented import Weights, augment
from ..model.environment import Environment, paper_profile
from ..model.reference import Reference
from ..model.scenarios import SCENARIOS, Scenario, build_scenario
from ..robot.catalog import load_robot
from ..robot.loop import RobotOptions, simulate_robot
from ..truth.ground_truth import cached_ground_truth
from ..truth.riccati import frozen_dare
from .metrics import relative_error
from .run import engine_inputs, fused_block, optimum_cost, run

__all__ = ["bench_core", "bench_longrun", "bench_robot", "bench_ensemble", "bench_dimension", "dimension_scenario"]


def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def bench_core(repeats: int = 3) -> None:
    sc = build_scenario("episodic")
    truth = cached_ground_truth(sc.problem)
    dt = sc.spec.sample_time
    for name, spec in registry.METHODS.items():
        e = exploration_noise([0], sc.steps, sc.problem.m, spec.default_noise).transpose(1, 0, 2)
        best = np.inf
        for _ in range(repeats):
            method = registry.make(name, sc, truth, 1, {})
            t0 = time.perf_counter()
            simulate(sc.problem, sc.env, sc.ref, method, sc.x0, e)
            best = min(best, time.perf_counter() - t0)
        us = best / sc.steps * 1e6
        _emit({"bench": "step", "scenario": "episodic", "method": name, "steps": sc.steps, "us_per_step": round(us, 2),
               "steps_per_s": round(1e6 / us), "real_time_factor": round(dt / (us * 1e-6))})
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "toolkit", "simulate", "--scenario", "paper", "--method", "critic",
                        "--out", "/tmp/occ-bench-paper", "--no-progress"], check=True, capture_output=True)
        walls.append(time.perf_counter() - t0)
    _emit({"bench": "simulate_process", "scenario": "paper", "method": "critic", "wall_s_best": round(min(walls), 3),
           "wall_s_all": [round(w, 3) for w in walls], "includes": "interpreter start, imports, ground truth, "
                                                                   "critic and lqr runs, metrics, trace.csv"})


def bench_longrun(steps: int = 1_000_000, chunk: int = 20000, seed: int = 0) -> None:
    """The recommended critic on the paper profile (53) with episodic re-triggering, for ``steps`` steps.

    The reference for the gain error is the frozen-time DARE (the backward recursion needs the
    whole horizon); metrics are accumulated per chunk, nothing of the trace is kept.
    """
    sc = build_scenario("episodic", steps=chunk)
    name = registry.resolve("critic")
    method = registry.make(name, sc, None, 1, {})
    sigma = registry.spec(name).default_noise
    n = sc.problem.n
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    worst_err, over5, count, max_theta, max_stats, rss_samples = 0.0, 0, 0, 0.0, 0.0, []
    finite = True
    metric_s = 0.0
    for start, env, pb, tr in simulate_chunks(lambda s, k: paper_profile(k, start=s), sc.ref, sc.weights, method,
                                             sc.x0, steps, [seed], sigma, chunk=chunk):
        t1 = time.perf_counter()
        dare = frozen_dare(pb.A, pb.B, pb.S, pb.R)
        err = relative_error(tr.K[:, 0, :, :n], dare.K[:, :, :n])
        if start >= 500:
            worst_err = max(worst_err, float(err.max()))
            over5 += int(np.sum(err > 0.05))
            count += err.size
        stats = _statistics(method)
        finite &= bool(np.all(np.isfinite(tr.x)) and np.all(np.isfinite(method.theta)) and np.all(np.isfinite(stats)))
        max_theta = max(max_theta, float(np.abs(method.theta).max()))
        max_stats = max(max_stats, float(np.abs(stats).max()))
        rss_samples.append(_rss_mb())
        metric_s += time.perf_counter() - t1
    wall = time.perf_counter() - t0
    _emit({"bench": "longrun", "method": name, "steps": steps, "chunk": chunk, "wall_s": round(wall, 2),
           "us_per_step_simulation": round((wall - metric_s) / steps * 1e6, 2),
           "metrics_s": round(metric_s, 2), "finite": finite,
           "K1_relerr_vs_frozen_dare_max": worst_err, "K1_steps_over_5pct": over5, "K1_steps_scored": count,
           "max_abs_theta": max_theta, "max_abs_statistics": max_stats,
           "rss_mb_before": round(rss0, 1), "rss_mb_first_chunk": round(rss_samples[0], 1),
           "rss_mb_last_chunk": round(rss_samples[-1], 1), "rss_mb_max": round(max(rss_samples), 1),
           "diagnostics": method.diagnostics()[0]})


def _statistics(method) -> np.ndarray:
    """Every statistic a compiled critic carries from step to step (its state's float arrays besides the
    gain and theta), flattened: whatever the critic, the long run checks them all for NaN and growth."""
    state = getattr(method, "state", None)
    if state is None or not hasattr(state, "_fields"):
        return np.asarray(getattr(method, "stats", np.zeros(1)), dtype=float).ravel()
    parts = [np.asarray(getattr(state, f)).ravel() for f in state._fields if f not in ("K", "theta", "K0")]
    parts = [p.astype(float) for p in parts if p.dtype.kind == "f"]
    return np.concatenate(parts) if parts else np.zeros(1)


def bench_robot(repeats: int = 2, robot: str = "planar2") -> None:
    """``occ bench robot [--robot planar2|panda]``: the critic with the arm in the loop on ``paper``, 50 s
    simulated at the 1 kHz inner rate; the best of ``repeats`` wall times and the real-time factor."""
    arm = load_robot(robot)
    sc = build_scenario("paper", x0=arm.default_start, p0=arm.default_start)
    truth = cached_ground_truth(sc.problem)
    options = RobotOptions(plant_report=False).for_robot(arm)
    e = exploration_noise([0], sc.steps, 1, registry.spec("lstdq").default_noise).transpose(1, 0, 2)
    best = np.inf
    for _ in range(repeats):
        method = registry.make("lstdq", sc, truth, 1, {})
        t0 = time.perf_counter()
        simulate_robot(sc, method, arm, options, e)
        best = min(best, time.perf_counter() - t0)
    simulated = sc.steps * sc.spec.sample_time
    inner = int(round(simulated * options.inner_rate_hz))
    _emit({"bench": "robot", "robot": arm.name, "method": "lstdq", "inner_loop": options.inner_loop,
           "simulated_s": simulated, "inner_rate_hz": options.inner_rate_hz, "inner_steps": inner,
           "wall_s": round(best, 3), "us_per_inner_step": round(best / inner * 1e6, 2),
           "real_time_factor": round(simulated / best, 1)})


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux


def bench_ensemble(batch: int | None = None, steps: int = 26000, repeats: int = 1, method: str = "critic") -> None:
    """Seed-steps per second of the ensemble engine for ``method`` (the recommended critic) on ``episodic``.

    With ``batch`` one line for that batch, measured in this process (``peak_rss_mb`` is the peak of
    the whole process: imports, ground truth and the run). Without, one line per batch size 1, 10,
    100, 1000, each in its own process so that each peak is its own.
    """
    if batch is None:
        for b in (1, 10, 100, 1000):
            subprocess.run([sys.executable, "-m", "toolkit", "bench", "ensemble", "--batch", str(b), "--steps",
                            str(steps)], check=True)
        return
    sc = build_scenario("episodic", steps=steps)
    t0 = time.perf_counter()
    optimum_cost(sc, cached_ground_truth(sc.problem))  # once per scenario: the ground truth and the optimum's cost
    truth_s = time.perf_counter() - t0
    # load the compiled drivers: the per-run one (2 seeds) and the tile loop, which a block of TILE seeds takes
    for seeds in (2, TILE):
        run(build_scenario("episodic", steps=50), method, seeds=range(seeds), traces=False)
    best, result = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run(sc, method, seeds=range(batch), traces=False)
        best = min(best, time.perf_counter() - t0)
    summary = result.across_seeds()
    _emit({"bench": "ensemble", "method": registry.resolve(method), "scenario": "episodic", "batch": batch, "steps": steps,
           "wall_s": round(best, 3), "seed_steps_per_s": round(batch * steps / best),
           "us_per_seed_step": round(best / (batch * steps) * 1e6, 3), "truth_s": round(truth_s, 3),
           "total_s": round(best + truth_s, 3), "peak_rss_mb": round(_peak_rss_mb(), 1),
           "threads": numba.get_num_threads(), "K1_relerr_median": summary.get("K1_relerr_median"),
           "includes": "critic, closed loop, score against the ground truth at every step, LQR reference run, "
                       "metrics (total_s adds the ground truth and the optimum's cost, computed once per scenario; "
                       "the compiled drivers loaded before)"})


def dimension_scenario(n: int, steps: int):
    """The paper's profile (53) in n dimensions: ``Ae(k) = a(k) I + 0.01 N`` (N the upper shift, a weak
    coupling), ``Be(k) = b(k) I`` (m = n), ``U = 0.99 I``, ``G = I``, ``S1 = I``, ``R1 = 0.2 I``,
    re-triggered every 300 steps: l = 2n, and the Q-function has (3n)(3n+1)/2 parameters."""
    base = paper_profile(steps)
    eye = np.eye(n)
    Ae = base.Ae[:, :1, :1] * eye + 0.01 * np.eye(n, k=1)
    Be = base.Be[:, :1, :1] * eye
    env = Environment(Ae, Be, name=f"paper x{n}")
    ref = Reference(U=0.99 * eye, G=eye, p0=np.full(n, 0.4), retrigger=300)
    weights = Weights(S1=eye, R1=0.2 * eye)
    spec = replace(SCENARIOS["episodic"], name=f"episodic-n{n}", steps=steps, warmup=min(500, steps // 2))
    return Scenario(spec=spec, env=env, ref=ref, weights=weights, problem=augment(env, ref, weights),
                    x0=np.full(n, 0.4))


def bench_dimension(dims=(1, 2, 3, 6), steps: int | None = None, batch: int = 2) -> None:
    """Microseconds per step of one critic (its per-run step only: no scoring, not the lanes) against the
    dimension n of x, for the recommended critic (LSTD-Q) and the paper's (EWRLS), with the exponent of a
    least-squares fit ``us ~ p^a`` over the parameter counts p = (l+m)(l+m+1)/2. Each size runs
    ``steps`` steps (default ``max(300, 60000 // p)``, so that small sizes are timed long enough),
    best of five."""
    numba.set_num_threads(1)  # one critic on one core
    fits = {}
    for n in dims:
        d = 3 * n
        n_steps = steps or max(300, 60000 // (d * (d + 1) // 2))
        sc = dimension_scenario(n, n_steps)
        truth = cached_ground_truth(sc.problem)
        inputs, scoring = engine_inputs(sc, truth)
        for name in ("lstdq", "paper"):
            noise = exploration_noise(range(batch), n_steps, sc.problem.m, registry.spec(name).default_noise)
            fused_block(registry.make(name, sc, truth, batch, {}), inputs, scoring, np.ascontiguousarray(noise[:, :5]),
                        1e100, score=False, reference=False, lanes=False)  # compile
            best = np.inf
            for _ in range(5):
                runner = registry.make(name, sc, truth, batch, {})
                t0 = time.perf_counter()
                fused_block(runner, inputs, scoring, noise, 1e100, score=False, reference=False, lanes=False)
                best = min(best, time.perf_counter() - t0)
            us = best / (batch * n_steps) * 1e6
            p = runner.basis.size
            fits.setdefault(name, []).append((p, us))
            _emit({"bench": "dimension", "method": name, "n": n, "l": sc.problem.l, "m": sc.problem.m,
                   "parameters": p, "steps": n_steps, "batch": batch, "us_per_step": round(us, 3), "threads": 1})
    for name, pts in fits.items():
        p, us = np.log([q for q, _ in pts]), np.log([u for _, u in pts])
        slope_all = float(np.polyfit(p, us, 1)[0])
        slope_last = float(np.polyfit(p[-2:], us[-2:], 1)[0])
        _emit({"bench": "dimension_fit", "method": name, "parameters": [q for q, _ in pts],
               "exponent_fit_all": round(slope_all, 2), "exponent_last_two": round(slope_last, 2),
               "target": "<= 2 (the EWRLS covariance update is O(p^2))",
               "note": "lstdq solves policy evaluation exactly at every step: a dense p x p solve, O(p^3)"
               if name == "lstdq" else "EWRLS (40)-(41): rank-one covariance update, O(p^2); (42)'s exact test "
               "runs only when a Weyl bound allows a reset"})

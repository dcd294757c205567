"""Benchmarks that print their figures, one JSON object per line (not timed tests: CI machines are noisy).

``occ bench core``: microseconds per step of every method on ``episodic`` and the wall time of a
whole ``occ simulate`` process on ``paper``. ``occ bench longrun --steps N``: a long run of the
recommended critic, streamed in chunks, with its memory and the boundedness of its estimates.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

import numpy as np

__all__ = ["bench_core", "bench_longrun"]


def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def bench_core(repeats: int = 3) -> None:
    from .runner import METHOD_DEFAULTS, make_method, truth_for
    from .scenarios import build_scenario
    from .simulate import exploration_noise, simulate

    sc = build_scenario("episodic")
    truth = truth_for(sc)
    dt = sc.spec.sample_time
    for name in METHOD_DEFAULTS:
        e = exploration_noise([0], sc.steps, sc.problem.m, METHOD_DEFAULTS[name]["noise"])
        best = np.inf
        for _ in range(repeats if name != "indirect" else 1):
            method = make_method(name, sc, truth, 1, {})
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
    from .environment import paper_profile
    from .metrics import relative_error
    from .riccati import frozen_dare
    from .runner import METHOD_DEFAULTS, make_method
    from .scenarios import build_scenario
    from .simulate import simulate_chunks

    sc = build_scenario("episodic", steps=chunk)
    method = make_method("critic", sc, None, 1, {})
    sigma = METHOD_DEFAULTS["lstdq"]["noise"]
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
        finite &= bool(np.all(np.isfinite(tr.x)) and np.all(np.isfinite(method.theta)) and np.all(np.isfinite(method.stats)))
        max_theta = max(max_theta, float(np.abs(method.theta).max()))
        max_stats = max(max_stats, float(np.abs(method.stats).max()))
        rss_samples.append(_rss_mb())
        metric_s += time.perf_counter() - t1
    wall = time.perf_counter() - t0
    _emit({"bench": "longrun", "method": "lstdq", "steps": steps, "chunk": chunk, "wall_s": round(wall, 2),
           "us_per_step_simulation": round((wall - metric_s) / steps * 1e6, 2),
           "metrics_s": round(metric_s, 2), "finite": finite,
           "K1_relerr_vs_frozen_dare_max": worst_err, "K1_steps_over_5pct": over5, "K1_steps_scored": count,
           "max_abs_theta": max_theta, "max_abs_statistics": max_stats,
           "rss_mb_before": round(rss0, 1), "rss_mb_first_chunk": round(rss_samples[0], 1),
           "rss_mb_last_chunk": round(rss_samples[-1], 1), "rss_mb_max": round(max(rss_samples), 1),
           "diagnostics": method.diagnostics()[0]})


def bench_robot(repeats: int = 2) -> None:
    """The critic with the planar2 arm in the loop on ``paper``: 50 s simulated at the 1 kHz inner rate."""
    from .robot import RobotOptions, load_robot
    from .robot.loop import simulate_robot
    from .runner import METHOD_DEFAULTS, make_method, truth_for
    from .scenarios import build_scenario
    from .simulate import exploration_noise

    sc = build_scenario("paper")
    truth = truth_for(sc)
    robot = load_robot("planar2")
    options = RobotOptions()
    e = exploration_noise([0], sc.steps, 1, METHOD_DEFAULTS["lstdq"]["noise"])
    best = np.inf
    for _ in range(repeats):
        method = make_method("lstdq", sc, truth, 1, {})
        t0 = time.perf_counter()
        simulate_robot(sc, method, robot, options, e)
        best = min(best, time.perf_counter() - t0)
    simulated = sc.steps * sc.spec.sample_time
    inner = int(sc.steps * sc.spec.sample_time * options.inner_rate_hz)
    _emit({"bench": "robot", "robot": "planar2", "method": "lstdq", "simulated_s": simulated,
           "inner_rate_hz": options.inner_rate_hz, "inner_steps": inner, "wall_s": round(best, 3),
           "us_per_inner_step": round(best / inner * 1e6, 2), "real_time_factor": round(simulated / best, 1)})

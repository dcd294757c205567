"""``occ bench robot [--robot planar2|panda]``: the critic with the arm in the loop on ``paper``, 50 s
simulated at the 1 kHz inner rate; the best of ``repeats`` wall times and the real-time factor."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["bench_robot"]


def bench_robot(robot: str = "planar2", repeats: int = 2) -> dict:
    from ..runner import METHOD_DEFAULTS, make_method, truth_for
    from ..scenarios import build_scenario
    from ..simulate import exploration_noise
    from .loop import RobotOptions, simulate_robot
    from .model import load_robot

    arm = load_robot(robot)
    sc = build_scenario("paper", x0=arm.default_start, p0=arm.default_start)
    truth = truth_for(sc)
    options = RobotOptions(plant_report=False).for_robot(arm)
    e = exploration_noise([0], sc.steps, 1, METHOD_DEFAULTS["lstdq"]["noise"])
    best = np.inf
    for _ in range(repeats):
        method = make_method("lstdq", sc, truth, 1, {})
        t0 = time.perf_counter()
        simulate_robot(sc, method, arm, options, e)
        best = min(best, time.perf_counter() - t0)
    simulated = sc.steps * sc.spec.sample_time
    inner = int(round(simulated * options.inner_rate_hz))
    return {"bench": "robot", "robot": arm.name, "method": "lstdq", "inner_loop": options.inner_loop,
            "simulated_s": simulated, "inner_rate_hz": options.inner_rate_hz, "inner_steps": inner,
            "wall_s": round(best, 3), "us_per_inner_step": round(best / inner * 1e6, 2),
            "real_time_factor": round(simulated / best, 1)}

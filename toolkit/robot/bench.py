"""``occ bench robot [--robot planar2|panda]``: the critic with the arm in the loop on ``paper``, 50 s
simulated at the 1 kHz inner rate; the best of ``repeats`` wall times and the real-time factor."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["bench_robot"]


def bench_robot(robot: str = "planar2", repeats: int = 2) -> dict:
    from ..critics import registry
    from ..engine.noise import exploration_noise
    from ..model.scenarios import build_scenario
    from ..truth.ground_truth import cached_ground_truth
    from .loop import RobotOptions, simulate_robot
    from .model import load_robot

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
    return {"bench": "robot", "robot": arm.name, "method": "lstdq", "inner_loop": options.inner_loop,
            "simulated_s": simulated, "inner_rate_hz": options.inner_rate_hz, "inner_steps": inner,
            "wall_s": round(best, 3), "us_per_inner_step": round(best / inner * 1e6, 2),
            "real_time_factor": round(simulated / best, 1)}

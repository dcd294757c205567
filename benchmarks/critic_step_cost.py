"""Where a critic's step goes: µs per seed-step of the fused engine on ``episodic``, one thread.

    python benchmarks/critic_step_cost.py                       # the rows of issue 11's closing note
    python benchmarks/critic_step_cost.py drift '{"solve_every": 2}'

Each row: ``run(episodic, method, seeds=range(64), params, traces=False, threads=1)``, best of 3
after one warm-up run (closed loop, critic, score against the ground truth and the lqr reference run
included, as in ``occ bench ensemble``; one thread, so the figures do not depend on the machine's
cores). ``lqr`` is the engine without a critic.
"""

from __future__ import annotations

import json
import sys
import time

ROWS = (("drift", {}), ("drift", {"sweeps": 1}), ("drift", {"solve_every": 2}), ("drift", {"solve_every": 100}),
        ("lstdq", {}), ("lqr", {}))


def cost(method: str, params: dict, seeds: int = 64, repeats: int = 3) -> float:
    from toolkit.model.scenarios import build_scenario
    from toolkit.study.run import run

    sc = build_scenario("episodic")
    run(sc, method, seeds=range(2), params=params, traces=False, threads=1)  # compile or load the driver
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(sc, method, seeds=range(seeds), params=params, traces=False, threads=1)
        best = min(best, time.perf_counter() - t0)
    return best / (seeds * sc.steps) * 1e6


def main() -> None:
    rows = ROWS if len(sys.argv) < 2 else ((sys.argv[1], json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}),)
    for method, params in rows:
        print(json.dumps({"method": method, "params": params, "us_per_seed_step": round(cost(method, params), 3),
                          "threads": 1, "scenario": "episodic"}), flush=True)


if __name__ == "__main__":
    main()

"""The lanes' driver against the per-run driver, for one method: ns per seed-step of
``toolkit.engine.soa.run_block_lanes`` and of ``toolkit.engine.fused.run_block`` on ``episodic`` (26 000 steps),
the method's step and the closed loop only (no score, no ``lqr`` reference), one thread, the same block and
noise for both; best of 2 each, the two drivers alternating.

    python benchmarks/lanes_speed.py --method drift            # batch 128
    python benchmarks/lanes_speed.py --method lstdq --batch 256
    python benchmarks/lanes_speed.py --method lstdq --dimension 2 --steps 2000   # n = 2 (occ bench dimension's task)

Prints one JSON line: both figures and their ratio (lanes / per run). The ratio is what to compare across
commits: the machine's speed drifts by up to 40 % within an hour here, and both drivers move with it.
"""

from __future__ import annotations

import argparse
import json
import time

import numba
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="drift")
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--steps", type=int, default=26000)
    parser.add_argument("--dimension", type=int, default=None,
                        help="run occ bench dimension's task of this n (the general loops) instead of episodic")
    args = parser.parse_args()

    from toolkit.critics import registry
    from toolkit.engine import fused, soa
    from toolkit.engine.lanes import TILE
    from toolkit.engine.noise import exploration_noise
    from toolkit.model.scenarios import build_scenario
    from toolkit.study.bench import dimension_scenario
    from toolkit.study.run import engine_inputs
    from toolkit.truth.ground_truth import cached_ground_truth

    numba.set_num_threads(1)
    name, B, steps = registry.resolve(args.method), args.batch, args.steps
    sc = build_scenario("episodic", steps=steps) if args.dimension is None else dimension_scenario(args.dimension, steps)
    truth = cached_ground_truth(sc.problem)
    inputs, (tr, scoring) = engine_inputs(sc, truth)
    pb = sc.problem
    noise = exploration_noise(range(B), steps, pb.m, registry.spec(name).default_noise)
    inputs = inputs._replace(x0=np.ascontiguousarray(np.broadcast_to(inputs.x0[0], (B, pb.n))))
    if not soa.has_lanes(registry.make(name, sc, truth, 1, {}).state):
        raise SystemExit(f"--method {name}: the method has no tile step (toolkit.engine.soa.has_lanes)")
    best = {"per_run": np.inf, "lanes": np.inf}
    for _ in range(3):  # the first round compiles (if the cache is cold) and is not counted
        for label, driver in (("per_run", fused.run_block), ("lanes", soa.run_block_lanes)):
            runner = registry.make(name, sc, truth, B, {})
            out = fused.new_outputs(B)
            t0 = time.perf_counter()
            driver(runner.state, runner.settings, inputs, fused.Block(noise, 1e100, 0),
                   fused.no_truth(pb.n, pb.l - pb.n, pb.m), scoring, fused.no_reference(pb.m, pb.l), out)
            seconds = time.perf_counter() - t0
            if _ > 0:
                best[label] = min(best[label], seconds)
    ns = {k: round(v * 1e9 / (B * steps), 1) for k, v in best.items()}
    print(json.dumps({"bench": "lanes_speed", "method": name, "batch": B, "steps": steps, "tile": TILE, "l": pb.l, "m": pb.m,
                      "per_run_ns_per_seed_step": ns["per_run"], "lanes_ns_per_seed_step": ns["lanes"],
                      "ratio": round(ns["lanes"] / ns["per_run"], 3)}), flush=True)


if __name__ == "__main__":
    main()

"""Where the lanes' driver spends its time: ns per seed-step of ``toolkit.engine.soa.run_block_lanes``
for ``lstdq`` on ``episodic`` (26 000 steps), whole, without the score against the ground truth (and
its summary), without the ``lqr`` reference run, and without both (the closed loop and the critic's
step). The driver's call alone on one block, the noise drawn beforehand, the tiles' scratch kept from one
call to the next (``toolkit.engine.scratch.ScratchPool``, as ``run`` keeps it from block to block); best of 2.

    python benchmarks/ensemble_split.py                 # batch 256, one thread
    python benchmarks/ensemble_split.py --batch 1000 --threads 2
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numba
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=26000)
    args = parser.parse_args()

    from toolkit.critics import registry
    from toolkit.engine import fused, scratch, soa
    from toolkit.engine.noise import exploration_noise
    from toolkit.model.scenarios import build_scenario
    from toolkit.study.run import engine_inputs
    from toolkit.truth.ground_truth import cached_ground_truth

    numba.set_num_threads(args.threads)
    steps, batch = args.steps, args.batch
    sc = build_scenario("episodic", steps=steps)
    truth = cached_ground_truth(sc.problem)
    inputs, (tr, scoring) = engine_inputs(sc, truth)
    noise = exploration_noise(range(batch), steps, sc.problem.m, registry.spec("lstdq").default_noise)
    inputs = inputs._replace(x0=np.ascontiguousarray(np.broadcast_to(inputs.x0[0], (batch, inputs.x0.shape[1]))))
    no_truth, no_scoring = fused.no_truth(1, 1, 1), fused.no_scoring()
    parts = {"whole": (tr, scoring, tr.K_opt), "no score": (no_truth, no_scoring, tr.K_opt),
             "no reference": (tr, scoring, tr.K_opt[:0]), "neither": (no_truth, no_scoring, tr.K_opt[:0])}
    row = {}
    pool = scratch.ScratchPool()  # the tiles' scratch kept from call to call, as run() keeps it from block to block
    for name, (truth_k, scoring_k, K_ref) in parts.items():
        best = np.inf
        for _ in range(2):
            runner = registry.make("lstdq", sc, truth, batch, {})
            outputs = fused.new_outputs(batch)
            t0 = time.perf_counter()
            soa.run_block_lanes(runner.state, runner.settings, inputs, fused.Block(noise, 1e100, 0), truth_k,
                                scoring_k, K_ref, outputs, pool=pool)
            best = min(best, time.perf_counter() - t0)
        row[name] = round(best / (batch * steps) * 1e9, 1)
    print(json.dumps({"bench": "ensemble_split", "method": "lstdq", "batch": batch, "threads": args.threads,
                      "ns_per_seed_step": row, "seed_steps_per_s_whole": round(1e9 / row["whole"]),
                      "load_average": [round(v, 2) for v in os.getloadavg()]}))


if __name__ == "__main__":
    main()

"""Seed-steps per second of the lanes' ensemble driver (toolkit.engine.soa.run_block_lanes) against the
per-run driver (toolkit.engine.fused.run_block) for ``lstdq``, on the scenario ``occ bench ensemble``
runs (``episodic``, 26 000 steps), against batch size and threads; one JSON line per measurement.

    python benchmarks/ensemble_soa.py                      # batches 64, 256, 1000; threads 1, 2; best of 3
    python benchmarks/ensemble_soa.py --batches 1000 --threads 2 --repeats 3

Each line is measured in its own process (so ``peak_rss_mb`` is that measurement's peak: imports, the
ground truth and the runs), after a warm-up run that loads the compiled drivers. ``end_to_end``: the
whole ``run(..., traces=False)`` as ``occ bench ensemble`` times it (noise (43) drawn per seed, the
blocks of 128 seeds, the metrics); ``kernel``: the driver's call alone on the whole batch as one block
(noise drawn beforehand). Best of ``--repeats``; the load average beside each line says how quiet the
machine was.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time


def _one(driver: str, batch: int, threads: int, repeats: int, steps: int) -> dict:
    import numba
    import numpy as np

    from toolkit.critics import registry
    from toolkit.engine import fused, soa
    from toolkit.engine.noise import exploration_noise
    from toolkit.model.scenarios import build_scenario
    from toolkit.study.run import engine_inputs, run
    from toolkit.truth.ground_truth import cached_ground_truth

    numba.set_num_threads(threads)
    lanes = driver == "lanes"
    sc = build_scenario("episodic", steps=steps)
    truth = cached_ground_truth(sc.problem)
    run(build_scenario("episodic", steps=50), "lstdq", seeds=range(2), traces=False, lanes=lanes)  # load the drivers
    end_to_end = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run(sc, "lstdq", seeds=range(batch), traces=False, lanes=lanes)
        end_to_end = min(end_to_end, time.perf_counter() - t0)
    inputs, (tr, scoring) = engine_inputs(sc, truth)
    noise = exploration_noise(range(batch), steps, sc.problem.m, registry.spec("lstdq").default_noise)
    inputs = inputs._replace(x0=np.ascontiguousarray(np.broadcast_to(inputs.x0[0], (batch, inputs.x0.shape[1]))))
    call = soa.run_block_lanes if lanes else fused.run_block
    kernel = np.inf
    for _ in range(repeats):
        runner = registry.make("lstdq", sc, truth, batch, {})
        outputs = fused.new_outputs(batch)
        t0 = time.perf_counter()
        call(runner.state, runner.settings, inputs, fused.Block(noise, 1e100, 0), tr, scoring, tr.K_opt, outputs)
        kernel = min(kernel, time.perf_counter() - t0)
    return {"bench": "ensemble_soa", "driver": driver, "method": "lstdq", "scenario": "episodic", "steps": steps,
            "batch": batch, "threads": numba.get_num_threads(), "repeats": repeats,
            "end_to_end_s": round(end_to_end, 3), "end_to_end_seed_steps_per_s": round(batch * steps / end_to_end),
            "kernel_s": round(kernel, 3), "kernel_seed_steps_per_s": round(batch * steps / kernel),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            "K1_relerr_median": result.across_seeds().get("K1_relerr_median"),
            "load_average": [round(v, 2) for v in os.getloadavg()]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[64, 256, 1000])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--drivers", nargs="+", default=["lanes", "per-run"], choices=["lanes", "per-run"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=26000)
    parser.add_argument("--one", nargs=3, metavar=("DRIVER", "BATCH", "THREADS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        driver, batch, threads = args.one
        print(json.dumps(_one(driver, int(batch), int(threads), args.repeats, args.steps)), flush=True)
        return
    for batch in args.batches:
        for threads in args.threads:
            for driver in args.drivers:
                subprocess.run([sys.executable, __file__, "--one", driver, str(batch), str(threads), "--repeats",
                                str(args.repeats), "--steps", str(args.steps)], check=True)


if __name__ == "__main__":
    main()

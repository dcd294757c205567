"""ns per seed-step of the score's pass (``toolkit.engine.score_lanes.score_range``): the gains of ``--runs``
runs of ``episodic`` (the optimal gains times 1.01) scored against the ground truth and summarised, best of
10 after one warm-up call, one thread.

    python benchmarks/score_cost.py
    python benchmarks/score_cost.py --runs 1
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="runs scored in one call (default 8)")
    args = ap.parse_args()
    from toolkit.engine import fused
    from toolkit.engine.score_lanes import score_range
    from toolkit.model.scenarios import build_scenario
    from toolkit.study.run import engine_inputs
    from toolkit.truth.ground_truth import cached_ground_truth

    sc = build_scenario("episodic")
    truth = cached_ground_truth(sc.problem)
    _, (tr, scoring) = engine_inputs(sc, truth)
    B = args.runs
    gains = np.ascontiguousarray(np.broadcast_to(truth.K_opt * 1.01, (B,) + truth.K_opt.shape))
    out = fused.new_outputs(B)._replace(gains=gains)
    tr, scoring = fused.contiguous_fields(tr), fused.contiguous_fields(scoring)
    score_range((0, B), out, tr, scoring)  # compile or load
    best = float("inf")
    for _ in range(10):
        t0 = time.perf_counter()
        score_range((0, B), out, tr, scoring)
        best = min(best, time.perf_counter() - t0)
    print(json.dumps({"runs": B, "ns_per_seed_step": round(best / (B * sc.steps) * 1e9, 1),
                      "K1_relerr_median": float(out.summary["K1_relerr_median"][0]), "load": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()

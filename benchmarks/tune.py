"""How each method's default exploration noise (43) was chosen: a small grid of sigma per method.

    python benchmarks/tune.py [--seeds 5]

Prints one markdown row per (scenario, method, sigma): median K1 error, worst-seed p95, worst-seed
frozen-time suboptimality p95 and unstable steps. The defaults in ``toolkit.critics.registry.METHODS (default_noise)``:
for the critics, the sigma <= 0.3 (noise of up to 75 % of x(0) = 0.4; more dominates the force the
arm applies) with the smallest worst-seed suboptimality p95 on ``episodic`` among those with zero
unstable steps (lstdq 0.1, paper 0.3); ``indirect`` is insensitive to sigma here and uses the
critic's 0.1, so the two model-free methods are compared under the same exploration.
"""

from __future__ import annotations

import argparse

import numpy as np

from toolkit.study.run import run
from toolkit.model.scenarios import build_scenario

GRID = {"lstdq": (0.03, 0.1, 0.3), "paper": (0.1, 0.3, 1.0), "indirect": (0.03, 0.1, 0.3)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    print("| scenario | method | sigma | K1 med | K1 p95 worst | subopt p95 worst | unstable |")
    print("|---|---|---|---|---|---|---|")
    for scenario in ("paper", "episodic"):
        sc = build_scenario(scenario)
        for method, sigmas in GRID.items():
            for sigma in sigmas:
                res = run(sc, method, seeds=range(args.seeds), noise=sigma)
                M = res.metrics
                sub = max(float(m["frozen_subopt_p95"]) for m in M)
                print(f"| {scenario} | {method} | {sigma} | {np.median([m['K1_relerr_median'] for m in M]):.4f} "
                      f"| {max(m['K1_relerr_p95'] for m in M):.4f} | {sub:.4g} "
                      f"| {sum(m['unstable_steps'] for m in M)} |", flush=True)


if __name__ == "__main__":
    main()

"""The lower bound of the cost ratio of a learner that starts from K = 0 and needs j samples before its
first gain: K = 0 for j steps, then the time-varying optimum ``K_opt(k)`` exactly, no noise, on the
``paper`` scenario at the three weight cases of Section IV, against the noise-free optimum
(docs/studies/self-tuning.md, section 11).

    python benchmarks/learner_start_bound.py
"""

import numpy as np

from toolkit.model.scenarios import build_scenario
from toolkit.truth.ground_truth import ground_truth

WAITS = (1, 2, 3, 6, 7, 12)
"""The samples before the first gain: 6 and 12 are p and 2p of one axis (the frozen and the drift model)."""


def cost(scenario, truth, wait: int) -> float:
    """(44) summed over the run with ``K = 0`` for the first ``wait`` steps and ``K_opt(k)`` after."""
    problem = scenario.problem
    eta = np.concatenate([np.atleast_1d(scenario.x0), np.atleast_1d(scenario.ref.p0)]).astype(float)
    total = 0.0
    for k in range(problem.steps):
        K = truth.K_opt[k] if k >= wait else np.zeros_like(truth.K_opt[k])
        f = -K @ eta
        total += eta @ problem.S @ eta + f @ problem.R @ f
        eta = problem.A[k] @ eta + problem.B[k] @ f
    return total


def main():
    for S1, R1 in ((1.0, 0.2), (1.0, 0.01), (0.5, 0.2)):
        scenario = build_scenario("paper", S1=S1, R1=R1)
        truth = ground_truth(scenario.problem)
        optimum = cost(scenario, truth, 0)
        print(f"S1={S1} R1={R1}: " + ", ".join(f"j={j}: {cost(scenario, truth, j) / optimum:.3f}" for j in WAITS))


if __name__ == "__main__":
    main()

"""How far the exact frozen-time DARE gain is from the time-varying optimum on tasks of the family: the
K1 error (median and 95th percentile after the warm-up) of ``frozen.K`` against ``K_opt``, and of the
frozen gain one step late. A learner that tracks the frozen optimum, however exactly, has this error
(docs/studies/self-tuning.md, section 11).

    python benchmarks/frozen_gain_gap.py FAMILY_SEED I,J,...
"""

import sys

import numpy as np

from toolkit.model.tasks import TaskFamily, draw_tasks
from toolkit.truth.ground_truth import ground_truth


def main(family_seed: int, indices):
    family = TaskFamily()
    tasks = draw_tasks(family, family_seed, max(indices) + 1)
    for i in indices:
        scenario = tasks[i].scenario()
        n = scenario.problem.n
        truth = ground_truth(scenario.problem)
        K_opt, K_frozen = truth.K_opt[:, :, :n], truth.frozen.K[:, :, :n]
        now = np.linalg.norm(K_frozen - K_opt, axis=(1, 2)) / np.linalg.norm(K_opt, axis=(1, 2))
        late = np.linalg.norm(K_frozen[:-1] - K_opt[1:], axis=(1, 2)) / np.linalg.norm(K_opt[1:], axis=(1, 2))
        w = family.warmup
        print(f"family{family_seed}-task{i} n={n}: frozen DARE against the optimum, K1 median {np.median(now[w:]):.4f}, "
              f"p95 {np.percentile(now[w:], 95):.4f}; one step late: median {np.median(late[w:]):.4f}")


if __name__ == "__main__":
    main(int(sys.argv[1]), [int(x) for x in sys.argv[2].split(",")])

"""Is a learnt gain late, jittery or biased? For tasks of the family, the K1 error of the learnt gain
against the optimum shifted by L steps (a late estimate has its smallest error at some L > 0), against
the exact frozen-time gain after a moving mean over w steps (jitter falls with w, a bias does not), and
by the phase of the re-trigger of (46) (docs/studies/self-tuning.md, section 12).

    python benchmarks/gain_bias.py FAMILY_SEED I,J,... [METHOD [PARAMS_JSON]]
"""

import json
import sys

import numpy as np

from toolkit.model.tasks import TaskFamily, draw_tasks
from toolkit.study.run import run


def _relative(K, K_ref):
    return np.linalg.norm(K - K_ref, axis=(1, 2)) / np.linalg.norm(K_ref, axis=(1, 2))


def main(family_seed, indices, method="self-tuning", params=None):
    family = TaskFamily()
    tasks = draw_tasks(family, family_seed, max(indices) + 1)
    w0 = family.warmup
    for i in indices:
        task = tasks[i]
        scenario = task.scenario()
        n = scenario.problem.n
        res = run(scenario, method, seeds=[task.noise_seed], params=params, traces=True)
        K = res.trace.K[:, 0][:, :, :n]
        K_opt, K_frozen = res.truth.K_opt[:, :, :n], res.truth.frozen.K[:, :, :n]
        N = len(K)
        late = ", ".join(f"L={L}: {np.median(_relative(K[w0 + L:], K_opt[w0:N - L])):.4f}" for L in (0, 1, 4, 16, 32))
        d = ((K - K_frozen)[w0:].reshape(N - w0, -1)
             / np.linalg.norm(K_frozen[w0:].reshape(N - w0, -1), axis=1, keepdims=True))
        means = []
        for w in (1, 10, 50, 300):
            smooth = np.stack([np.convolve(d[:, j], np.ones(w) / w, mode="same") for j in range(d.shape[1])], 1)
            means.append(f"w={w}: {np.median(np.linalg.norm(smooth, axis=1)):.4f}")
        phase = np.arange(w0, N) % family.retrigger
        e = np.linalg.norm(d, axis=1)
        phases = ", ".join(f"{lo}-{hi}: {np.median(e[(phase >= lo) & (phase < hi)]):.4f}"
                           for lo, hi in ((0, 10), (10, 50), (50, 150), (150, family.retrigger)))
        print(f"family{family_seed}-task{i} {method}\n  against K_opt(k - L): {late}\n"
              f"  against the frozen gain, moving mean over w steps: {', '.join(means)}\n"
              f"  against the frozen gain by steps since the re-trigger: {phases}")


if __name__ == "__main__":
    main(int(sys.argv[1]), [int(x) for x in sys.argv[2].split(",")], *(sys.argv[3:4] or []),
         *([json.loads(sys.argv[4])] if len(sys.argv) > 4 else []))

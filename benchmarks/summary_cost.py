"""What a run's summary costs: ns per seed-step of :func:`toolkit.engine.score.summarise_rows` on the
per-step scores of real runs (``episodic``, 26 000 steps, seeds 0-3 of ``lstdq`` and of ``drift``), and
on scores in random order (errors of about 1 % and a settling start: the hard case of a selection that
branches), against the full selection it replaced (:func:`toolkit.engine.order_statistics.select` on
all the scored values). Best of 5, one thread.

    python benchmarks/summary_cost.py
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
from numba import njit

from toolkit.engine import fused
from toolkit.engine.order_statistics import select
from toolkit.engine.score import StepScores, summarise_rows
from toolkit.model.scenarios import build_scenario
from toolkit.study.run import engine_inputs, run
from toolkit.truth.ground_truth import cached_ground_truth


@njit(cache=False)
def _pair(rows, mask, low, high, scratch):
    acc = 0.0
    for b in range(rows.shape[0]):
        n = 0
        for k in range(rows.shape[1]):
            if mask[k]:
                scratch[n] = rows[b, k]
                n += 1
        acc += select(scratch, 0, n - 1, low)
        if high > low:
            acc += select(scratch, low + 1, n - 1, high)
    return acc


def _full(scores, scoring, scratch):
    """The selections of :func:`toolkit.engine.score.summarise_one`, each by the full selection."""
    e1, e2, sub, ez, ef = scores
    median, p95, median_x, p95_x = (int(r) for r in scoring.ranks)
    after = scoring.after
    return (_pair(e1, after, median, p95, scratch) + _pair(e2, scoring.scored2, median_x, p95_x, scratch)
            + _pair(sub, after, median, p95, scratch) + _pair(e2, after, median, p95, scratch)
            + _pair(ez, after, median, median, scratch) + _pair(ef, after, median, median, scratch))


def main() -> None:
    sc = build_scenario("episodic")
    _, (_, scoring) = engine_inputs(sc, cached_ground_truth(sc.problem))
    N = sc.steps
    rng = np.random.default_rng(0)
    settle = np.exp(-np.arange(N) / 200.0)

    def errors():
        return 0.01 * np.abs(rng.standard_normal((64, N))) + settle

    cases = {"random order": StepScores(errors(), errors(), errors(), errors(), errors())}
    for method in ("lstdq", "drift"):
        rows = run(sc, method, seeds=range(4), traces=True).scores
        cases[f"{method}, seeds 0-3"] = StepScores(*(np.ascontiguousarray(np.stack([r[i] for r in rows]))
                                                     for i in range(5)))
    for case, scores in cases.items():
        B = scores[0].shape[0]
        out = fused.new_outputs(B).summary
        timed = {}
        for name, call in (("summarise_rows", lambda: summarise_rows(scores, scoring, out)),
                           ("full selection", lambda: _full(scores, scoring, np.empty(N)))):
            call()
            best = np.inf
            for _ in range(5):
                t0 = time.perf_counter()
                call()
                best = min(best, time.perf_counter() - t0)
            timed[name] = round(best / (B * N) * 1e9, 1)
        print(json.dumps({"bench": "summary_cost", "scores": case, "steps": N, "runs": B, "ns_per_seed_step": timed,
                          "load_average": [round(v, 2) for v in os.getloadavg()]}), flush=True)


if __name__ == "__main__":
    main()

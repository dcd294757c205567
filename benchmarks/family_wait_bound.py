"""The lower bound of the cost ratio on each task of the family for a learner that waits j samples before
its first gain: ``K = 0`` (the prior ``H0 = I``) for j steps, then the time-varying optimum ``K_opt(k)``
exactly, no noise, against the noise-free optimum (the cost ``cost_opt`` of ``occ bench generalise``).
The family's version of ``benchmarks/learner_start_bound.py`` (docs/studies/self-tuning.md, section 17).

    python benchmarks/family_wait_bound.py --family-seed 12 --tasks 100 [--family-option two_axis_fraction=1] [--rows /tmp/g/tasks.csv]

Two waits per task: ``j = p = d(d+1)/2`` (the unknowns of a frozen Q-function, d = l + m: the first gain
of a model-free critic, ``self-tuning``'s ``first_improve``) and ``j = n + m`` (the unknowns of a row of the
environment's model ``[Ae Be]``: the first gain a certainty-equivalence learner such as ``indirect`` could
make). A task whose bound at ``j = p`` is above the family's cost gate (1.2) fails that gate for any
critic that learns the Q-function from samples alone. With ``--rows`` (a ``tasks.csv`` of ``occ bench
generalise``) each method's cost-ratio failures are split into those above and below the bound.

Two more per task, from the engine's ``lqr`` reference run (``cost_lqr``: the optimal gains ``K_opt(k)`` from
the start under the noise a run applied, the task's noise seed): ``noise_floor`` under the recommended
critic's sigma held constant (an ``indirect`` run at that noise: it has no exploration schedule), what
exploring at the run's sigma costs a learner that knew the optimum from the first step, so a critic whose
exploration factor is at least 1 cannot pass the cost gate where it is above; ``exploration_cost`` under the
recommended critic's own schedule (its factor times sigma), what its exploration alone costs.
"""

from __future__ import annotations

import argparse
import csv
import json

import numpy as np

from toolkit.critics import registry
from toolkit.critics.baselines import LQRMethod
from toolkit.engine.stepwise import simulate
from toolkit.model.tasks import draw_tasks, with_options
from toolkit.study.generalise import TASK_GATES, parse_family_options, wilson_interval
from toolkit.study.metrics import tracking_cost
from toolkit.study.run import optimum_cost, run
from toolkit.truth.ground_truth import cached_ground_truth


def waited_cost(scenario, K_opt: np.ndarray, wait: int) -> float:
    """(44) over the run, noise-free, with ``K = 0`` for the first ``wait`` steps and ``K_opt(k)`` after."""
    K = K_opt.copy()
    K[:wait] = 0.0
    pb = scenario.problem
    tr = simulate(pb, scenario.env, scenario.ref, LQRMethod(K, 1), scenario.x0, np.zeros((scenario.steps, 1, pb.m)))
    return float(tracking_cost(tr.x, tr.xd, tr.f, scenario.weights.S1, scenario.weights.R1)[0])


def bounds(task) -> dict:
    sc = task.scenario()
    truth = cached_ground_truth(sc.problem)
    opt = optimum_cost(sc, truth)
    l, m, n = sc.problem.l, sc.problem.m, sc.problem.n
    p = (l + m) * (l + m + 1) // 2
    # the engine's lqr reference run: the optimal gains under the noise a run applied
    sigma = registry.spec("critic").default_noise
    floor = run(sc, "indirect", seeds=[task.noise_seed], noise=sigma, traces=False).metrics[0]["cost_lqr"]  # no schedule
    explored = run(sc, "critic", seeds=[task.noise_seed], traces=False).metrics[0]["cost_lqr"]  # its own schedule
    return {"task": task.name, "n": n, "p": p, "R1": float(np.diag(sc.weights.R1)[0]),
            "bound_p": waited_cost(sc, truth.K_opt, p) / opt, "bound_nm": waited_cost(sc, truth.K_opt, n + m) / opt,
            "noise_floor": floor / opt, "exploration_cost": explored / opt}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family-seed", type=int, required=True)
    ap.add_argument("--tasks", type=int, default=100)
    ap.add_argument("--family-option", action="append", default=[], metavar="NAME=VALUE",
                    help="a TaskFamily parameter, as occ bench generalise's")
    ap.add_argument("--rows", default=None, help="a tasks.csv of occ bench generalise on the same tasks")
    a = ap.parse_args()
    gate = TASK_GATES["cost_ratio"]
    rows = [bounds(t) for t in draw_tasks(with_options(**parse_family_options(a.family_option)), a.family_seed, a.tasks)]
    for r in rows:
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()}))
    for n in (1, 2, None):
        sel = [r for r in rows if n is None or r["n"] == n]
        if not sel:
            continue
        above = sum(r["bound_p"] > gate for r in sel)
        lo, hi = wilson_interval(above, len(sel))
        print(json.dumps({"n": n or "all", "tasks": len(sel), "bound_p_above_gate": above,
                          "interval95": [round(lo, 3), round(hi, 3)],
                          "bound_nm_above_gate": sum(r["bound_nm"] > gate for r in sel),
                          "noise_floor_above_gate": sum(r["noise_floor"] > gate for r in sel),
                          "exploration_cost_above_gate": sum(r["exploration_cost"] > gate for r in sel),
                          "bound_p_median": round(float(np.median([r["bound_p"] for r in sel])), 4),
                          "bound_p_worst": round(max(r["bound_p"] for r in sel), 4)}))
    if a.rows:
        by_task = {r["task"]: r for r in rows}
        runs = [r for r in csv.DictReader(open(a.rows)) if r["task"] in by_task]
        for method in dict.fromkeys(r["method"] for r in runs):
            mine = [r for r in runs if r["method"] == method]
            cost_fail = [r for r in mine if float(r["cost_ratio"]) > gate]
            print(json.dumps({"method": method, "tasks": len(mine), "passed": sum(r["passed"] == "True" for r in mine),
                              "cost_ratio_failures": len(cost_fail),
                              "of_which_bound_p_above_gate": sum(by_task[r["task"]]["bound_p"] > gate for r in cost_fail),
                              "of_which_noise_floor_above_gate": sum(by_task[r["task"]]["noise_floor"] > gate
                                                                     for r in cost_fail),
                              "of_which_exploration_cost_above_gate": sum(by_task[r["task"]]["exploration_cost"] > gate
                                                                          for r in cost_fail),
                              "tasks_bound_p_above_gate_passed": sum(r["passed"] == "True" and
                                                                     by_task[r["task"]]["bound_p"] > gate for r in mine)}))


if __name__ == "__main__":
    main()

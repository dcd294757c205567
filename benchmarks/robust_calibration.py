"""Calibrate a critic's defaults for every gated case at once (issue 11: robustness across weights).

    python benchmarks/robust_calibration.py --method drift --trials 200 --out benchmarks/calibration/drift_gates

A seeded Optuna TPE study (multivariate, SQLite ``OUT/study.db``, resumable) on the tuning seeds
1000-1019 (disjoint from the evaluation seeds 0-19 of ``occ verify``). One objective, minimised: the
largest *gate ratio* over the cases, a statistic over its limit, so a value below 1 passes every gate
with the margin ``1 - value``:

* ``paper`` at the three Section IV weights (S1, R1) = (1, 0.2), (1, 0.01), (0.5, 0.2): the gates of
  :data:`toolkit.study.checks.TOLERANCES` (K1 median 1 %, worst K1 p95 5 %, worst frozen suboptimality
  p95 0.5 %, settle step of the median seed 50, no unstable frozen loop after the warm-up);
* ``paper`` (1, 0.2) also issue 11's cost ratio 2 and settle step 25;
* ``episodic`` (1, 0.2): issue 11's cost ratio 1.05 (its excess over 1 against 0.05), K1 median 0.5 %,
  worst K1 p95 2 %, K2 median 1 %, settle step of the median seed 300, no unstable step;
* ``paper --steps 2600``: K2 error median over steps 1500-2599 2 %; ``envs/abrupt.csv``: re-learnt
  within 100 steps (worst seed), cost ratio 1.1 (its excess against 0.1) (``benchmarks/issue11.py``).

Warm start: ``--enqueue FILE`` (a trials.csv of an earlier study) asks that study's ten best trials
first, then TPE goes on from them.

20 tuning seeds: with 10 the chosen trial passed every gate on them (margin 0.88) and failed the settle
gate of S1 = 0.5 on the evaluation seeds (its median seed's settle step 123): the median seed's strict
settle step is a fragile statistic. The search space is written below (``SPACES``); a parameter left out keeps its default. Writes
``trials.csv`` (every trial: its parameters, the objective, each gate ratio) and ``best.json`` (the
trial with the smallest objective).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from pathlib import Path


from toolkit.model.scenarios import build_scenario
from toolkit.study.checks import TOLERANCES, case_statistics
from toolkit.study.run import run

SEEDS = tuple(range(1000, 1020))
CASES = {
    "paper_1_0.2": ("paper", 1.0, 0.2),
    "paper_1_0.01": ("paper", 1.0, 0.01),
    "paper_0.5_0.2": ("paper", 0.5, 0.2),
    "episodic_1_0.2": ("episodic", 1.0, 0.2),
}
SPACES = {  # name: (low, high, log, integer)
    "drift": {
        "forgetting": (0.93, 0.995, False, False),
        "forgetting_fast": (0.8, 0.97, False, False),
        "fast_steps": (30, 1000, True, True),
        "sweeps_fast": (1, 3, False, True),
        "first_improve": (2, 12, False, True),
        "reg": (1e-8, 1e-3, True, False),
        "reg_drift": (1e-6, 1e-1, True, False),
        "reg_fast": (1e-8, 1e-4, True, False),
        "sweeps": (1, 3, False, True),
        "cd_ratio": (100.0, 5000.0, True, False),
        "w_pow": (0.5, 2.0, False, False),
        "explore_start": (1.0, 8.0, False, False),
        "explore_start_steps": (0, 40, False, True),
        "explore_info": (1.0, 4.0, False, False),
        "explore_half": (10.0, 1000.0, True, False),
        "noise": (0.005, 0.04, True, False),
    },
    "lstdq": {
        "forgetting": (0.8, 0.995, False, False),
        "reg": (1e-9, 1e-2, True, False),
        "noise": (0.005, 0.3, True, False),
    },
}


def gate_ratios(method: str, params: dict, seeds=SEEDS) -> dict:
    """Every gate's statistic over its limit (``inf`` for a divergence or an unstable step)."""
    params = dict(params)
    noise = params.pop("noise", None)
    out = {}
    for case, (name, S1, R1) in CASES.items():
        sc = build_scenario(name, S1=S1, R1=R1)
        res = run(sc, method, seeds=seeds, params=params, noise=noise, traces=False, threads=1)
        s = case_statistics(res)  # the statistics occ verify compares with its tolerances
        if s["diverged"]:
            out[f"{case}:diverged"] = math.inf
            continue
        out[f"{case}:unstable"] = math.inf if s["unstable"] else 0.0
        if name == "paper":
            out[f"{case}:K1_median"] = s["K1_median"] / TOLERANCES["K1_median"]
            out[f"{case}:K1_p95"] = s["K1_p95"] / TOLERANCES["K1_p95"]
            out[f"{case}:subopt_p95"] = s["subopt_p95"] / TOLERANCES["subopt_p95"]
            out[f"{case}:settle"] = s["settle"] / (25 if (S1, R1) == (1.0, 0.2) else TOLERANCES["settle"])
            if (S1, R1) == (1.0, 0.2):
                out[f"{case}:cost_ratio"] = s["cost_ratio"] / 2.0
        else:
            out[f"{case}:cost_ratio"] = (s["cost_ratio"] - 1.0) / 0.05
            out[f"{case}:K1_median"] = s["K1_median"] / 0.005
            out[f"{case}:K1_p95"] = s["K1_p95"] / 0.02
            out[f"{case}:K2_median"] = s["K2_median"] / 0.01
            out[f"{case}:settle"] = s["settle"] / 300.0
    from issue11 import measure  # the issue's other two targets, measured as benchmarks/issue11.py does

    late = measure("paper2600", method, seeds, noise, params)
    out["paper2600:K2_late"] = late["K2_late_median"] / 0.02
    abrupt = measure("abrupt", method, seeds, noise, params)
    out["abrupt:relearn"] = abrupt["relearn_worst"] / 100.0
    out["abrupt:cost_ratio"] = (abrupt["cost_ratio"] - 1.0) / 0.1
    return out


def main() -> None:
    import optuna

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="drift", choices=sorted(SPACES))
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, default=len(SEEDS), help="tuning seeds 1000 .. 1000 + N - 1 (default 20)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--enqueue", type=Path, default=None, help="an earlier study's trials.csv: its 10 best first")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space = SPACES[args.method]
    study = optuna.create_study(study_name=f"{args.method}@gates", storage=f"sqlite:///{args.out / 'study.db'}",
                                direction="minimize", load_if_exists=True,
                                sampler=optuna.samplers.TPESampler(seed=args.seed, multivariate=True,
                                                                   n_startup_trials=20))
    start = time.perf_counter()
    done = len([t for t in study.trials if t.state.is_finished()])
    if args.enqueue is not None and not study.trials:
        rows = sorted(csv.DictReader(open(args.enqueue)), key=lambda r: float(r["objective"]))[:10]
        for r in rows:
            study.enqueue_trial({k: (int(float(r[k])) if space[k][3] else float(r[k])) for k in space if r.get(k)})
    for i in range(done, args.trials):
        trial = study.ask()
        params = {}
        for name, (lo, hi, log, integer) in space.items():
            params[name] = (trial.suggest_int(name, int(lo), int(hi), log=log) if integer
                            else trial.suggest_float(name, lo, hi, log=log))
        ratios = gate_ratios(args.method, params, seeds=tuple(range(1000, 1000 + args.seeds)))
        value = max(ratios.values())
        for k, v in ratios.items():
            trial.set_user_attr(k, v if math.isfinite(v) else 1e9)
        study.tell(trial, min(value, 1e9))
        worst = max(ratios, key=ratios.get)
        print(f"trial {i}: {value:.3f} (worst {worst}) best {study.best_value:.3f} "
              f"[{time.perf_counter() - start:.0f} s]", flush=True)
    trials = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    keys = sorted({k for t in trials for k in t.user_attrs})
    with open(args.out / "trials.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["number", "objective", *space, *keys])
        for t in trials:
            w.writerow([t.number, t.value, *(t.params.get(k) for k in space), *(t.user_attrs.get(k) for k in keys)])
    best = study.best_trial
    (args.out / "best.json").write_text(json.dumps(
        {"method": args.method, "seeds": list(range(1000, 1000 + args.seeds)), "cases": CASES, "trials": len(trials),
         "rule": "the trial with the smallest largest gate ratio", "best": {
             "number": best.number, "objective": best.value, "params": best.params, "ratios": best.user_attrs},
         "command": f"python benchmarks/robust_calibration.py --method {args.method} --trials {args.trials} "
                    f"--out {args.out}" + (f" --enqueue {args.enqueue}" if args.enqueue else "")
                    + (f" --seeds {args.seeds}" if args.seeds != len(SEEDS) else "")}, indent=2) + "\n")
    print(json.dumps(best.params), best.value)


if __name__ == "__main__":
    main()

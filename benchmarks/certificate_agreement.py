"""Does the certificate agree with the exact transition growth on every case and seed of ``occ verify``?

    python benchmarks/certificate_agreement.py                 # the cases of occ verify, seeds 0-19
    python benchmarks/certificate_agreement.py --all-methods   # every registered method on paper and episodic

For each case, every seed's applied gains (rerun on the per-step path) are certified
(:func:`toolkit.study.certify.seed_certificates`) and counted: the seeds the Lyapunov certificate
proves stable, the seeds whose exact window contraction (``transition_contracts``) says the same
(``agrees``), the seeds the single-rate bound ``sqrt(c2/c1) (1 - 1/c2)^(T/2)`` alone would have certified
within the window (``single_rate_certified``, ``single_rate_agree``: the certificate before the
per-step bound), and the seeds whose frozen check counts an unstable step. Prints one JSON object
per case and a last line with the totals; exits 1 if any seed disagrees. The family case certifies
each task's seeds (``task.noise_seed + j``, as ``occ verify`` runs them) on the task's own scenario
(a quarter of the tasks have two coupled axes, n = 2).
"""

from __future__ import annotations

import json
import math
import sys
import time


def cases(all_methods: bool):
    from toolkit.critics.registry import NAMES
    from toolkit.study.verify import CASES, Case

    if not all_methods:
        return list(CASES.values())
    return [Case(f"{m}_{sc}", sc, 1.0, 0.2, method=m) for sc in ("paper", "episodic") for m in NAMES if m != "critic"]


def single_rate_certified(c: dict) -> bool:
    """The single-rate bound (Q = I) below 1 within the window: ``log(c2/c1) / -log(1 - 1/c2) < max_window``."""
    c1, c2 = c["c1"], c["c2"]
    if not math.isfinite(c2):
        return False
    return math.floor(math.log(c2 / c1) / -math.log1p(-1.0 / c2)) + 1 <= c["max_window"]


def main(argv) -> int:
    from toolkit.model.scenarios import build_scenario
    from toolkit.model.tasks import TaskFamily, draw_tasks
    from toolkit.study.certify import seed_certificates

    total = {"seeds": 0, "certified": 0, "agree": 0, "single_rate_certified": 0, "single_rate_agree": 0,
             "frozen_unstable_seeds": 0, "diverged": 0}
    for case in cases("--all-methods" in argv):
        t0 = time.perf_counter()
        if case.scenario == "family":
            certs = [c for task in draw_tasks(TaskFamily(), case.family_seed, case.tasks)
                     for c in seed_certificates(task.scenario(), case.method,
                                                [task.noise_seed + j for j in range(case.seeds)],
                                                params=dict(case.params))]
        else:
            sc = build_scenario(case.scenario, S1=case.S1, R1=case.R1)
            certs = seed_certificates(sc, case.method, range(case.seeds), params=dict(case.params))
        ok = [c for c in certs if c is not None]
        row = {"case": case.name, "method": case.method, "seeds": len(certs),
               "disagreeing": [i for i, c in enumerate(certs) if c is not None and not c["agrees"]],
               "certified": sum(c["certified"] for c in ok), "agree": sum(c["agrees"] for c in ok),
               "single_rate_certified": sum(single_rate_certified(c) for c in ok),
               "single_rate_agree": sum(single_rate_certified(c) == c["transition_contracts"] for c in ok),
               "transition_contracts": sum(c["transition_contracts"] for c in ok),
               "frozen_unstable_seeds": sum(c["frozen_unstable_steps"] > 0 for c in ok),
               "diverged": len(certs) - len(ok), "rate_worst": max((c["rate"] for c in ok), default=None),
               "wall_s": round(time.perf_counter() - t0, 1)}
        print(json.dumps(row), flush=True)
        for key in total:
            total[key] += row[key]
    print(json.dumps({"total": total}), flush=True)
    return 0 if total["agree"] == total["seeds"] - total["diverged"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

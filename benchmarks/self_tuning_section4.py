"""The Section IV weight cases of ``occ verify`` (the recommended critic's tolerances) for a method on
two seed sets: the verify seeds 0-19 and 40 other seeds (300-339), without the certificates.

    python benchmarks/self_tuning_section4.py [METHOD ...]      (default: self-tuning critic)

Prints one JSON line per method, case and seed set: the statistics, the gates and which failed.
"""

import json
import sys

from toolkit.critics import registry
from toolkit.model.scenarios import build_scenario
from toolkit.study.checks import case_statistics, within_tolerance
from toolkit.study.run import run
from toolkit.study.verify import CASES

SECTION_IV = ("paper_S1-1_R1-0.2", "paper_S1-1_R1-0.01", "paper_S1-0.5_R1-0.2", "episodic_S1-1_R1-0.2")
SEED_SETS = {"0-19": range(20), "300-339": range(300, 340)}


def main(methods):
    for method in methods:
        for name in SECTION_IV:
            case = CASES[name]
            sc = build_scenario(case.scenario, S1=case.S1, R1=case.R1)
            cost_opt = run(sc, registry.OPTIMUM, seeds=(0,), noise=0.0, traces=False).metrics[0]["cost"]
            tol = case.tolerance()
            for label, seeds in SEED_SETS.items():
                stats = case_statistics(run(sc, method, seeds=seeds, traces=False), cost_opt)
                checks = within_tolerance(stats, tol)
                print(json.dumps({"method": method, "case": name, "seeds": label,
                                  "stats": {k: float(v) for k, v in stats.items()}, "tolerance": tol,
                                  "failed": [k for k, ok in checks.items() if not ok]}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["self-tuning", "critic"])

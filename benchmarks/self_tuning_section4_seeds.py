"""The Section IV weight cases of ``occ verify`` seed by seed, for tuning: how many seeds fail their per-seed
gates (the case's tolerances on one seed's statistics), how many have unstable steps, the worst seed's K1
p95 and the cost ratio over the seeds, for the self-tuning critic with each parameter set given. The
seeds are 1000-1039 by default: no gate judges them (the gates use 0-19 and 300-339,
``benchmarks/self_tuning_section4.py``), so a choice may be made on them (docs/studies/self-tuning.md,
section 11).

    python benchmarks/self_tuning_section4_seeds.py '{"discount": false}' '{}' [--seeds 1000-1039]
"""

import json
import sys

from toolkit.critics import registry
from toolkit.model.scenarios import build_scenario
from toolkit.study.checks import case_statistics, within_tolerance
from toolkit.study.run import run
from toolkit.study.verify import CASES

from self_tuning_section4 import SECTION_IV, SEED_SETS  # the judging script beside this one (benchmarks/)

JUDGING = set().union(*SEED_SETS.values())


def main(argv):
    seeds = range(1000, 1040)
    if "--seeds" in argv:
        at = argv.index("--seeds")
        lo, hi = (int(v) for v in argv[at + 1].split("-"))
        seeds = range(lo, hi + 1)
        argv = argv[:at] + argv[at + 2:]
    if JUDGING & set(seeds):
        raise SystemExit("--seeds: the seeds 0-19 and 300-339 judge the critic; tune on others")
    for spec in argv or ["{}"]:
        params = json.loads(spec)
        print(spec)
        for name in SECTION_IV:
            case = CASES[name]
            sc = build_scenario(case.scenario, S1=case.S1, R1=case.R1)
            cost_opt = run(sc, registry.OPTIMUM, seeds=(0,), noise=0.0, traces=False).metrics[0]["cost"]
            tol = case.tolerance()
            failing, unstable, worst, reasons = 0, 0, 0.0, {}
            for s in seeds:
                stats = case_statistics(run(sc, "self-tuning", seeds=[s], params=params, traces=False), cost_opt)
                failed = [k for k, ok in within_tolerance(stats, tol).items() if not ok]
                for k in failed:
                    reasons[k] = reasons.get(k, 0) + 1
                failing += bool(failed)
                unstable += stats["unstable_all"] > 0
                worst = max(worst, stats["K1_p95"])
            every = case_statistics(run(sc, "self-tuning", seeds=seeds, params=params, traces=False), cost_opt)
            print(f"  {name}: {failing}/{len(seeds)} seeds fail {reasons}, {unstable} with unstable steps, "
                  f"worst K1 p95 {worst:.3f}, cost ratio {every['cost_ratio']:.3f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

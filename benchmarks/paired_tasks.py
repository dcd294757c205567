"""Two methods of one family run, task by task: each one's pass count with its Wilson interval, its
n = 1 / n = 2 split, median cost ratio, worst task and tasks unstable for more than 20 steps, and the
paired comparison (tasks both pass, only one passes; McNemar's exact two-sided test), from the
``tasks.csv`` of ``occ bench generalise --method A --method B --out DIR``.

    python benchmarks/paired_tasks.py DIR A B
"""

import csv
import math
import sys
from statistics import median

from toolkit.study.generalise import wilson_interval


def _mcnemar(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar p: the discordant pairs binomial(only_a + only_b, 1/2)."""
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def _describe(label, rows):
    passed = [r["passed"] == "True" for r in rows]
    lo, hi = wilson_interval(sum(passed), len(rows))
    cost = [float(r["cost_ratio"]) for r in rows]
    worst = max(rows, key=lambda r: (float(r["cost_ratio"]), float(r["K1_p95"])))
    unstable = sorted(((int(r["unstable_all"]), r["task"]) for r in rows if int(r["unstable_all"]) > 20), reverse=True)
    print(f"{label}: {sum(passed)} / {len(rows)} pass ({100 * sum(passed) / len(rows):.1f} %, Wilson "
          f"{100 * lo:.1f}-{100 * hi:.1f} %), median cost ratio {median(cost):.4g}")
    for n in ("1", "2"):
        part = [p for p, r in zip(passed, rows) if r["n"] == n]
        print(f"  n = {n}: {sum(part)} / {len(part)}")
    print(f"  K1 median (median task) {100 * median(float(r['K1_median']) for r in rows):.3g} %, "
          f"K1 p95 {100 * median(float(r['K1_p95']) for r in rows):.3g} %")
    print(f"  worst task {worst['task']}: cost ratio {float(worst['cost_ratio']):.4g}, K1 p95 "
          f"{100 * float(worst['K1_p95']):.3g} %, unstable steps {worst['unstable_all']}, failed {worst['failed'] or 'none'}")
    print(f"  tasks unstable for more than 20 steps: {len(unstable)} {unstable[:6]}")
    gates = {}
    for r in rows:
        for g in filter(None, r["failed"].split("+")):
            gates[g] = gates.get(g, 0) + 1
    print(f"  failures by gate: {gates}")
    return passed


def main(directory, a, b):
    rows = list(csv.DictReader(open(f"{directory}/tasks.csv")))
    by = {m: {r["task"]: r for r in rows if r["method"] == m} for m in (a, b)}
    tasks = [t for t in by[a] if t in by[b]]
    pa = _describe(a, [by[a][t] for t in tasks])
    pb = _describe(b, [by[b][t] for t in tasks])
    both = sum(x and y for x, y in zip(pa, pb))
    only_a = sum(x and not y for x, y in zip(pa, pb))
    only_b = sum(y and not x for x, y in zip(pa, pb))
    print(f"paired on {len(tasks)} tasks: both pass {both}, only {a} {only_a}, only {b} {only_b}, "
          f"neither {len(tasks) - both - only_a - only_b}; McNemar exact two-sided p = {_mcnemar(only_a, only_b):.2g}")


if __name__ == "__main__":
    main(*sys.argv[1:4])

"""Where a method fails on the task family: the pass count of each method over bins of the family's
parameters, from the ``tasks.csv`` of ``occ bench generalise --out DIR`` (tuning family seeds 0-99
for a diagnosis; any seed to describe a judged run).

    python benchmarks/family_failures.py DIR [DIR ...]
"""

import csv
import sys
from collections import defaultdict

BINS = {
    "period": [(0, 3000), (3000, 8000), (8000, 1e9)],
    "R1": [(0, 0.05), (0.05, 0.2), (0.2, 10)],
    "S1_over_R1": [(0, 5), (5, 30), (30, 1e9)],
    "step_factor": [("none", None), ("step", None)],
    "n": [(1, 1), (2, 2)],
}


def _bin(key, row):
    v = float(row[key])
    if key == "step_factor":
        return "none" if v == 1.0 else "step"
    for lo, hi in BINS[key]:
        if key == "n" and v == lo:
            return f"n={lo}"
        if key != "n" and lo <= v < hi:
            return f"{lo:g}-{hi:g}"
    return "?"


def main(dirs):
    rows = [r for d in dirs for r in csv.DictReader(open(f"{d}/tasks.csv"))]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for key in BINS:
        table = defaultdict(lambda: defaultdict(lambda: [0, 0]))
        for r in rows:
            cell = table[_bin(key, r)][r["method"]]
            cell[0] += r["passed"] == "True"
            cell[1] += 1
        print(f"\n{key}: " + " | ".join(methods))
        for b in sorted(table):
            print(f"  {b:>14}: " + " | ".join(f"{table[b][m][0]}/{table[b][m][1]}" for m in methods))
    for m in methods:
        fails = defaultdict(int)
        for r in rows:
            if r["method"] == m and r["failed"]:
                fails[r["failed"]] += 1
        print(f"\n{m} failure combinations: " + ", ".join(f"{k} {v}" for k, v in sorted(fails.items(), key=lambda x: -x[1])))


if __name__ == "__main__":
    main(sys.argv[1:])

"""The front of each method over a family run: every task's cost ratio against its K1 p95, from the
``tasks.csv`` of ``occ bench generalise --out DIR``; the gates (K1 p95 5 %, cost ratio 1.2) drawn.
Prints, per method, the tasks inside both gates and the median of each axis.

    python benchmarks/self_tuning_front.py DIR OUT.png
"""

import csv
import sys
from collections import defaultdict

import numpy as np


def main(directory, out):
    import matplotlib  # slow to import: only for the figure
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = defaultdict(list)
    for row in csv.DictReader(open(f"{directory}/tasks.csv")):
        points[row["method"]].append((float(row["K1_p95"]), float(row["cost_ratio"])))
    fig, ax = plt.subplots(figsize=(7, 5))
    for method, pts in points.items():
        a = np.array(pts)
        inside = int(np.sum((a[:, 0] <= 0.05) & (a[:, 1] <= 1.2)))
        print(f"{method}: {inside} / {len(a)} inside K1 p95 <= 5 % and cost ratio <= 1.2; median K1 p95 "
              f"{100 * np.median(a[:, 0]):.3g} %, median cost ratio {np.median(a[:, 1]):.4g}")
        ax.scatter(np.clip(a[:, 0], 1e-4, 10), np.clip(a[:, 1], 0.9, 100), s=8, alpha=0.6, label=method)
    ax.axvline(0.05, color="k", lw=0.8, ls="--")
    ax.axhline(1.2, color="k", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("K1 error p95 (worst seed)")
    ax.set_ylabel("cost ratio over the noise-free optimum")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

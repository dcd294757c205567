# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # A sweep: forgetting x exploration noise x method, 16 seeds, with confidence bands
#
# The same study `occ sweep --config F.toml --out DIR` runs, from Python: the sweep file, the
# table (one row per setting and seed, the metrics of `summary.json`), and the figures it writes.
# Each cell is one ensemble call (all its seeds at once, no traces kept).

# %%
import tempfile
from pathlib import Path

import numpy as np
from IPython.display import Image, display

from toolkit.study.sweep import read_metrics, run_sweep
from toolkit.study.sweep_config import load_config

work = Path(tempfile.mkdtemp(prefix="occ-sweep-"))
(work / "study.toml").write_text("""
scenario = "episodic"
steps = 2600
seeds = 16
[grid]
method = ["drift", "paper"]
forgetting = [0.9, 0.95, 0.99]
noise = [0.1, 0.3]
""")
config = load_config(work / "study.toml")
info = run_sweep(config, work / "out", workers=1, show_progress=False)
print({k: v for k, v in info.items() if k != "figures"})

# %%
rows = read_metrics(work / "out" / "metrics.csv")
print(len(rows), "rows; columns:", list(rows[0]))
for method in ("drift", "paper"):
    for lam in config.grid["forgetting"]:
        sel = [r["K1_relerr_median"] for r in rows if r["method"] == method and r["forgetting"] == lam and r["noise"] == 0.1]
        print(f"{method:7s} forgetting {lam}: K1 error median over 16 seeds {np.median(sel):.3%}")

# %%
for name in ("vs_forgetting.png", "heatmap_forgetting_noise.png"):
    display(Image(filename=str(work / "out" / "figures" / name)))

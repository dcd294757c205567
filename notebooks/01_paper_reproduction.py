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
# # Section IV reproduced: the critic against the time-varying LQR
#
# The environment (1) `x(k+1) = Ae(k) x(k) + Be(k) f(k)` with the values (53), the reference (46)
# `p(k+1) = U p(k)`, `xd = G p(k)` with `U = 0.99`, `G = 1`, and the cost (44) with weights `S1`, `R1`.
# The impedance law (50) is `f = -K1 x - K2 p + e`; the critic learns `K = [K1 K2]` from data alone,
# the LQR (9) knows `Ae(k)`, `Be(k)`. Everything below calls the package (`toolkit`).

# %%
from pathlib import Path
import tempfile

from IPython.display import Image, display

from toolkit.study import figures
from toolkit.study.run import run
from toolkit.model.scenarios import build_scenario

out = Path(tempfile.mkdtemp())
dt = build_scenario("paper").spec.sample_time

# %% [markdown]
# ## The three weight cases (Figs. 2-10)
# A larger `S1/R1` should give a smaller tracking error and a larger force.

# %%
results = {}
for S1, R1 in ((1.0, 0.2), (1.0, 0.01), (0.5, 0.2)):
    res = run(build_scenario("paper", S1=S1, R1=R1), "critic", seeds=(0,))
    results[(S1, R1)] = res
    m = res.metrics[0]
    print(f"S1 = {S1}, R1 = {R1}: K1 error median {100 * m['K1_relerr_median']:.2f} %, settle step {m['settle_step']}")
    title = f"S1 = {S1:g}, R1 = {R1:g}"
    display(Image(str(figures.trajectories(res, dt, title, out / f"traj_{S1}_{R1}.png"))))
    display(Image(str(figures.gains(res, dt, title, out / f"gains_{S1}_{R1}.png"))))

# %%
import numpy as np

for (S1, R1), res in results.items():
    tr = res.lqr_trace
    err = np.sqrt(np.mean((tr.x[:, 0, 0] - tr.xd[:, 0]) ** 2))
    force = np.sqrt(np.mean((tr.f[:, 0, 0] - tr.e[:, 0, 0]) ** 2))
    print(f"S1/R1 = {S1 / R1:6.1f}: LQR tracking error RMS {err:.4f} m, impedance force RMS {force:.4f} N")

# %% [markdown]
# ## Without adaptation (Figs. 11, 12)
# On `paper` the environment hardly changes in 50 s; the time-invariant gains stay near optimal there.
# The `episodic` scenario runs a full period of (53), where they fail near step 9425 (`occ reproduce`).

# %%
sc = build_scenario("paper")
methods = {name: run(sc, name, seeds=(0,)) for name in ("critic", "paper", "time-invariant", "lqr")}
display(Image(str(figures.methods_comparison(methods, dt, "error", out / "methods.png"))))

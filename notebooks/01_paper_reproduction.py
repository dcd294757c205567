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
# As the paper draws them: the paper's own critic ("proposed", at its tuned defaults), the noise-free
# LQR ("desired"), the reference, and the improved critic as an extra line. A larger `S1/R1` should
# give a smaller tracking error and a larger force.

# %%
results = {}
for S1, R1 in ((1.0, 0.2), (1.0, 0.01), (0.5, 0.2)):
    sc = build_scenario("paper", S1=S1, R1=R1)
    proposed, res = run(sc, "paper", seeds=(0,)), run(sc, "critic", seeds=(0,))
    desired = run(sc, "lqr", seeds=(0,), noise=0.0)
    results[(S1, R1)] = res
    for r in (proposed, res):
        m = r.metrics[0]
        print(f"S1 = {S1}, R1 = {R1}, {r.method}: K1 error median {100 * m['K1_relerr_median']:.2f} %, "
              f"settle step {m['settle_step']}, cost ratio {m['cost_ratio']:.3g}")
    title = f"S1 = {S1:g}, R1 = {R1:g}"
    lines = {"proposed (the paper's critic)": proposed, "improved critic": res}
    display(Image(str(figures.trajectories(lines, desired, dt, title, out / f"traj_{S1}_{R1}.png"))))
    display(Image(str(figures.gains(lines, dt, title, out / f"gains_{S1}_{R1}.png"))))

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
# The `episodic` scenario runs a full period of (53); around step 9425 (Ae = 0.6) the time-invariant
# gains fail. Every method runs at the same exploration level here, the paper's critic's tuned one.

# %%
sc = build_scenario("episodic", steps=10000)
from toolkit.critics import registry

sigma = registry.spec("paper").default_noise
shown = {name: run(sc, name, seeds=(0,), noise=sigma) for name in ("paper", "time-invariant", "lqr")}
desired = run(sc, "lqr", seeds=(0,), noise=0.0)
display(Image(str(figures.methods_window(shown, desired, sc.spec.sample_time, (8900, 9900), "trajectory",
                                         out / "fig11.png", f"episodic steps 8900-9900, σ = {sigma:g}"))))

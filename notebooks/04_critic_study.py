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
# # A critic study: forgetting, noise and the reset thresholds (42)
#
# The paper's critic (EWRLS (39)-(42)) against the LSTD-Q critic on the `paper` scenario, seeds 0-4.
# Forgetting trades the speed of tracking a changing environment against accuracy; exploration noise
# (43) excites the data but costs tracking; the reset (42) re-opens the covariance when it shrinks.

# %%
import numpy as np
import matplotlib.pyplot as plt

from toolkit.study.run import run
from toolkit.model.scenarios import build_scenario

sc = build_scenario("paper")
seeds = range(5)


def k1_error(method, **params):
    noise = params.pop("noise", None)
    res = run(sc, method, seeds=seeds, params=params, noise=noise)
    return float(np.median([m["K1_relerr_median"] for m in res.metrics]))


# %%
lams = (0.8, 0.9, 0.95, 0.99)
fig, ax = plt.subplots(figsize=(6, 3.5))
for method in ("paper", "lstdq"):
    ax.semilogy(lams, [k1_error(method, forgetting=lam) for lam in lams], "o-", label=method)
ax.set(xlabel="forgetting factor λ", ylabel="K1 error, median")
ax.legend(); ax.grid(alpha=0.3)
plt.show()

# %%
sigmas = (0.03, 0.1, 0.3, 1.0)
fig, ax = plt.subplots(figsize=(6, 3.5))
for method in ("paper", "lstdq"):
    ax.semilogy(sigmas, [k1_error(method, noise=s) for s in sigmas], "o-", label=method)
ax.set(xlabel="exploration noise σ of (43)", ylabel="K1 error, median")
ax.legend(); ax.grid(alpha=0.3)
plt.show()

# %%
for rho1 in (1e-5, 1e-3, 1e-1):
    print(f"paper critic, rho1 = {rho1:g}: K1 error median {100 * k1_error('paper', rho1=rho1):.1f} %")

# %% [markdown]
# ## What learning costs
#
# Gain error is half the story: the realised cost (44) over the noise-free optimum's is what the robot
# pays. Each method at its defaults on `episodic` (seed 0): `self-tuning`, the recommended critic, explores
# from the standard error of its gain and pays well under 1 % over the optimum; `drift`, the recommended
# critic before it, about 4 %; `lstdq` (σ = 0.1) about twice the optimum.

# %%
epi = build_scenario("episodic")
fig, ax = plt.subplots(figsize=(6, 3.5))
for method in ("paper", "lstdq", "drift", "self-tuning"):
    m = run(epi, method, seeds=(0,), traces=False).metrics[0]
    ax.scatter(m["K1_relerr_median"], m["cost_ratio"], label=f"{method}: cost ratio {m['cost_ratio']:.3g}")
ax.set(xscale="log", yscale="log", xlabel="K1 error, median", ylabel="cost / noise-free optimum")
ax.legend(); ax.grid(alpha=0.3, which="both")
plt.show()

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
# # Which ground truth? Backward (9), forward (7), frozen DARE, and the CasADi QP
#
# * backward recursion (9) from `P(N)` = the frozen DARE of step N-1: the finite-horizon optimum;
# * forward recursion (7) from `P(0) = 0`: the value iteration the critic's EWRLS imitates;
# * frozen-time DARE at each step (python-control's `dare`, and the toolkit's batched doubling);
# * the tracking problem solved directly as one QP in CasADi.

# %%
import numpy as np
import matplotlib.pyplot as plt

from toolkit.truth.qp_check import riccati_rollout, solve_tracking_qp
from toolkit.truth.riccati import backward_riccati, forward_riccati, frozen_dare, frozen_dare_control
from toolkit.model.scenarios import build_scenario

sc = build_scenario("paper")
pb = sc.problem
frozen = frozen_dare(pb.A, pb.B, pb.S, pb.R)
back = backward_riccati(pb, P_terminal=frozen.P[-1])
fwd = forward_riccati(pb)
ctrl = frozen_dare_control(pb.A[:50], pb.B[:50], pb.S, pb.R)

# %%
t = np.arange(pb.steps) * sc.spec.sample_time
fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(t, back.K[:, 0, 0], lw=2, label="backward (9)")
ax.plot(t, fwd.K[:, 0, 0], "--", label="forward (7), P(0) = 0")
ax.plot(t, frozen.K[:, 0, 0], ":", lw=2, label="frozen DARE")
ax.set(xlabel="time (s)", ylabel="K1 (N/m)", ylim=(-2.5, 0.5))
ax.legend(); ax.grid(alpha=0.3)
plt.show()

# %%
rel = lambda a, b: np.max(np.abs(a - b) / np.abs(b))
print("frozen doubling vs python-control dare (first 50 steps):", rel(frozen.K[:50], ctrl.K))
print("backward vs frozen DARE, K1 (max relative):", rel(back.K[:, 0, 0], frozen.K[:, 0, 0]))
print("forward vs backward after 100 steps (max relative):", rel(fwd.K[100:, 0, 0], back.K[100:, 0, 0]))

# %% [markdown]
# The forward recursion (7) starts from `P(0) = 0` and needs tens of steps to forget it; the backward
# recursion and the frozen DARE differ by how fast the environment changes.
# The QP over the same horizon gives the same cost and trajectory as the backward recursion:

# %%
eta0 = np.concatenate([sc.x0, sc.ref.p0])
qp = solve_tracking_qp(pb, eta0, P_terminal=frozen.P[-1])
ric = riccati_rollout(pb, back, eta0)
print("cost: QP", qp.cost, " Riccati", ric.cost, " relative difference", abs(qp.cost - ric.cost) / ric.cost)
print("trajectory: max |eta_QP - eta_Riccati| =", np.max(np.abs(qp.eta - ric.eta)))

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
# # The robot inner loop: Pinocchio model, computed torque, tracking error, the loop's stability
#
# The Table I arm (`robots/planar2.urdf`) in contact with the environment (1), seen as the spring-damper
# `c ṡ + k s = -f` whose zero-order hold is `(Ae, Be)`; the impedance law realised by the admittance
# `m_v ẍ_r = f_meas - f*`; computed torque tracks `q_r = φ⁻¹(x_r)` at 1 kHz (`toolkit/robot/contact.py`).

# %%
import numpy as np
import matplotlib.pyplot as plt

from toolkit.robot import RobotOptions, load_robot
from toolkit.robot.contact import admittance_stability, spring_damper
from toolkit.robot.symbolic import planar_arm_symbolic
from toolkit.study.run import run
from toolkit.model.scenarios import build_scenario

arm = load_robot("planar2")
sym = planar_arm_symbolic()
q = np.array([np.pi / 3, -2 * np.pi / 3])
print("x(0) from q(0) = (π/3, -2π/3):", arm.fk(q))
print("M(q) Pinocchio - CasADi textbook:", np.max(np.abs(arm.mass_matrix(q) - np.array(sym.M(q)))))

# %% [markdown]
# ## The loop closed: 20 s of the `paper` scenario with the critic

# %%
sc = build_scenario("paper", steps=200)
res = run(sc, "critic", seeds=(0,), robot=arm, robot_options=RobotOptions(inner_log=True))
rt = res.robot
print(f"tracking RMS {rt.tracking_rms_m:.2e} m, max {rt.tracking_max_m:.2e} m, peak torque {rt.torque_peak_Nm:.1f} N m")
inner = rt.inner
fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
axes[0].plot(inner["t"], inner["f"], lw=0.6, label="measured force")
axes[0].plot(inner["t"], inner["f_target"], lw=1, label="f* of the impedance law")
axes[0].set(ylabel="force (N)"); axes[0].legend()
axes[1].semilogy(inner["t"], np.abs(inner["x_ee"] - inner["x_r"]) + 1e-12, lw=0.6)
axes[1].set(xlabel="time (s)", ylabel="|x_ee - x_r| (m)")
plt.show()

# %% [markdown]
# ## Stability of the discrete admittance loop against the virtual mass
# Too light a virtual mass is unstable where the environment is most damped.

# %%
env_sc = build_scenario("episodic")
sd = spring_damper(env_sc.env, env_sc.spec.sample_time)
masses = np.geomspace(3e-4, 1e-2, 15)
worst = [admittance_stability(sd, m, 400.0, 40.0, 1e-3).spectral_radius.max() for m in masses]
fig, ax = plt.subplots(figsize=(6, 3.2))
ax.semilogx(masses, worst, "o-")
ax.axhline(1, color="k", ls=":")
ax.set(xlabel="virtual mass m_v (kg)", ylabel="worst spectral radius\nover (53)")
ax.grid(alpha=0.3)
plt.show()

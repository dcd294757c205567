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
# # The robot inner loop: Pinocchio model, torques, the plant the critic sees, the adaptive loop, the Panda
#
# The Table I arm (`robots/planar2.urdf`) in contact with the environment (1), seen as the spring-damper
# `c ṡ + k s = -f` whose zero-order hold is `(Ae, Be)`; the impedance law realised by the admittance
# `m_v ẍ_r = f_meas - f*` with `|ẍ_r| <= a_max`; computed torque tracks `q_r = φ⁻¹(x_r)` at 1 kHz
# (`toolkit/robot/contact.py`, `loop.py`). Choices (README "Robot in the loop"): `m_v = 2 g` from the
# loop's poles over `episodic`, `a_max = 20 m/s²` from a 30 N m torque budget.

# %%
import numpy as np
import matplotlib.pyplot as plt

from toolkit.robot import RobotOptions, load_robot
from toolkit.robot.budget import acceleration_budget
from toolkit.robot.contact import admittance_stability, spring_damper
from toolkit.robot.plant import outer_plant
from toolkit.robot.symbolic import planar_arm_symbolic
from toolkit.study.run import run
from toolkit.model.scenarios import build_scenario

arm = load_robot("planar2")
sym = planar_arm_symbolic()
q = np.array([np.pi / 3, -2 * np.pi / 3])
print("x(0) from q(0) = (π/3, -2π/3):", arm.fk(q))
print("M(q) Pinocchio - CasADi textbook:", np.max(np.abs(arm.mass_matrix(q) - np.array(sym.M(q)))))

# %% [markdown]
# ## Stability of the discrete admittance loop against the virtual mass
# Too light a virtual mass is unstable where the environment is most damped (the acceleration limit
# acts on large errors only, so these poles are the check).

# %%
env_sc = build_scenario("episodic")
sd_ep = spring_damper(env_sc.env, env_sc.spec.sample_time)
masses = np.geomspace(3e-4, 1e-2, 15)
worst = [max(abs(p) for p in admittance_stability(sd_ep, m, 400.0, 40.0, 1e-3).poles_worst if abs(p) < 0.999 or abs(p) > 1)
         for m in masses]
fig, ax = plt.subplots(figsize=(6, 3.2))
ax.semilogx(masses, worst, "o-")
ax.axhline(1, color="k", ls=":")
ax.axvline(RobotOptions().admittance_mass, color="C2", ls="--", label="default 2 g")
ax.set(xlabel="virtual mass m_v (kg)", ylabel="largest admittance pole\nover (53) (the spring's excluded)")
ax.legend(); ax.grid(alpha=0.3)
plt.show()

# %% [markdown]
# ## The torque budget and the acceleration limit
# `τ ≈ g(q) + M J⁻¹ e_x ẍ_r` along the path: a 30 N m budget allows 38 m/s²; the default 20 m/s² predicts
# 18 N m. 20 s of `paper` with and without the limit:

# %%
b = acceleration_budget(arm, 30.0)
print(f"a_max for 30 N m: {b.a_max:.1f} m/s² ({b.joint}); predicted peak at 20 m/s²: {b.peak(20.0):.1f} N m")
sc = build_scenario("paper", steps=200)
runs = {label: run(sc, "critic", seeds=(0,), robot=arm, robot_options=RobotOptions(inner_log=True, accel_limit=a))
        for label, a in (("a_max = 20 m/s² (default)", 20.0), ("no limit (before issue 13)", np.inf))}
fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
for label, res in runs.items():
    inner = res.robot.inner
    print(f"{label}: peak torque {res.robot.torque_peak_Nm:.1f} N m, tracking RMS {res.robot.tracking_rms_m:.2e} m")
    axes[0].plot(inner["t"], inner["tau1"], lw=0.5, label=label)
inner = runs["a_max = 20 m/s² (default)"].robot.inner
axes[0].set(ylabel="τ1 (N m)", ylim=(-40, 40)); axes[0].legend(fontsize=8)
axes[1].plot(inner["t"], inner["f"], lw=0.6, label="measured force")
axes[1].plot(inner["t"], inner["f_target"], lw=1, label="f* of the impedance law")
axes[1].set(xlabel="time (s)", ylabel="force (N)", xlim=(0, 5)); axes[1].legend(fontsize=8)
plt.show()

# %% [markdown]
# ## The plant the critic sees
# One outer step of the linear loop: `s(k+1) = a s + b_* f*(k) + b_p f*(k-1)`. With the defaults it is
# `(Ae, Be)` to 1e-4; a fixed 30 ms ramp of `f*` leaves a memory of `f*(k-1)` the critic's first-order
# model cannot hold (README: it costs 0.35 % of K1 error, while the optimum moves by 0.02 %).

# %%
sd = spring_damper(sc.env, sc.spec.sample_time)
for ramp in (0.0, 0.03):
    pl = outer_plant(sd.damping[0], sd.stiffness[0], 2e-3, 400.0, 40.0, 1e-3, 100, ramp)
    print(f"ramp {ramp * 1e3:.0f} ms: a = {pl.a:.5f} (Ae {sc.env.Ae[0, 0, 0]:.5f}), b_* + b_p = {pl.b_star + pl.b_prev:.5f} "
          f"(Be {sc.env.Be[0, 0, 0]:.5f}), memory / |Be| = {abs(pl.memory / sc.env.Be[0, 0, 0]):.2e}")
res = runs["a_max = 20 m/s² (default)"]
print(f"learned K1 against LQR(Ae, Be): {res.metrics[0]['K1_relerr_median']:.2%}, "
      f"against the LQR of the loop: {res.robot.K1_relerr_median_loop:.2%}, the two apart: {res.robot.loop_lqr_apart_median:.1e}")

# %% [markdown]
# ## Adaptive computed torque on a 30 % heavy model (`adaptive.py`)

# %%
for loop in ("computed-torque", "adaptive"):
    r = run(sc, "critic", seeds=(0,), robot=arm, robot_options=RobotOptions(mass_scale=1.3, inner_loop=loop))
    extra = "" if loop != "adaptive" else (f", identifiable parameter error {r.robot.base_param_error_initial:.0%} -> "
                                           f"{r.robot.base_param_error_final:.0%}, min eig(K_D - Ṁ/2) {r.robot.lyapunov_margin_min:.2f}")
    print(f"{loop}: tracking RMS {r.robot.tracking_rms_m:.2e} m, K1 error {r.metrics[0]['K1_relerr_median']:.2%}{extra}")

# %% [markdown]
# ## The Panda (`panda.py`): task-space inverse dynamics, the admittance along x, a null-space posture

# %%
from toolkit.study.robot_figures import panda_configuration_and_torques

panda = load_robot("panda")
pres = run(sc, "critic", seeds=(0,), robot=panda, robot_options=RobotOptions(inner_log=True))
print(f"Panda: tracking RMS {pres.robot.tracking_rms_m:.2e} m, K1 error {pres.metrics[0]['K1_relerr_median']:.2%}, "
      f"peak torque over limit {pres.robot.torque_peak_ratio:.2f} ({pres.robot.joint_names[int(np.argmax(pres.robot.torque_peak_per_joint_Nm / pres.robot.effort_limit_Nm))]})")
path = panda_configuration_and_torques(pres, panda, (0, 20, 60, 199), sc.spec.sample_time, "panda.png")
from IPython.display import Image
Image(str(path))

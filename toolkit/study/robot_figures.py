"""Figures of the robot runs that only the robot needs: the Panda's configuration and its joint torques
against the torque limits (``occ reproduce``: ``robot_panda_configuration_torques.png``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from .figures import _plt, save

__all__ = ["panda_configuration_and_torques"]


def panda_configuration_and_torques(result, robot, instants, dt: float, path: Path) -> Path:
    """Three panels: the arm (joint origins and TCP) in the world x-z plane at ``instants`` (outer steps)
    with the environment's axis; each joint's torque over its limit in time (inner rate when the run kept
    ``inner_log``, else the first inner step of each outer step); each joint's peak over its limit."""
    plt = _plt()
    rt = result.robot
    off = np.asarray(rt.offset, dtype=float)
    limits = np.asarray(rt.effort_limit_Nm, dtype=float)
    fig = plt.figure(figsize=(12, 4.2))
    ax0 = fig.add_subplot(1, 3, 1)
    data = robot.model.createData()
    for j, k in enumerate(instants):
        pin.framesForwardKinematics(robot.model, data, rt.q[k])
        pts = [data.oMi[i].translation for i in range(1, robot.model.njoints)] + [data.oMf[robot.fid].translation]
        pts = np.array([[0.0, 0.0, 0.0]] + pts)
        ax0.plot(pts[:, 0], pts[:, 2], "-o", color=f"C{j}", lw=2.5, ms=4, label=f"t = {k * dt:.1f} s")
    ax0.axhline(off[2], color="grey", ls=":", lw=1, label="environment's axis (x)")
    ax0.plot([off[0]], [off[2]], "k|", ms=14, label="its origin")
    ax0.plot(0, 0, "ks", ms=9)
    ax0.set(xlabel="x (m)", ylabel="z (m)", title="Panda in the loop (x-z plane)", aspect="equal")
    ax0.legend(fontsize=7, loc="lower left")
    ax0.grid(alpha=0.3)
    ax1 = fig.add_subplot(1, 3, 2)
    if rt.inner:
        t = rt.inner["t"]
        tau = np.column_stack([rt.inner[f"tau{j + 1}"] for j in range(robot.nv)])
    else:
        t = np.arange(rt.tau.shape[0]) * dt
        tau = rt.tau
    for j in range(robot.nv):
        ax1.plot(t, tau[:, j] / limits[j], lw=0.6, label=f"joint {j + 1} (±{limits[j]:g} N m)")
    for y in (-1, 1):
        ax1.axhline(y, color="k", ls="--", lw=1)
    ax1.set(xlabel="time (s)", ylabel="τ_j / τ_max,j", title="joint torques against the limits", ylim=(-1.15, 1.15))
    ax1.legend(fontsize=6, ncol=2, loc="lower right")
    ax1.grid(alpha=0.3)
    ax2 = fig.add_subplot(1, 3, 3)
    ratio = rt.torque_peak_per_joint_Nm / limits
    ax2.bar(np.arange(1, robot.nv + 1), ratio, color=["C3" if r > 1 else "C0" for r in ratio])
    ax2.axhline(1, color="k", ls="--", lw=1)
    for j, r in enumerate(ratio):
        ax2.text(j + 1, r + 0.02, f"{rt.torque_peak_per_joint_Nm[j]:.1f}", ha="center", fontsize=7)
    ax2.set(xlabel="joint", ylabel="peak |τ_j| / τ_max,j", title="peak torque (N m) per joint", ylim=(0, 1.15))
    ax2.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return save(fig, Path(path))

"""The figures of Section IV (and the robot's), drawn with matplotlib from run results. Each function
takes results, writes one PNG, returns its path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["trajectories", "forces", "gains", "methods_comparison", "episodic_gains", "robot_joints",
           "robot_arm", "save"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: Path) -> Path:
    """Write to a temporary name, then rename (never a half-written figure)."""
    tmp = path.with_name("." + path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    tmp.replace(path)
    _plt().close(fig)
    return path


def _time(result, dt):
    return np.arange(result.trace.steps) * dt


def trajectories(result, dt: float, title: str, path: Path) -> Path:
    """Figs. 2, 5, 8: the reference xd, the desired (LQR) and the actual (critic) trajectories."""
    plt = _plt()
    t = _time(result, dt)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(t, result.trace.xd[:, 0], "k:", label="reference $x_d$")
    ax.plot(t, result.lqr_trace.x[:, 0, 0], "C0-", lw=2, label="desired (LQR, same exploration noise)")
    ax.plot(t, result.trace.x[:, 0, 0], "C3--", label=f"actual ({result.method})")
    ax.set(xlabel="time (s)", ylabel="position x (m)", title=title)
    ax.legend()
    ax.grid(alpha=0.3)
    return save(fig, path)


def forces(result, dt: float, title: str, path: Path) -> Path:
    """Figs. 3, 6, 9: the impedance force ``-K η`` (50) of the critic and of the LQR (the exploration
    noise e of (43), the same for both, left out so that the two laws can be compared)."""
    plt = _plt()
    t = _time(result, dt)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(t, result.lqr_trace.f[:, 0, 0] - result.lqr_trace.e[:, 0, 0], "C0-", lw=2, label="desired (LQR)")
    ax.plot(t, result.trace.f[:, 0, 0] - result.trace.e[:, 0, 0], "C3--", label=f"actual ({result.method})")
    ax.set(xlabel="time (s)", ylabel="impedance force -K η (N)", title=title + " (exploration noise removed)")
    ax.legend()
    ax.grid(alpha=0.3)
    return save(fig, path)


def gains(result, dt: float, title: str, path: Path) -> Path:
    """Figs. 4, 7, 10: the impedance gains K1, K2 the critic used against the LQR gains of (9)."""
    plt = _plt()
    t = _time(result, dt)
    K, K_opt = result.trace.K[:, 0, 0], result.truth.K_opt[:, 0]
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("K1 (N/m)", "K2 (N/m)"))):
        ax.plot(t, K_opt[:, i], "C0-", lw=2, label="LQR (9)")
        ax.plot(t, K[:, i], "C3--", label=result.method)
        ax.set(ylabel=name)
        ax.grid(alpha=0.3)
        ax.legend()
    axes[0].set_title(title)
    axes[1].set_xlabel("time (s)")
    return save(fig, path)


def methods_comparison(results: dict, dt: float, quantity: str, path: Path, symlog: bool = False) -> Path:
    """Figs. 11, 12: every method's tracking error ``x - xd`` (``quantity="error"``) or force.
    ``results["lqr"]`` is drawn from that result's LQR run (the optimum under the same noise);
    ``symlog`` for errors that span many decades (the time-invariant gains on ``episodic``)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for i, (name, res) in enumerate(results.items()):
        tr = res.lqr_trace if name == "lqr" else res.trace
        t = _time(res, dt)
        y = tr.x[:, 0, 0] - tr.xd[:, 0] if quantity == "error" else tr.f[:, 0, 0]
        ax.plot(t, y, color=f"C{i}", lw=2 if name == "lqr" else 1, label=name)
    if symlog:
        ax.set_yscale("symlog", linthresh=0.1)
    label = "tracking error x - x_d (m)" if quantity == "error" else "interaction force f (N)"
    ax.set(xlabel="time (s)", ylabel=label, title=f"methods compared, S1 = 1, R1 = 0.2 ({'error' if quantity == 'error' else 'force'})")
    ax.legend(ncol=2)
    ax.grid(alpha=0.3)
    return save(fig, path)


def episodic_gains(K_opt: np.ndarray, gains_used: dict, rho: dict, dt: float, path: Path) -> Path:
    """The episodic scenario: K1 of each method (``gains_used[name]`` of shape (N, m, l)) against the
    LQR over a full period, and each one's frozen closed-loop spectral radius ``rho[name]`` (above 1:
    unstable), where the time-invariant gains fail near step 9425."""
    plt = _plt()
    t = np.arange(K_opt.shape[0]) * dt
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    axes[0].plot(t, K_opt[:, 0, 0], "k-", lw=2.5, label="LQR (9)")
    for i, (name, K) in enumerate(gains_used.items()):
        axes[0].plot(t, K[:, 0, 0], color=f"C{i}", lw=1, label=name)
    axes[0].set(ylabel="K1 (N/m)", title="episodic: the environment (53) over a full period")
    axes[0].legend(ncol=2, fontsize=8)
    for i, (name, r) in enumerate(rho.items()):
        axes[1].plot(t, r, color=f"C{i}", lw=1, label=name)
    axes[1].set_ylim(0.8, 1.15)
    axes[1].axhline(1.0, color="k", ls=":", label="stability limit")
    for k in (9425, 21991):
        if k < len(t):
            axes[1].axvline(k * dt, color="grey", ls="--", lw=0.8)
    axes[1].set(xlabel="time (s)", ylabel="frozen closed-loop\nspectral radius",
                title="dashed: steps 9425 and 21991, where Ae = 0.6, Be = -1.0")
    axes[1].legend(ncol=2, fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    return save(fig, path)


def robot_joints(result, dt: float, path: Path) -> Path:
    """The robot's joint angles, torques and Cartesian tracking error at the outer rate."""
    plt = _plt()
    rt = result.robot
    t = _time(result, dt)
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axes[0].plot(t, rt.q[:, 0], label="q1")
    axes[0].plot(t, rt.q[:, 1], label="q2")
    axes[0].set(ylabel="joint angle (rad)", title=f"{result.robot_settings['robot']} in the loop ({result.method})")
    axes[1].plot(t, rt.tau[:, 0], label="tau1")
    axes[1].plot(t, rt.tau[:, 1], label="tau2")
    axes[1].set(ylabel="torque (N m)")
    off = np.asarray(result.robot_settings["offset"])
    err = np.hypot(rt.x_ee[:, 0] - off[0] - result.trace.x[:, 0, 0], rt.x_ee[:, 1] - off[1])
    if rt.inner:
        ti = rt.inner["t"]
        axes[2].semilogy(ti, np.maximum(np.hypot(rt.inner["x_ee"] - rt.inner["x_r"], rt.inner["y_ee"] - off[1]), 1e-12),
                         lw=0.6, label="|x_ee - x_r| (1 kHz)")
    else:
        axes[2].semilogy(t, np.maximum(err, 1e-12), label="|x_ee - x_r|")
    axes[2].set(ylabel="Cartesian tracking\nerror (m)", xlabel="time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save(fig, path)


def robot_arm(result, robot, instants, dt: float, path: Path) -> Path:
    """The arm drawn in its plane at a few instants, pressing on the environment along x."""
    plt = _plt()
    rt = result.robot
    off = np.asarray(result.robot_settings["offset"])
    import pinocchio as pin

    fig, ax = plt.subplots(figsize=(5.5, 5))
    for j, k in enumerate(instants):
        q = rt.q[k]
        pts = [np.zeros(2)]
        pin.framesForwardKinematics(robot.model, robot.data, q)
        for jid in range(2, robot.model.njoints):
            tr = robot.data.oMi[jid].translation
            pts.append(np.array([tr[robot.plane[0]], tr[robot.plane[1]]]))
        pts.append(robot.fk(q))
        pts = np.array(pts)
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=f"C{j}", lw=3, ms=5, label=f"t = {k * dt:.1f} s")
        ax.plot([pts[-1, 0]] * 2, [off[1] - 0.05, off[1] + 0.05], color=f"C{j}", lw=6, alpha=0.3)
    ax.axhline(off[1], color="grey", ls=":", lw=1, label="interaction axis (y held)")
    ax.plot(0, 0, "ks", ms=10)
    ax.set(xlabel="x (m)", ylabel="y (m)", title="the arm and the environment's contact point", aspect="equal")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)

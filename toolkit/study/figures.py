"""The figures of Section IV (and the robot's), drawn with matplotlib from run results. Each function
takes results, writes one PNG, returns its path."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

from .pareto import nondominated, valid

__all__ = ["trajectories", "forces", "gains", "methods_window", "methods_comparison", "episodic_gains", "robot_joints",
           "robot_arm", "exploration_and_cost", "sweep_lines", "sweep_heatmap", "median_band", "save", "tuning_pareto",
           "tuning_fronts"]


def _plt():
    import matplotlib  # lazy: matplotlib takes 1.5 s to import (2 s with pyplot); only the figures need it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: as above, after the backend is chosen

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


def _lines(results: dict):
    """``(label, result, style)`` of the figures of Figs. 2-10: the proposed method, then extras."""
    styles = ("C3--", "C2-.", "C4:", "C5--")
    return [(label, res, styles[i % len(styles)]) for i, (label, res) in enumerate(results.items())]


def trajectories(results: dict, desired, dt: float, title: str, path: Path) -> Path:
    """Figs. 2, 5, 8 as the paper draws them: the reference ``xd``, the desired trajectory (the
    noise-free time-varying LQR (9), ``desired``: a run of ``lqr`` with no exploration), and the actual
    trajectory of each method of ``results`` (label: result; the paper's method first, "proposed")."""
    plt = _plt()
    t = _time(desired, dt)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(t, desired.trace.xd[:, 0], "k:", label="reference $x_d$")
    ax.plot(t, desired.trace.x[:, 0, 0], "C0-", lw=2, label="desired (LQR (9), no exploration)")
    for label, res, style in _lines(results):
        ax.plot(t, res.trace.x[:, 0, 0], style, lw=1, label=f"{label} (σ = {res.noise_sigma:g})")
    ax.set(xlabel="time (s)", ylabel="position x (m)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)


def forces(results: dict, desired, dt: float, title: str, path: Path) -> Path:
    """Figs. 3, 6, 9: the impedance force ``-K η`` (50) of each method (its exploration noise e of (43)
    removed, so that the laws can be compared) and of the noise-free LQR (``desired``)."""
    plt = _plt()
    t = _time(desired, dt)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(t, desired.trace.f[:, 0, 0], "C0-", lw=2, label="desired (LQR (9), no exploration)")
    for label, res, style in _lines(results):
        ax.plot(t, res.trace.f[:, 0, 0] - res.trace.e[:, 0, 0], style, lw=1, label=label)
    ax.set(xlabel="time (s)", ylabel="impedance force -K η (N)", title=title + " (exploration noise removed)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path)


def gains(results: dict, dt: float, title: str, path: Path) -> Path:
    """Figs. 4, 7, 10: the impedance gains K1, K2 each method used against the LQR gains of (9)."""
    plt = _plt()
    first = next(iter(results.values()))
    t = _time(first, dt)
    K_opt = first.truth.K_opt[:, 0]
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("K1 (N/m)", "K2 (N/m)"))):
        ax.plot(t, K_opt[:, i], "C0-", lw=2, label="desired (LQR (9))")
        for label, res, style in _lines(results):
            ax.plot(t, res.trace.K[:, 0, 0, i], style, lw=1, label=label)
        ax.set(ylabel=name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(title)
    axes[1].set_xlabel("time (s)")
    return save(fig, path)


def methods_window(results: dict, desired, dt: float, window: tuple, quantity: str, path: Path,
                   title: str) -> Path:
    """Figs. 11, 12 as the paper draws them: the trajectories (``quantity="trajectory"``) or the forces
    of the methods of ``results`` and of the LQR over the steps ``window = (a, b)`` where the
    environment changes enough for the time-invariant gains to fail; ``desired`` is the noise-free LQR
    run. The y axis is symmetric-logarithmic when a method leaves the scale of the optimum."""
    plt = _plt()
    a, b = window
    t = np.arange(a, b) * dt
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    ref = desired.trace
    if quantity == "trajectory":
        ax.plot(t, ref.xd[a:b, 0], "k:", label="reference $x_d$")
        ax.plot(t, ref.x[a:b, 0, 0], "C0-", lw=2.5, label="LQR (9), no exploration")
        scale = np.max(np.abs(ref.x[a:b, 0, 0]))
    else:
        ax.plot(t, ref.f[a:b, 0, 0], "C0-", lw=2.5, label="LQR (9), no exploration")
        scale = np.max(np.abs(ref.f[a:b, 0, 0]))
    big = False
    for i, (label, res) in enumerate(results.items()):
        tr = res.trace
        y = tr.x[a:b, 0, 0] if quantity == "trajectory" else tr.f[a:b, 0, 0]
        big |= bool(np.nanmax(np.abs(y)) > 20 * scale)
        ax.plot(t, y, color=f"C{i + 1}", lw=1, label=f"{label} (σ = {res.noise_sigma:g})")
    if big:
        ax.set_yscale("symlog", linthresh=max(scale, 1e-12))
    ax.set(xlabel="time (s)", ylabel="position x (m)" if quantity == "trajectory" else "interaction force f (N)",
           title=title)
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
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


def stage_costs(trace, S1: np.ndarray, R1: np.ndarray, run: int = 0) -> np.ndarray:
    """The summands of (44), ``(x - xd)' S1 (x - xd) + f' R1 f``, step by step for one run of a trace."""
    err = trace.x[:, run, :] - trace.xd
    f = trace.f[:, run, :]
    return np.einsum("ki,ij,kj->k", err, S1, err) + np.einsum("ki,ij,kj->k", f, R1, f)


def exploration_and_cost(results: dict, optimum, weights, dt: float, path: Path, window: int = 300) -> Path:
    """What learning costs over time: for each method of ``results`` (label: result, seed 0,
    each at its own noise), the exploration it applied, ``sigma(k)`` = the RMS of the applied noise (43)
    over the last ``window`` steps, and the realised cost ratio so far, (44) summed to step k over the
    same sum for ``optimum`` (the noise-free LQR (9) from the same x0 and reference). The ratio at the
    last step is the run's ``cost_ratio``."""
    plt = _plt()
    opt = np.cumsum(stage_costs(optimum.trace, weights.S1, weights.R1))
    t = _time(optimum, dt)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    kernel = np.ones(window) / window
    for i, (label, res) in enumerate(results.items()):
        e2 = np.sum(res.trace.e[:, 0, :] ** 2, axis=1)
        sigma = np.sqrt(np.convolve(e2, kernel)[:e2.size] * window / np.minimum(np.arange(1, e2.size + 1), window))
        axes[0].plot(t, sigma, color=f"C{i}", lw=1, label=label)
        ratio = np.cumsum(stage_costs(res.trace, weights.S1, weights.R1)) / np.maximum(opt, 1e-300)
        axes[1].plot(t, ratio, color=f"C{i}", lw=1,
                     label=f"{label}: {ratio[-1]:.3f} at the end")
    axes[0].set_yscale("log")
    axes[0].set(ylabel=f"exploration σ(k) (N)\nRMS over {window} steps",
                title="what learning costs: the exploration applied and the realised cost ratio")
    axes[1].set_yscale("log")
    axes[1].set_ylim(bottom=0.8)  # the first steps' ratios of tiny sums are noise
    axes[1].axhline(1.0, color="k", ls=":", lw=1, label="the noise-free optimum")
    axes[1].set(xlabel="time (s)", ylabel="cost (44) so far over\nthe noise-free optimum's")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which="both")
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
    off = np.asarray(result.robot.offset)  # the offset the run used (RobotTrace)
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
    off = np.asarray(result.robot.offset)  # the offset the run used (RobotTrace)
    import pinocchio as pin  # lazy: Pinocchio (1 s), which only the robot's figures need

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


def _label(v) -> str:
    return v if isinstance(v, str) else json.dumps(v) if isinstance(v, (list, dict)) else f"{v:g}" if isinstance(
        v, float) else str(v)


def _numeric_axis(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def median_band(values, rng, resamples: int = 1000, level: float = 0.95) -> tuple[float, float, float]:
    """The median of ``values`` and a bootstrap confidence band of the median (percentile method,
    ``resamples`` draws with replacement from ``rng``); the band is the median itself for one value."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return np.nan, np.nan, np.nan
    med = float(np.median(v))
    if v.size == 1:
        return med, med, med
    draws = np.median(v[rng.integers(0, v.size, size=(resamples, v.size))], axis=1)
    lo, hi = np.percentile(draws, [50 * (1 - level), 100 - 50 * (1 - level)])
    return med, float(lo), float(hi)


def sweep_lines(rows: list[dict], name: str, others: list[str], grid: dict, plotted, path: Path,
                title: str = "", max_lines: int = 6) -> Path:
    """Each metric of ``plotted`` ((key, label) pairs) against the grid column ``name``: the median
    across seeds with its 95 % bootstrap band, one line per setting of the other varied columns (the
    columns with the most values pooled until at most ``max_lines`` lines remain; the legend says which)."""
    plt = _plt()
    rng = np.random.default_rng(0)
    xs = grid[name]
    numeric = _numeric_axis(xs)
    pos = np.asarray(xs, dtype=float) if numeric else np.arange(len(xs))
    kept = list(others)  # pool the columns with the most values until at most max_lines lines remain
    while kept and np.prod([len(grid[o]) for o in kept]) > max_lines:
        kept.remove(max(kept, key=lambda o: len(grid[o])))
    pooled_cols = [o for o in others if o not in kept]
    others = kept
    groups = list(itertools.product(*(grid[o] for o in others))) if others else [None]
    pooled = bool(pooled_cols)
    fig, axes = plt.subplots(1, len(plotted), figsize=(4.6 * len(plotted), 3.8), squeeze=False)
    for ax, (key, label) in zip(axes[0], plotted):
        positive, span = True, []
        for gi, combo in enumerate(groups):
            med, lo, hi = [], [], []
            for x in xs:
                sel = [r[key] for r in rows if r.get(name) == x and
                       (combo is None or all(r.get(o) == c for o, c in zip(others, combo)))]
                m, a, b = median_band(sel, rng)
                med.append(m)
                lo.append(a)
                hi.append(b)
            med, lo, hi = map(np.asarray, (med, lo, hi))
            positive &= bool(np.all(lo[np.isfinite(lo)] > 0))
            span.extend(v for v in np.concatenate([lo, hi]) if np.isfinite(v))
            text = "median" if combo is None else ", ".join(f"{o}={_label(c)}" for o, c in zip(others, combo))
            if pooled:
                text += f" ({', '.join(pooled_cols)} pooled)"
            if numeric:  # a line and its band
                ax.plot(pos, med, "o-", color=f"C{gi}", label=text)
                ax.fill_between(pos, lo, hi, color=f"C{gi}", alpha=0.2, lw=0)
            else:  # categories: points with error bars, the groups side by side
                shift = 0.3 * (gi - (len(groups) - 1) / 2) / max(len(groups), 1)
                ax.errorbar(pos + shift, med, yerr=[np.maximum(med - lo, 0), np.maximum(hi - med, 0)], fmt="o",
                            capsize=3, color=f"C{gi}", label=text)
        if positive and span and max(span) > 10 * min(span):  # a log axis where the values span a decade
            ax.set_yscale("log")
        if numeric and np.all(pos > 0) and pos.max() / pos.min() >= 20:
            ax.set_xscale("log")
        if not numeric:
            ax.set_xticks(pos, [_label(x) for x in xs], rotation=20)
        ax.set(xlabel=name, title=label)
        ax.grid(alpha=0.3, which="both")
    axes[0][0].legend(fontsize=7, title=("band" if numeric else "bars") + ": 95 % bootstrap CI of the median over seeds",
                      title_fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return save(fig, path)


def sweep_heatmap(rows: list[dict], a: str, b: str, grid: dict, plotted, path: Path, title: str = "") -> Path:
    """The median of each metric of ``plotted`` over the rows (seeds and the other columns pooled) for
    every pair of values of the grid columns ``a`` (rows) and ``b`` (columns), annotated."""
    from matplotlib.colors import LogNorm  # lazy: matplotlib, as in _plt

    plt = _plt()
    fig, axes = plt.subplots(1, len(plotted), figsize=(5.2 * len(plotted), 4.2), squeeze=False)
    for ax, (key, label) in zip(axes[0], plotted):
        M = np.full((len(grid[a]), len(grid[b])), np.nan)
        for i, va in enumerate(grid[a]):
            for j, vb in enumerate(grid[b]):
                sel = [r[key] for r in rows if r.get(a) == va and r.get(b) == vb and r[key] is not None]
                sel = [v for v in sel if np.isfinite(v)]
                if sel:
                    M[i, j] = np.median(sel)
        finite = M[np.isfinite(M)]
        norm = LogNorm(finite.min(), finite.max()) if finite.size and finite.min() > 0 and finite.max() > finite.min() \
            else None
        im = ax.imshow(M, cmap="viridis", norm=norm, aspect="auto")
        for i in range(M.shape[0]):
            for j in range(M.shape[1]):
                shade = im.norm(M[i, j]) if np.isfinite(M[i, j]) else 0.0
                ax.text(j, i, "-" if not np.isfinite(M[i, j]) else f"{M[i, j]:.3g}", ha="center", va="center",
                        color="k" if shade > 0.6 else "w", fontsize=8)
        ax.set_xticks(range(len(grid[b])), [_label(v) for v in grid[b]], rotation=20)
        ax.set_yticks(range(len(grid[a])), [_label(v) for v in grid[a]])
        ax.set(xlabel=b, ylabel=a, title=label)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle(title)
    fig.tight_layout()
    return save(fig, path)


def tuning_pareto(records: dict, path: Path, title: str = "") -> Path:
    """Cost ratio against the K1 objective of every trial of each tuning study (``records[label] =
    (points, front)``, arrays (T, 2) of ``(K1, cost_ratio)``), the Pareto front of each as a line."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for i, (label, (points, front)) in enumerate(records.items()):
        points, front = np.asarray(points, dtype=float).reshape(-1, 2), np.asarray(front, dtype=float).reshape(-1, 2)
        ok = points[:, 0] < 1e3
        ax.scatter(points[ok, 0], points[ok, 1], s=8, color=f"C{i}", alpha=0.35)
        order = np.argsort(front[:, 0])
        ax.plot(front[order, 0], front[order, 1], "o-", color=f"C{i}", ms=4, label=f"{label} (front)")
    ax.set(xscale="log", yscale="log", xlabel="K1 objective (median K1 relative error + penalties)",
           ylabel="cost ratio (cost / noise-free optimum)", title=title or "tuning studies: Pareto fronts")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save(fig, path)


def tuning_fronts(records: dict, path: Path) -> Path:
    """Every tuning study's trials and Pareto front, one row per scenario (``records[scenario][method]
    = {"K1": (T, 2), "K1_p95": (T, 2)}``, arrays of ``(K1, cost_ratio)``): cost ratio against the K1
    objective (the median K1 error with penalties, what the protocol minimised) and against the
    worst seed's K1 error p95 (the front recomputed in that plane)."""
    plt = _plt()
    scenarios = list(records)
    fig, axes = plt.subplots(len(scenarios), 2, figsize=(11, 4.2 * len(scenarios)), squeeze=False)
    methods = sorted({m for sc in records.values() for m in sc})
    for row, sc in enumerate(scenarios):
        for col, (key, xlabel) in enumerate((("K1", "K1 objective (median K1 error + penalties)"),
                                             ("K1_p95", "K1 error p95 of the worst tuning seed"))):
            ax = axes[row, col]
            for method, rec in records[sc].items():
                color = f"C{methods.index(method)}"
                pts = np.asarray(rec[key], dtype=float).reshape(-1, 2)
                ok = valid(pts)
                ax.scatter(pts[ok, 0], pts[ok, 1], s=7, color=color, alpha=0.3)
                front = nondominated(pts)
                ax.plot(front[:, 0], front[:, 1], "o-", color=color, ms=3, lw=1, label=f"{method} (front)")
            ax.set(xscale="log", yscale="log", xlabel=xlabel, ylabel="cost ratio (cost / noise-free optimum)",
                   title=f"{sc}: {sum(len(r['K1']) for r in records[sc].values())} trials")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path)

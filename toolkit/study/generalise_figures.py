"""The figures of ``occ bench generalise``: pass/fail over the family's parameters, the CDF of the cost
ratio per method, and the regret against time. matplotlib is imported only when a figure is drawn."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..critics import registry
from ..critics.baselines import LQRMethod
from ..engine.noise import exploration_noise
from ..engine.stepwise import simulate
from ..errors import DivergenceError
from ..progress import Progress
from ..truth.ground_truth import cached_ground_truth
from .figures import _plt, save

__all__ = ["PARAMETER_AXES", "RegretCurves", "pass_fail", "cost_ratio_cdf", "regret_curves", "regret"]

PARAMETER_AXES = (("period", True), ("amplitude", False), ("drift", False), ("step_factor", True),
                  ("ramp_factor", True), ("stiffness", True), ("force_gain", True), ("S1_over_R1", True),
                  ("R1", True), ("p0", False))
"""The task parameters the pass/fail figure plots against (``Task.parameters()``), and whether on a log axis."""


def pass_fail(outcomes: dict, path: Path) -> Path:
    """One row of panels per method, one panel per parameter: each task's cost ratio (log) against the
    parameter, a dot where it passes and a cross where it fails (red: n = 1, purple: n = 2)."""
    plt = _plt()
    labels = list(outcomes)
    cols = len(PARAMETER_AXES)
    fig, axes = plt.subplots(len(labels), cols, figsize=(2.2 * cols, 2.2 * len(labels)), squeeze=False, sharey="row")
    for r, label in enumerate(labels):
        rows = outcomes[label]
        ratio = np.array([min(o.stats["cost_ratio"], 1e6) for o in rows], dtype=float)
        ok = np.array([o.passed for o in rows])
        two = np.array([o.parameters["n"] == 2 for o in rows])
        for c, (name, log) in enumerate(PARAMETER_AXES):
            ax = axes[r, c]
            x = np.array([o.parameters[name] for o in rows], dtype=float)
            ax.scatter(x[ok], ratio[ok], s=9, c="tab:green", marker="o", label="pass")
            for mask, colour in ((~ok & ~two, "tab:red"), (~ok & two, "tab:purple")):
                ax.scatter(x[mask], ratio[mask], s=16, c=colour, marker="x", label="fail" + (" n=2" if colour ==
                                                                                          "tab:purple" else ""))
            ax.axhline(1.2, color="0.5", lw=0.7, ls="--")
            ax.set_yscale("log")
            if log:
                ax.set_xscale("log")
                ax.xaxis.set_minor_formatter(plt.NullFormatter())  # decade labels only: the minor ones overlap
            ax.tick_params(labelsize=7)
            if r == len(labels) - 1:
                ax.set_xlabel(name)
            if c == 0:
                ax.set_ylabel(f"{label}\ncost ratio")
        axes[r, 0].text(0.02, 0.95, f"{int(ok.sum())}/{ok.size} pass", transform=axes[r, 0].transAxes, va="top",
                        fontsize=8)
    axes[0, -1].legend(fontsize=7, loc="upper right")
    fig.suptitle("pass (dot) / fail (cross) per task over the family's parameters (dashed: the cost gate 1.2)")
    fig.tight_layout()
    return save(fig, path)


def cost_ratio_cdf(outcomes: dict, path: Path, gate: float) -> Path:
    """The empirical CDF over tasks of the cost ratio, one line per method; the gate dashed."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, rows in outcomes.items():
        ratio = np.sort([min(o.stats["cost_ratio"], 1e6) for o in rows])
        ax.step(ratio, np.arange(1, ratio.size + 1) / ratio.size, where="post", label=label)
    ax.axvline(gate, color="0.4", ls="--", lw=0.8, label=f"gate {gate:g}")
    ax.set_xscale("log")
    ax.set_xlabel("cost ratio: cost (44) over the noise-free optimum's")
    ax.set_ylabel("fraction of tasks at or below")
    ax.set_ylim(0, 1.01)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save(fig, path)


class RegretCurves(NamedTuple):
    """Per method label, the regret ``R(t) = sum_{k<=t} c_k - c*_k`` of each seed, shape (seeds, N):
    ``c_k`` the stage cost (44) of the method's run, ``c*_k`` that of the noise-free time-varying LQR
    (9) from the same initial state (``cost_opt`` of ``toolkit.study.run.optimum_cost``, step by step)."""

    regret: dict
    seeds: int


def _stage_cost(x, xd, f, S1, R1) -> np.ndarray:
    """``(x - xd)' S1 (x - xd) + f' R1 f`` per step and run, (N, B)."""
    err = x - xd[:, None, :]
    return np.einsum("kbi,ij,kbj->kb", err, S1, err) + np.einsum("kbi,ij,kbj->kb", f, R1, f)


def regret_curves(task, choices, seeds: int = 50, show_progress: bool = False) -> RegretCurves:
    """Every method of ``choices`` on ``task`` for ``seeds`` noise seeds, per step (the traced path of
    :func:`toolkit.engine.stepwise.simulate`, which gives the fused ensemble's numbers)."""

    sc = task.scenario()
    pb, truth = sc.problem, cached_ground_truth(sc.problem)
    S1, R1 = sc.weights.S1, sc.weights.R1
    zero = np.zeros((sc.steps, 1, pb.m))
    opt = simulate(pb, sc.env, sc.ref, LQRMethod(truth.K_opt, 1), sc.x0, zero)
    c_opt = np.cumsum(_stage_cost(opt.x, opt.xd, opt.f, S1, R1)[:, 0])
    bar = Progress(len(choices) * sc.steps, label=f"regret {task.name} x {seeds} seeds", enabled=show_progress)
    out = {}
    try:
        for c in choices:
            sigma = registry.spec(c.method).default_noise if c.noise is None else c.noise
            e = exploration_noise([task.noise_seed + j for j in range(seeds)], sc.steps, pb.m, sigma).transpose(1, 0, 2)
            runner = registry.make(c.method, sc, truth, seeds, c.params)
            try:
                tr = simulate(pb, sc.env, sc.ref, runner, sc.x0, np.ascontiguousarray(e), progress=bar)
            except DivergenceError as exc:  # the figure leaves the method out and says why in its legend
                out[f"{c.label} (diverged at step {exc.step})"] = np.full((seeds, sc.steps), np.nan)
                continue
            out[c.label] = np.cumsum(_stage_cost(tr.x, tr.xd, tr.f, S1, R1), axis=0).T - c_opt[None, :]
    finally:
        bar.close()
    return RegretCurves(regret=out, seeds=seeds)


def regret(curves: RegretCurves, title: str, path: Path) -> Path:
    """The regret against the step, log-log: the median over seeds and the 10-90 % band, per method
    (where the regret is not positive the log axis leaves the point out)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, R in curves.regret.items():
        t = np.arange(1, R.shape[1] + 1)
        if not np.all(np.isfinite(R)):
            ax.plot([], [], label=label)
            continue
        lo, med, hi = np.percentile(R, [10, 50, 90], axis=0)
        line, = ax.plot(t, np.where(med > 0, med, np.nan), label=label)
        ax.fill_between(t, np.where(lo > 0, lo, np.nan), np.where(hi > 0, hi, np.nan), color=line.get_color(), alpha=0.2)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("step t")
    ax.set_ylabel("regret: cumulative cost (44) minus the optimum's")
    ax.set_title(f"{title}: median and 10-90 % band over {curves.seeds} seeds", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save(fig, path)

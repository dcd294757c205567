"""Every method on a scenario over many seeds, in one table (the README's results table comes from here)."""

from __future__ import annotations

import time

import numpy as np

from ..critics import registry
from ..model.scenarios import build_scenario
from .run import run

__all__ = ["compare", "markdown_table"]

COLUMNS = (
    ("method", "method"),
    ("noise", "noise σ"),
    ("K1_med", "K1 err median (median over seeds)"),
    ("K1_p95", "K1 err p95 (worst seed)"),
    ("K2_med", "K2 err median, excited (median)"),
    ("K2_all", "K2 err median, all steps (median)"),
    ("settle", "settle step (median seed)"),
    ("sub_p95", "frozen subopt p95 (worst seed)"),
    ("unstable", "unstable steps (all seeds)"),
    ("first_unstable", "first unstable step"),
    ("cost_ratio", "cost / cost_opt (median)"),
    ("cost_ratio_worst", "cost / cost_opt (worst seed)"),
    ("peak_x", "peak abs x (worst seed)"),
    ("us_step", "µs per seed-step"),
)


def compare(scenario: str, seeds, methods=None) -> list[dict]:
    """Every method (or those of ``methods``) on one scenario, with traces: the rows of ``occ compare``.

    Parameters
    ----------
    scenario : str
        ``"paper"`` or ``"episodic"`` (:data:`toolkit.model.scenarios.SCENARIOS`).
    seeds : iterable of int
        The seeds of every method.
    methods : iterable of str, optional
        Names of :data:`toolkit.critics.registry.METHODS` (default: all).

    Returns
    -------
    list of dict
        Per method: the K1 and K2 gain errors (median, worst p95), the settle step, the frozen-time
        suboptimality, the unstable steps, the cost ratio (median, worst), the peak position and the
        wall time per step (µs).

    Raises
    ------
    InputError
        If the scenario or a method is unknown.

    Examples
    --------
    >>> from toolkit import compare
    >>> [row] = compare("paper", seeds=(0,), methods=("lqr",))
    >>> row["method"], row["K1_med"], row["cost_ratio"]
    ('lqr', 0.0, 1.0)
    """
    sc = build_scenario(scenario)
    rows = []
    for name in methods or tuple(registry.METHODS):
        t0 = time.perf_counter()
        res = run(sc, name, seeds=seeds)
        wall = time.perf_counter() - t0
        M = res.metrics
        agg = res.across_seeds()
        firsts = [m["first_unstable_step"] for m in M if m["first_unstable_step"] is not None]
        rows.append({
            "scenario": scenario, "method": name, "noise": res.noise_sigma, "seeds": len(M),
            "K1_med": agg["K1_relerr_median"],
            "K1_p95": agg["K1_relerr_p95_worst"],
            "K2_med": agg["K2_relerr_median_excited"],
            "K2_all": agg["K2_relerr_median"],
            "settle": agg["settle_step_median"],
            "sub_p95": agg["frozen_subopt_p95_worst"],
            "unstable": agg["unstable_steps"],
            "first_unstable": min(firsts) if firsts else None,
            "cost_ratio": agg["cost_ratio_median"],
            "cost_ratio_worst": agg["cost_ratio_worst"],
            "peak_x": float(np.max(np.abs(res.trace.x))),
            "us_step": wall / (sc.steps * len(M) * (1 if name == "lqr" else 2)) * 1e6,
        })
    return rows


def _cell(key, v):
    if v is None:
        return "–"
    if key in ("K1_med", "K1_p95", "K2_med", "K2_all", "sub_p95"):
        return "inf" if not np.isfinite(v) else f"{100 * v:.3g} %"
    if key == "settle":
        return "never" if not np.isfinite(v) else str(int(v))
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def markdown_table(rows: list[dict]) -> str:
    head = "| " + " | ".join(label for _, label in COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in COLUMNS) + "|"
    body = ["| " + " | ".join(_cell(k, r[k]) for k, _ in COLUMNS) + " |" for r in rows]
    return "\n".join([head, sep, *body])

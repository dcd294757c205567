"""The metrics every run reports (defined once; ``summary.json`` uses these names)."""

from __future__ import annotations

import numpy as np

from .augmented import AugmentedProblem
from .stability import gain_cost
from .truth import GroundTruth

__all__ = ["relative_error", "settle_step", "tracking_cost", "frozen_suboptimality", "gain_metrics", "across_seeds",
           "SETTLE_THRESHOLD", "EXCITATION_FRACTION"]

SETTLE_THRESHOLD = 0.05
"""K1 counts as settled once its relative error stays below 5 %."""

EXCITATION_FRACTION = 0.05
"""K2 is scored only where ``|p| >= 0.05 |p(0)|``: elsewhere it has no excitation and cannot be learned."""


def relative_error(K: np.ndarray, K_ref: np.ndarray) -> np.ndarray:
    """``|K - K_ref| / |K_ref|`` with Frobenius norms over the last two axes."""
    num = np.sqrt(np.sum((K - K_ref) ** 2, axis=(-1, -2)))
    den = np.sqrt(np.sum(K_ref ** 2, axis=(-1, -2)))
    return num / den


def settle_step(err: np.ndarray, threshold: float = SETTLE_THRESHOLD) -> int | None:
    """The first step after which ``err`` stays below ``threshold`` (None if it never does)."""
    above = np.flatnonzero(~(err < threshold))
    if above.size == 0:
        return 0
    last = int(above[-1])
    return None if last == err.shape[0] - 1 else last + 1


def tracking_cost(x: np.ndarray, xd: np.ndarray, f: np.ndarray, S1: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """(44) ``sum_k (x - xd)' S1 (x - xd) + f' R1 f`` over the run; ``x`` (N, B, n), ``xd`` (N, n), ``f`` (N, B, m)."""
    err = x - xd[:, None, :]
    return (np.einsum("kbi,ij,kbj->b", err, S1, err) + np.einsum("kbi,ij,kbj->b", f, R1, f))


def frozen_suboptimality(problem: AugmentedProblem, truth: GroundTruth, K: np.ndarray) -> np.ndarray:
    """``J(K(k)) / J(K_dare(k)) - 1`` at each step, on the frozen augmented system of step k.

    ``J(K) = trace(P_K)`` (:func:`toolkit.stability.gain_cost`), infinite when ``A - BK`` is unstable.
    The denominator is the frozen system's own optimum (its DARE gain), so the value is >= 0.
    ``K`` has shape (N, m, l).
    """
    J = gain_cost(problem.A, problem.B, problem.S, problem.R, K)
    return J / truth.frozen_cost - 1.0


def _quantiles(values: np.ndarray) -> tuple[float | None, float | None]:
    """Median and 95th percentile, taken as sample values (so an infinite cost stays infinite, not NaN)."""
    if values.size == 0:
        return None, None
    return (float(np.percentile(values, 50, method="inverted_cdf")),
            float(np.percentile(values, 95, method="inverted_cdf")))


def gain_metrics(problem: AugmentedProblem, truth: GroundTruth, K: np.ndarray, p: np.ndarray, p0: np.ndarray,
                 warmup: int) -> dict:
    """Gain errors, settle step and frozen-time suboptimality of one run's gains ``K`` (N, m, l)."""
    n = problem.n
    K_opt = truth.K_opt
    e1 = relative_error(K[:, :, :n], K_opt[:, :, :n])
    e2 = relative_error(K[:, :, n:], K_opt[:, :, n:])
    after = np.arange(K.shape[0]) >= warmup
    excited = np.linalg.norm(p, axis=-1) >= EXCITATION_FRACTION * np.linalg.norm(p0)
    sub = frozen_suboptimality(problem, truth, K)
    unstable = ~np.isfinite(sub)
    k1_med, k1_p95 = _quantiles(e1[after])
    k2_med, k2_p95 = _quantiles(e2[after & excited])
    s_med, s_p95 = _quantiles(sub[after])
    return {
        "K1_relerr_median": k1_med,
        "K1_relerr_p95": k1_p95,
        "K2_relerr_median_excited": k2_med,
        "K2_relerr_p95_excited": k2_p95,
        "K2_excited_steps": int(np.sum(after & excited)),
        "settle_step": settle_step(e1),
        "frozen_subopt_median": s_med,
        "frozen_subopt_p95": s_p95,
        "unstable_steps": int(np.sum(unstable)),
        "first_unstable_step": int(np.flatnonzero(unstable)[0]) if np.any(unstable) else None,
        "_K1_relerr": e1,
        "_K2_relerr": e2,
        "_frozen_subopt": sub,
    }


def across_seeds(metrics: list[dict]) -> dict:
    """One batch's per-seed :func:`gain_metrics` (with ``cost``, ``cost_lqr``) summarised across seeds:
    medians over seeds of the medians, the worst seed's 95th percentiles, the median seed's settle
    step (``inf`` when it never settles), and the unstable steps of all seeds together."""
    settle = sorted(m["settle_step"] if m["settle_step"] is not None else np.inf for m in metrics)
    return {
        "K1_relerr_median": float(np.median([m["K1_relerr_median"] for m in metrics])),
        "K1_relerr_p95_worst": float(max(m["K1_relerr_p95"] for m in metrics)),
        "K2_relerr_median_excited": float(np.median([m["K2_relerr_median_excited"] for m in metrics])),
        "settle_step_median": settle[(len(settle) - 1) // 2],
        "frozen_subopt_median": float(np.median([m["frozen_subopt_median"] for m in metrics])),
        "frozen_subopt_p95_worst": float(max(m["frozen_subopt_p95"] for m in metrics)),
        "unstable_steps": int(sum(m["unstable_steps"] for m in metrics)),
        "cost_median": float(np.median([m["cost"] for m in metrics])),
        "cost_lqr_median": float(np.median([m["cost_lqr"] for m in metrics])),
    }

"""The metrics every run reports (defined once; ``summary.json`` uses these names)."""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np

from . import kernels
from .augmented import AugmentedProblem
from .truth import GroundTruth

__all__ = ["relative_error", "settle_step", "tracking_cost", "frozen_suboptimality", "gain_metrics", "across_seeds",
           "step_scores", "score_inputs", "scored_steps", "summarise_scores",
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
    """(44) ``sum_k (x - xd)' S1 (x - xd) + f' R1 f`` over the run; ``x`` (N, B, n), ``xd`` (N, n), ``f`` (N, B, m).

    Summed step by step in the order the ensemble kernel sums it (:func:`toolkit.kernels.tracking_cost`)."""
    c = np.ascontiguousarray
    return kernels.tracking_cost(c(x, dtype=float), c(xd, dtype=float), c(f, dtype=float), c(S1, dtype=float),
                                 c(R1, dtype=float))


def score_inputs(problem: AugmentedProblem) -> tuple:
    """``Ae`` (N, n, n), ``Be`` (N, n, m), ``U`` and whether U is Schur stable, from the augmented problem
    (47), whose block structure the score kernel relies on (checked here)."""
    n, A, B = problem.n, problem.A, problem.B
    if np.any(A[:, n:, :n]) or np.any(A[:, :n, n:]) or np.any(B[:, n:]) or np.any(A[:, n:, n:] != A[:1, n:, n:]):
        raise ValueError("problem: expected the augmented structure A = diag(Ae, U), B = [Be; 0] of (47)")
    c = np.ascontiguousarray
    U = c(A[0, n:, n:])
    return c(A[:, :n, :n]), c(B[:, :n]), U, bool(np.all(np.abs(np.linalg.eigvals(U)) < 1.0))


def step_scores(problem: AugmentedProblem, truth: GroundTruth, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per step of one run's gains ``K`` (N, m, l): the K1 and K2 relative errors against the
    time-varying optimum and the frozen-time suboptimality (:func:`toolkit.kernels.score_gains`,
    the same function the ensemble kernel scores with)."""
    c = np.ascontiguousarray
    Ae, Be, U, u_stable = score_inputs(problem)
    return kernels.score_gains(c(K, dtype=float), c(truth.K_opt), Ae, Be, U, u_stable, c(problem.S), c(problem.R),
                               c(truth.frozen_cost))


def frozen_suboptimality(problem: AugmentedProblem, truth: GroundTruth, K: np.ndarray) -> np.ndarray:
    """``J(K(k)) / J(K_dare(k)) - 1`` at each step, on the frozen augmented system of step k.

    ``J(K) = trace(P_K)`` (:func:`toolkit.stability.gain_cost`), infinite when ``A - BK`` is unstable.
    The denominator is the frozen system's own optimum (its DARE gain), so the value is >= 0.
    ``K`` has shape (N, m, l).
    """
    return step_scores(problem, truth, K)[2]


QUANTILES = (50, 95)
"""The median and the 95th percentile, as sample values (NumPy's ``inverted_cdf``)."""


def _quantiles(values: np.ndarray, mask: np.ndarray) -> tuple:
    """Median and 95th percentile of ``values[b, mask]`` for each row b, taken as sample values (so an
    infinite cost stays infinite, not NaN; NumPy's ``percentile(..., method="inverted_cdf")``, whose
    ranks depend only on the count, taken here from NumPy itself); ``None`` where there are no values."""
    count = int(np.sum(mask))
    if count == 0:
        return np.full(values.shape[0], None), np.full(values.shape[0], None)
    ranks = np.percentile(np.arange(count), QUANTILES, method="inverted_cdf").astype(np.int64)

    def select(rows):  # selection, linear time; NumPy releases the GIL, so row blocks run on all cores
        return np.partition(values[rows][:, mask], ranks, axis=1)[:, ranks]

    B = values.shape[0]
    if B < 16:
        q = select(slice(0, B))
    else:
        step = -(-B // _workers())
        q = np.concatenate(list(_pool().map(select, [slice(i, i + step) for i in range(0, B, step)])))
    return q[:, 0], q[:, 1]


@lru_cache(maxsize=1)
def _pool():
    from concurrent.futures import ThreadPoolExecutor

    return ThreadPoolExecutor(_workers(), thread_name_prefix="occ-quantiles")


def _workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def scored_steps(problem: AugmentedProblem, p: np.ndarray, p0: np.ndarray, warmup: int) -> tuple[np.ndarray, np.ndarray]:
    """The steps the statistics count: after the warm-up, and (for K2) where p is excited."""
    after = np.arange(p.shape[0]) >= warmup
    excited = np.linalg.norm(p, axis=-1) >= EXCITATION_FRACTION * np.linalg.norm(p0)
    return after, excited


def summarise_scores(e1: np.ndarray, e2: np.ndarray, sub: np.ndarray, after: np.ndarray, excited: np.ndarray) -> list[dict]:
    """The metrics of B runs from their per-step scores (B, N) (:func:`step_scores`): one dict per run."""
    k1_med, k1_p95 = _quantiles(e1, after)
    k2_med, k2_p95 = _quantiles(e2, after & excited)
    s_med, s_p95 = _quantiles(sub, after)
    above = ~(e1 < SETTLE_THRESHOLD)
    N = e1.shape[1]
    last_above = N - 1 - np.argmax(above[:, ::-1], axis=1)
    unstable = ~np.isfinite(sub)
    n_unstable = np.sum(unstable, axis=1)
    first_unstable = np.argmax(unstable, axis=1)
    out = []
    for b in range(e1.shape[0]):
        settle = 0 if not above[b].any() else None if last_above[b] == N - 1 else int(last_above[b]) + 1
        out.append({
            "K1_relerr_median": _float(k1_med[b]),
            "K1_relerr_p95": _float(k1_p95[b]),
            "K2_relerr_median_excited": _float(k2_med[b]),
            "K2_relerr_p95_excited": _float(k2_p95[b]),
            "K2_excited_steps": int(np.sum(after & excited)),
            "settle_step": settle,  # settle_step(e1[b]) for every row at once
            "frozen_subopt_median": _float(s_med[b]),
            "frozen_subopt_p95": _float(s_p95[b]),
            "unstable_steps": int(n_unstable[b]),
            "first_unstable_step": int(first_unstable[b]) if n_unstable[b] else None,
        })
    return out


def _float(v):
    return None if v is None else float(v)


def gain_metrics(problem: AugmentedProblem, truth: GroundTruth, K: np.ndarray, p: np.ndarray, p0: np.ndarray,
                 warmup: int) -> dict:
    """Gain errors, settle step and frozen-time suboptimality of one run's gains ``K`` (N, m, l)."""
    e1, e2, sub = step_scores(problem, truth, K)
    after, excited = scored_steps(problem, p, p0, warmup)
    out = summarise_scores(e1[None], e2[None], sub[None], after, excited)[0]
    out.update({"_K1_relerr": e1, "_K2_relerr": e2, "_frozen_subopt": sub})
    return out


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

"""The metrics every run reports (defined once; ``summary.json`` uses these names)."""

from __future__ import annotations

import numpy as np

from . import kernels
from .augmented import AugmentedProblem
from .truth import GroundTruth

__all__ = ["relative_error", "tracking_cost", "frozen_suboptimality", "gain_metrics", "across_seeds",
           "step_scores", "score_inputs", "scored_steps", "summarise_scores", "summary_rows", "quantile_ranks",
           "SETTLE_THRESHOLD", "EXCITATION_FRACTION"]

SETTLE_THRESHOLD = 0.05
"""K1 counts as settled once its relative error stays below 5 %: the settle step is the first step
after which it stays below, 0 if it always is, None if it never settles (``kernels._summarise_one``)."""

EXCITATION_FRACTION = 0.05
"""K2 is scored only where ``|p| >= 0.05 |p(0)|``: elsewhere it has no excitation and cannot be learned."""


def relative_error(K: np.ndarray, K_ref: np.ndarray) -> np.ndarray:
    """``|K - K_ref| / |K_ref|`` with Frobenius norms over the last two axes."""
    num = np.sqrt(np.sum((K - K_ref) ** 2, axis=(-1, -2)))
    den = np.sqrt(np.sum(K_ref ** 2, axis=(-1, -2)))
    return num / den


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


def quantile_ranks(after: np.ndarray, excited: np.ndarray) -> np.ndarray:
    """The 0-based ranks of :data:`QUANTILES` among the steps after the warm-up, then among those also
    excited (-1 where there are none): NumPy's ``percentile(..., method="inverted_cdf")`` takes these
    order statistics, and depends only on the count, so the ranks are taken from NumPy itself."""
    out = []
    for mask in (after, after & excited):
        count = int(np.sum(mask))
        out.extend(np.percentile(np.arange(count), QUANTILES, method="inverted_cdf").astype(int) if count else (-1, -1))
    return np.asarray(out, dtype=np.int64)


def scored_steps(problem: AugmentedProblem, p: np.ndarray, p0: np.ndarray, warmup: int) -> tuple[np.ndarray, np.ndarray]:
    """The steps the statistics count: after the warm-up, and (for K2) where p is excited."""
    after = np.arange(p.shape[0]) >= warmup
    excited = np.linalg.norm(p, axis=-1) >= EXCITATION_FRACTION * np.linalg.norm(p0)
    return after, excited


def summarise_scores(e1: np.ndarray, e2: np.ndarray, sub: np.ndarray, after: np.ndarray, excited: np.ndarray) -> list[dict]:
    """The metrics of B runs from their per-step scores (B, N) (:func:`step_scores`): one dict per run
    (:func:`toolkit.kernels.summarise_rows`, the reduction the ensemble kernel applies to each run)."""
    c = np.ascontiguousarray
    fout, iout = kernels.summarise_rows(c(e1, dtype=float), c(e2, dtype=float), c(sub, dtype=float), c(after),
                                        c(after & excited), quantile_ranks(after, excited), SETTLE_THRESHOLD)
    return summary_rows(fout, iout, int(np.sum(after & excited)))


def summary_rows(fout: np.ndarray, iout: np.ndarray, k2_steps: int) -> list[dict]:
    """The kernels' per-run summaries ((B, 6) floats, (B, 3) ints) as the metric dicts of ``summary.json``."""
    K = kernels
    out = []
    for f, i in zip(fout, iout):
        out.append({
            "K1_relerr_median": _float(f[K.F_K1_MED]),
            "K1_relerr_p95": _float(f[K.F_K1_P95]),
            "K2_relerr_median_excited": _float(f[K.F_K2_MED]),
            "K2_relerr_p95_excited": _float(f[K.F_K2_P95]),
            "K2_excited_steps": k2_steps,
            "settle_step": None if i[K.I_SETTLE] < 0 else int(i[K.I_SETTLE]),
            "frozen_subopt_median": _float(f[K.F_SUB_MED]),
            "frozen_subopt_p95": _float(f[K.F_SUB_P95]),
            "unstable_steps": int(i[K.I_UNSTABLE]),
            "first_unstable_step": None if i[K.I_FIRST_UNSTABLE] < 0 else int(i[K.I_FIRST_UNSTABLE]),
        })
    return out


def _float(v):
    return None if np.isnan(v) else float(v)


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

"""The metrics every run reports, defined once (``summary.json``, ``metrics.csv``, ``verify`` and
``compare`` use these names), from the per-step scores of :mod:`toolkit.engine.score`."""

from __future__ import annotations

import numpy as np

from ..engine import loop, score
from ..jit import records
from ..model.augmented import AugmentedProblem
from ..truth.ground_truth import GroundTruth

__all__ = ["SETTLE_THRESHOLD", "EXCITATION_FRACTION", "QUANTILES", "RUN_METRICS", "METRIC_KEYS", "StepScores", "relative_error",
           "tracking_cost", "score_truth", "step_scores", "scored_steps", "quantile_ranks", "summarise_scores",
           "summary_rows", "gain_metrics", "across_seeds"]

SETTLE_THRESHOLD = 0.05
"""K1 counts as settled once its relative error stays below 5 %: the settle step is the first step
after which it stays below, 0 if it always is, None if it never settles."""

EXCITATION_FRACTION = 0.05
"""K2 is scored only where ``|p| >= 0.05 |p(0)|``: elsewhere it has no excitation and cannot be learned."""

QUANTILES = (50, 95)
"""The median and the 95th percentile, as sample values (NumPy's ``inverted_cdf``)."""

RUN_METRICS = ("cost", "cost_lqr", "diverged_step", "cost_opt", "cost_ratio")
"""The per-seed metrics a run adds to the score kernel's (:data:`toolkit.engine.score.SUMMARY`, whose
fields reach ``summary.json`` under their own names): the tracking cost (44) and its references
(:data:`METRIC_KEYS`), and where the run stopped."""

METRIC_KEYS = ("K1_relerr_median", "K1_relerr_p95", "K2_relerr_median_excited", "K2_relerr_p95_excited",
               "K2_excited_steps", "settle_step", "frozen_subopt_median", "frozen_subopt_p95", "unstable_steps",
               "first_unstable_step", "cost", "cost_lqr", "diverged_step", "cost_opt", "cost_ratio",
               "K2_relerr_median", "K2_relerr_p95", "K1_relerr_median_frozen", "K1_relerr_median_forward")
"""The per-seed metrics of ``metrics.csv`` (the same names and values as ``summary.json``). ``cost`` is
(44) over the run; ``cost_lqr`` that of the ``lqr`` gains under the same exploration noise; ``cost_opt``
that of the noise-free time-varying LQR (9) from the same initial state and reference over the same
steps (the optimum a user could have had), and ``cost_ratio = cost / cost_opt``: what learning cost.
K2 errors without a suffix count every step after the warm-up (``_excited``: only where p is excited);
the K1 errors ``_frozen`` and ``_forward`` are against the frozen DARE gain of step k and the forward
recursion (7), the two other LQRs a reader may mean."""


StepScores = score.StepScores


def relative_error(K: np.ndarray, K_ref: np.ndarray) -> np.ndarray:
    """``|K - K_ref| / |K_ref|`` with Frobenius norms over the last two axes."""
    num = np.sqrt(np.sum((K - K_ref) ** 2, axis=(-1, -2)))
    den = np.sqrt(np.sum(K_ref ** 2, axis=(-1, -2)))
    return num / den


def tracking_cost(x: np.ndarray, xd: np.ndarray, f: np.ndarray, S1: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """(44) ``sum_k (x - xd)' S1 (x - xd) + f' R1 f`` over the run; ``x`` (N, B, n), ``xd`` (N, n), ``f`` (N, B, m)."""
    c = np.ascontiguousarray
    return loop.tracking_cost(c(x, dtype=float), c(xd, dtype=float), c(f, dtype=float), c(S1, dtype=float),
                              c(R1, dtype=float))


def score_truth(problem: AugmentedProblem, truth: GroundTruth) -> score.ScoreTruth:
    """The ground truth as the score kernel takes it, from the augmented problem (47), whose block
    structure ``A = diag(Ae, U)``, ``B = [Be; 0]`` the kernel relies on (checked here)."""
    n, A, B = problem.n, problem.A, problem.B
    if np.any(A[:, n:, :n]) or np.any(A[:, :n, n:]) or np.any(B[:, n:]) or np.any(A[:, n:, n:] != A[:1, n:, n:]):
        raise ValueError("problem: expected the augmented structure A = diag(Ae, U), B = [Be; 0] of (47)")
    c = np.ascontiguousarray
    U = c(A[0, n:, n:])
    return score.ScoreTruth(K_opt=c(truth.K_opt), Ae=c(A[:, :n, :n]), Be=c(B[:, :n]), U=U,
                            u_stable=bool(np.all(np.abs(np.linalg.eigvals(U)) < 1.0)), S=c(problem.S),
                            R=c(problem.R), frozen_cost=c(truth.frozen_cost), K_frozen=c(truth.frozen.K),
                            K_forward=c(truth.forward.K))


def step_scores(problem: AugmentedProblem, truth: GroundTruth, K: np.ndarray) -> StepScores:
    """Per step of one run's gains ``K`` (N, m, l) (:func:`toolkit.engine.score.score_gains`, the same
    function the fused ensemble scores with)."""
    return score.score_gains(np.ascontiguousarray(K, dtype=float), score_truth(problem, truth))


def scored_steps(p: np.ndarray, p0: np.ndarray, warmup: int) -> tuple[np.ndarray, np.ndarray]:
    """The steps the statistics count: after the warm-up, and (for K2) where p is excited."""
    after = np.arange(p.shape[0]) >= warmup
    excited = np.linalg.norm(p, axis=-1) >= EXCITATION_FRACTION * np.linalg.norm(p0)
    return after, excited


def quantile_ranks(after: np.ndarray, excited: np.ndarray) -> np.ndarray:
    """The 0-based ranks of :data:`QUANTILES` among the steps after the warm-up, then among those also
    excited (-1 where there are none), at the entries :data:`toolkit.engine.score.RANK_MEDIAN`, ``RANK_P95``,
    ``RANK_MEDIAN_EXCITED``, ``RANK_P95_EXCITED``: NumPy's ``percentile(..., method="inverted_cdf")``
    takes these order statistics, and depends only on the count, so the ranks are taken from NumPy itself."""
    out = np.full(4, -1, dtype=np.int64)
    for mask, (median, p95) in ((after, (score.RANK_MEDIAN, score.RANK_P95)),
                                (after & excited, (score.RANK_MEDIAN_EXCITED, score.RANK_P95_EXCITED))):
        count = int(np.sum(mask))
        if count:
            out[[median, p95]] = np.percentile(np.arange(count), QUANTILES, method="inverted_cdf").astype(int)
    return out


def summarise_scores(scores: list[StepScores], after: np.ndarray, excited: np.ndarray) -> list[dict]:
    """The metrics of B runs from their per-step scores (:func:`toolkit.engine.score.summarise_rows`,
    the reduction the fused ensemble applies to each run as it ends): one dict per run."""
    c = np.ascontiguousarray
    rows = StepScores(*(c(np.stack([s[i] for s in scores]), dtype=float) for i in range(len(StepScores._fields))))
    scoring = score.Scoring(after=c(after), scored2=c(after & excited), ranks=quantile_ranks(after, excited),
                            threshold=float(SETTLE_THRESHOLD))
    out = records(len(scores), score.SUMMARY)
    score.summarise_rows(rows, scoring, out)
    return summary_rows(out)


def summary_rows(out: np.ndarray) -> list[dict]:
    """The per-run :data:`toolkit.engine.score.SUMMARY` records as the metric dicts of ``summary.json``,
    field by field under the same names: NaN as None, and a negative step (never settled, none
    unstable) as None."""
    return [{name: _metric(r[name]) for name in out.dtype.names} for r in out]


def _metric(v):
    if isinstance(v, (np.floating, float)):
        return _float(v)
    return None if v < 0 else int(v)


def gain_metrics(problem: AugmentedProblem, truth: GroundTruth, K: np.ndarray, p: np.ndarray, p0: np.ndarray,
                 warmup: int) -> dict:
    """The gain metrics of one run's gains ``K`` (N, m, l) against ``truth`` (a ground truth that need not
    be the scenario's: the robot's plant in the loop has its own)."""
    after, excited = scored_steps(p, p0, warmup)
    return summarise_scores([step_scores(problem, truth, K)], after, excited)[0]


def _float(v):
    return None if np.isnan(v) else float(v)


def across_seeds(metrics: list[dict]) -> dict:
    """One batch's per-seed metrics summarised across seeds: medians over seeds of the medians, the
    worst seed's 95th percentiles, the median seed's settle step (``inf`` when it never settles), and
    the unstable steps of all seeds together (all steps, and after the warm-up)."""
    settle = sorted(m["settle_step"] if m["settle_step"] is not None else np.inf for m in metrics)
    return {
        "K1_relerr_median": float(np.median([m["K1_relerr_median"] for m in metrics])),
        "K1_relerr_p95_worst": float(max(m["K1_relerr_p95"] for m in metrics)),
        "K2_relerr_median_excited": float(np.median([m["K2_relerr_median_excited"] for m in metrics])),
        "settle_step_median": settle[(len(settle) - 1) // 2],
        "frozen_subopt_median": float(np.median([m["frozen_subopt_median"] for m in metrics])),
        "frozen_subopt_p95_worst": float(max(m["frozen_subopt_p95"] for m in metrics)),
        "unstable_steps": int(sum(m["unstable_steps"] for m in metrics)),
        "unstable_steps_after_warmup": int(sum(m["unstable_steps_after_warmup"] for m in metrics)),
        "cost_median": float(np.median([m["cost"] for m in metrics])),
        "cost_lqr_median": float(np.median([m["cost_lqr"] for m in metrics])),
        "cost_opt": metrics[0]["cost_opt"],
        "cost_ratio_median": float(np.median([m["cost_ratio"] for m in metrics])),
        "cost_ratio_worst": float(max(m["cost_ratio"] for m in metrics)),
        "K2_relerr_median": float(np.median([m["K2_relerr_median"] for m in metrics])),
        "K2_relerr_p95_worst": float(max(m["K2_relerr_p95"] for m in metrics)),
        "K1_relerr_median_frozen": float(np.median([m["K1_relerr_median_frozen"] for m in metrics])),
        "K1_relerr_median_forward": float(np.median([m["K1_relerr_median_forward"] for m in metrics])),
    }

"""The score of a gain against the ground truth, and the per-run statistics of the scores.

Written once, for one run at one step (:func:`score_one`); the per-step path scores a finished trace
with :func:`score_gains`, the fused ensemble calls :func:`score_one` at every step and reduces each
run with :func:`summarise_one` when it ends (:func:`summarise_rows` is that reduction for traces).
The statistics land in a structured array of dtype :data:`SUMMARY` (one record per run, named fields).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .config import INLINE, JIT
from .linalg import is_pd, solve
from .order_statistics import two_ranks

__all__ = ["ScoreTruth", "ScoreWorkspace", "StepScores", "Scoring", "SUMMARY", "RANK_MEDIAN", "RANK_P95",
           "RANK_MEDIAN_EXCITED", "RANK_P95_EXCITED", "score_workspace", "score_one", "score_one_inline", "score_gains",
           "summarise_one", "summarise_rows"]


class ScoreTruth(NamedTuple):
    """The ground truth a gain is scored against, as contiguous arrays: the time-varying optimum (9)
    ``K_opt`` (N, m, l); the environment ``Ae`` (N, n, n), ``Be`` (N, n, m) and ``U`` (q, q) of the
    augmented system (47) (``u_stable``: U is Schur stable); ``S``, ``R`` of (49); ``frozen_cost``
    (N,) the frozen-time DARE optimum ``J(K_dare(k))``; the two other ground truths the K1 error is also
    reported against: ``K_frozen`` (N, m, l) the frozen-time DARE gain of step k and ``K_forward``
    (N, m, l) the forward recursion (7) the paper names."""

    K_opt: np.ndarray
    Ae: np.ndarray
    Be: np.ndarray
    U: np.ndarray
    u_stable: bool
    S: np.ndarray
    R: np.ndarray
    frozen_cost: np.ndarray
    K_frozen: np.ndarray
    K_forward: np.ndarray


class ScoreWorkspace(NamedTuple):
    """The workspace of :func:`score_one` (:func:`score_workspace` allocates it)."""

    F: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    lhs1: np.ndarray
    sol1: np.ndarray
    lhs2: np.ndarray
    sol2: np.ndarray
    lhs3: np.ndarray
    sol3: np.ndarray
    Msolve: np.ndarray
    PI: np.ndarray
    L: np.ndarray
    T12: np.ndarray
    T22: np.ndarray


class StepScores(NamedTuple):
    """One run's scores at every step (N,) (or B runs' (B, N)): the K1 and K2 relative errors against the
    time-varying optimum (9), the frozen-time suboptimality ``J(K(k)) / J(K_dare(k)) - 1`` (``inf``:
    unstable), and the K1 error against the frozen DARE gain and the forward recursion (7)."""

    K1_relerr: np.ndarray
    K2_relerr: np.ndarray
    frozen_subopt: np.ndarray
    K1_relerr_frozen: np.ndarray
    K1_relerr_forward: np.ndarray


RANK_MEDIAN, RANK_P95, RANK_MEDIAN_EXCITED, RANK_P95_EXCITED = 0, 1, 2, 3
"""The entries of :attr:`Scoring.ranks`: the order statistics of the median and of the 95th percentile among
the steps after the warm-up, then among those where p is excited (:func:`toolkit.study.metrics.quantile_ranks`)."""


class Scoring(NamedTuple):
    """The steps the statistics count (``after`` the warm-up; ``scored2`` for K2), the order statistics
    ``ranks`` (int64 (4,), indexed by :data:`RANK_MEDIAN`, :data:`RANK_P95`, :data:`RANK_MEDIAN_EXCITED`,
    :data:`RANK_P95_EXCITED`) and the settle threshold. (The ground truth travels beside it: Numba's
    parallel loops take named tuples of arrays, but not nested ones.)"""

    after: np.ndarray
    scored2: np.ndarray
    ranks: np.ndarray
    threshold: float


@njit(**JIT)
def score_workspace(n, q, m):
    l = n + q
    nn, nq, qq = n * n, n * q, q * q
    big = max(nn, nq, qq)
    return ScoreWorkspace(np.empty((n, n)), np.empty((n, q)), np.empty((l, l)), np.empty((nn, nn)), np.empty((nn, 2)),
                          np.empty((nq, nq)), np.empty((nq, 1)), np.empty((qq, qq)), np.empty((qq, 1)),
                          np.empty((big, big + 2)), np.empty((n, n)), np.empty((n, n)), np.empty((n, q)),
                          np.empty((q, q)))


@njit(**INLINE)
def stein_lhs(Ml, Mr, lhs):
    """The Kronecker form of ``X - Ml' X Mr`` (X of shape (r, s), row-major ``vec``): (r s, r s)."""
    r, s = Ml.shape[0], Mr.shape[0]
    for i in range(r):
        for j in range(s):
            row = i * s + j
            for a in range(r):
                for c in range(s):
                    lhs[row, a * s + c] = (1.0 if (a == i and c == j) else 0.0) - Ml[a, i] * Mr[c, j]


def _score_one(K, kk, k, truth, ws):
    """The gain ``K[kk]`` (m, l) of one run at step k against the ground truth ``truth`` (a
    :class:`ScoreTruth`) of that step, in the workspace ``ws`` (a :class:`ScoreWorkspace`).

    Returns ``(|K1 - K1*| / |K1*|, |K2 - K2*| / |K2*|, J(K) / J(K_dare) - 1, |K1 - K1z| / |K1z|,
    |K1 - K1f| / |K1f|)``: the relative errors of the x and p parts against the time-varying optimum (9)
    ``K_opt[k]``, the frozen-time suboptimality, and the K1 error against the frozen DARE gain
    ``K_frozen[k]`` and the forward recursion (7) ``K_forward[k]``, where ``J(K) = trace(P_K)``, ``P_K = Q + Acl' P_K Acl``, ``Q = S + K'RK`` (as
    :func:`toolkit.truth.stability.gain_cost`).

    The augmented closed loop (47) is block upper triangular, ``Acl = [[F, C], [0, U]]`` with
    ``F = Ae - Be K1``, ``C = -Be K2``, so the Lyapunov equation splits into three Stein equations
    solved in turn (sizes n^2, nq, q^2 instead of (n+q)^2):
    ``P11 = Q11 + F' P11 F``; ``P12 - F' P12 U = Q12 + F' P11 C``;
    ``P22 - U' P22 U = Q22 + C' P11 C + U' P21 C + C' P12 U``. ``J`` is ``inf`` unless ``Acl`` is Schur
    stable, that is unless U is (``u_stable``) and F is; F's test is Lyapunov's: ``P = I + F' P F`` has a
    positive definite solution (solved with the factorisation of the P11 equation).
    """
    K_opt, Ae, Be, U, u_stable, S, R, frozen_cost, K_frozen, K_forward = truth
    F, C, Q, lhs1, sol1, lhs2, sol2, lhs3, sol3, Msolve, PI, L, T12, T22 = ws
    m, l = K.shape[1], K.shape[2]
    n = F.shape[0]
    q = l - n
    num1 = 0.0
    den1 = 0.0
    num2 = 0.0
    den2 = 0.0
    numz = 0.0
    denz = 0.0
    numf = 0.0
    denf = 0.0
    for i in range(m):
        for j in range(l):
            dk = K[kk, i, j] - K_opt[k, i, j]
            d2 = dk * dk
            r2 = K_opt[k, i, j] * K_opt[k, i, j]
            if j < n:
                num1 += d2
                den1 += r2
                dz = K[kk, i, j] - K_frozen[k, i, j]
                numz += dz * dz
                denz += K_frozen[k, i, j] * K_frozen[k, i, j]
                df = K[kk, i, j] - K_forward[k, i, j]
                numf += df * df
                denf += K_forward[k, i, j] * K_forward[k, i, j]
            else:
                num2 += d2
                den2 += r2
    e1 = np.sqrt(num1) / np.sqrt(den1)
    e2 = np.sqrt(num2) / np.sqrt(den2)
    ez = np.sqrt(numz) / np.sqrt(denz)
    ef = np.sqrt(numf) / np.sqrt(denf)
    if not u_stable:
        return e1, e2, np.inf, ez, ef
    for i in range(n):
        for j in range(l):
            s = Ae[k, i, j] if j < n else 0.0
            for c in range(m):
                s -= Be[k, i, c] * K[kk, c, j]
            if j < n:
                F[i, j] = s
            else:
                C[i, j - n] = s
    for i in range(l):
        for j in range(l):
            s = S[i, j]
            for a in range(m):
                for c in range(m):
                    s += K[kk, a, i] * R[a, c] * K[kk, c, j]
            Q[i, j] = s
    # Lemma-2-style Lyapunov test and (the cost of K): P11 = Q11 + F' P11 F, and P = I + F' P F
    stein_lhs(F, F, lhs1)
    for i in range(n):
        for j in range(n):
            sol1[i * n + j, 0] = Q[i, j]
            sol1[i * n + j, 1] = 1.0 if i == j else 0.0
    if not solve(lhs1, sol1, sol1, Msolve):  # in place: _solve reads its right side before writing X
        return e1, e2, np.inf, ez, ef
    for i in range(n):
        for j in range(n):
            PI[i, j] = 0.5 * (sol1[i * n + j, 1] + sol1[j * n + i, 1])
    if not is_pd(PI, 0.0, L):
        return e1, e2, np.inf, ez, ef
    J = 0.0
    for i in range(n):
        J += sol1[i * n + i, 0]
    # P12 - F' P12 U = Q12 + F' P11 C
    for i in range(n):
        for j in range(q):
            s = 0.0
            for a in range(n):
                for c in range(n):
                    s += F[a, i] * sol1[a * n + c, 0] * C[c, j]
            sol2[i * q + j, 0] = Q[i, n + j] + s
    stein_lhs(F, U, lhs2)
    if not solve(lhs2, sol2, sol2, Msolve):
        return e1, e2, np.inf, ez, ef
    # P22 - U' P22 U = Q22 + C' P11 C + U' P21 C + C' P12 U
    for i in range(n):  # T12 = P11 C
        for j in range(q):
            s = 0.0
            for c in range(n):
                s += sol1[i * n + c, 0] * C[c, j]
            T12[i, j] = s
    for i in range(q):
        for j in range(q):
            s = Q[n + i, n + j]
            for a in range(n):
                s += C[a, i] * T12[a, j]
            T22[i, j] = s
    for i in range(q):
        for j in range(q):
            s = 0.0
            for a in range(n):
                for c in range(q):
                    # (U' P21 C)[i, j] = sum U[c, i] P12[a, c] C[a, j]; (C' P12 U)[i, j] = sum C[a, i] P12[a, c] U[c, j]
                    s += U[c, i] * sol2[a * q + c, 0] * C[a, j] + C[a, i] * sol2[a * q + c, 0] * U[c, j]
            sol3[i * q + j, 0] = T22[i, j] + s
    stein_lhs(U, U, lhs3)
    if not solve(lhs3, sol3, sol3, Msolve):
        return e1, e2, np.inf, ez, ef
    for i in range(q):
        J += sol3[i * q + i, 0]
    return e1, e2, J / frozen_cost[k] - 1.0, ez, ef


score_one = njit(**JIT)(_score_one)
score_one_inline = njit(**INLINE)(_score_one)
"""The fused ensemble inlines the score (the same Python function compiled with ``inline="always"``):
faster per step, for a longer first compilation; the per-step path calls it as a function."""


@njit(**JIT)
def score_gains(K, tr):
    """:func:`score_one` at every step of one run's gains ``K`` (N, m, l) against the ground truth ``tr``
    (a :class:`ScoreTruth`): a :class:`StepScores` of arrays (N,)."""
    N, m, l = K.shape
    n = tr.Ae.shape[1]
    e1, e2, sub, ez, ef = np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N)
    ws = score_workspace(n, l - n, m)
    for k in range(N):
        e1[k], e2[k], sub[k], ez[k], ef[k] = score_one(K, k, k, tr, ws)
    return StepScores(e1, e2, sub, ez, ef)


# ---------------------------------------------------------------------------------------------------
# per-run statistics of the per-step scores (the metrics of toolkit.study.metrics)

SUMMARY = np.dtype([("K1_relerr_median", np.float64), ("K1_relerr_p95", np.float64),
                    ("K2_relerr_median_excited", np.float64), ("K2_relerr_p95_excited", np.float64),
                    ("K2_excited_steps", np.int64), ("settle_step", np.int64),
                    ("frozen_subopt_median", np.float64), ("frozen_subopt_p95", np.float64),
                    ("unstable_steps", np.int64), ("unstable_steps_after_warmup", np.int64),
                    ("first_unstable_step", np.int64), ("K2_relerr_median", np.float64),
                    ("K2_relerr_p95", np.float64), ("K1_relerr_median_frozen", np.float64),
                    ("K1_relerr_median_forward", np.float64)], align=True)
"""One run's statistics, under the names of ``summary.json`` (:data:`toolkit.study.metrics.METRIC_KEYS`):
the median and 95th percentile of the K1 error and the frozen-time suboptimality after the warm-up,
of the K2 error where p is excited (``_excited``, over ``K2_excited_steps`` steps) and after the
warm-up (no suffix), the median K1 error against the frozen DARE and the forward recursion (7) (NaN
where no step is); the settle step (-1: never); the unstable steps (all steps, and after the
warm-up) and the first (-1: none)."""


@njit(**JIT)
def summarise_one(scores, scoring, scratch, out, b):
    """Run b's statistics (``out[b]``, a :data:`SUMMARY` record) from its per-step scores ``scores`` (a
    :class:`StepScores` of arrays (N,)) and the steps ``scoring`` counts (a :class:`Scoring`): the median
    and 95th percentile (the order statistics of ``scoring.ranks``: those of NumPy's ``inverted_cdf``) of
    the K1 error and the suboptimality after the warm-up, of the K2 error where ``scored2``; the settle
    step (-1 for never); the unstable steps, after the warm-up too, and the first (-1 for none).
    ``scratch`` (3N,) is the selection's workspace (:func:`toolkit.engine.order_statistics.two_ranks`)."""
    e1, e2, sub, ez, ef = scores
    after, scored2, ranks, threshold = scoring
    N = e1.shape[0]
    rec = out[b]
    median, p95 = ranks[RANK_MEDIAN], ranks[RANK_P95]
    median_excited, p95_excited = ranks[RANK_MEDIAN_EXCITED], ranks[RANK_P95_EXCITED]
    rec.K1_relerr_median, rec.K1_relerr_p95 = two_ranks(e1, after, median, p95, scratch)
    rec.K2_relerr_median_excited, rec.K2_relerr_p95_excited = two_ranks(e2, scored2, median_excited, p95_excited,
                                                                        scratch)
    rec.frozen_subopt_median, rec.frozen_subopt_p95 = two_ranks(sub, after, median, p95, scratch)
    rec.K2_relerr_median, rec.K2_relerr_p95 = two_ranks(e2, after, median, p95, scratch)
    rec.K1_relerr_median_frozen = two_ranks(ez, after, median, median, scratch)[0]
    rec.K1_relerr_median_forward = two_ranks(ef, after, median, median, scratch)[0]
    excited_steps = 0
    for k in range(N):
        if scored2[k]:
            excited_steps += 1
    rec.K2_excited_steps = excited_steps
    last = -1
    unstable = 0
    unstable_after = 0
    first = -1
    for k in range(N):
        if not (e1[k] < threshold):
            last = k
        if not np.isfinite(sub[k]):
            unstable += 1
            if after[k]:
                unstable_after += 1
            if first < 0:
                first = k
    rec.settle_step = 0 if last < 0 else (-1 if last == N - 1 else last + 1)
    rec.unstable_steps = unstable
    rec.unstable_steps_after_warmup = unstable_after
    rec.first_unstable_step = first


@njit(**JIT)
def summarise_rows(scores, scoring, out):
    """:func:`summarise_one` for every row of the per-step scores ``scores`` (a :class:`StepScores` of
    arrays (B, N)) into ``out`` (B,) of :data:`SUMMARY`."""
    E1, E2, SUB, EZ, EF = scores
    B, N = E1.shape
    scratch = np.empty(3 * N)
    for b in range(B):
        summarise_one(StepScores(E1[b], E2[b], SUB[b], EZ[b], EF[b]), scoring, scratch, out, b)

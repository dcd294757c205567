"""The score of a tile's gains against the ground truth at one step (:func:`toolkit.engine.score.score_one`
lane by lane), into that step's row of the tile's score arrays; and the score of a chunk of runs from the
gains they applied (:func:`score_range`), the runs as the lanes."""

from __future__ import annotations

import numpy as np
from numba import njit

from .config import INLINE, JIT
from .lanes import TILE
from .simd import sqrt, where
from .score import StepScores, score_one_inline, score_workspace, summarise_one

__all__ = ["score_lanes", "score_range", "lane_rows", "summarise_tile", "N1_CONSTS", "TRANSPOSE_STEPS"]


@njit(**INLINE)
def _pivot_ok(a):
    return (abs(a) > 0.0) & np.isfinite(abs(a))  # & and |, not and/or: a branch keeps the loop over lanes scalar


@njit(**INLINE)
def score_lanes(K, k, truth, sws, Kone, consts, out, row):
    """:func:`toolkit.engine.score.score_one` of every lane's gain ``K`` (m, l, TILE) at step k against
    ``truth`` (a :class:`toolkit.engine.score.ScoreTruth`) into ``out[:, row, :]`` (``out`` (5, rows,
    TILE): the K1 and K2 errors, the frozen-time suboptimality, the K1 errors against the frozen DARE
    and the forward recursion).

    For ``n = q = 1`` (the scalar environment and reference) the lanes run the per-run function's
    arithmetic in its order, its three 1 x 1 Stein equations and its early returns as selects; any
    other size calls the per-run function lane by lane (``sws`` its workspace, ``Kone`` (1, m, l)). ``consts``
    (:data:`N1_CONSTS`,) holds the step's scalars of the truth for the scalar case."""
    n = truth.Ae.shape[1]
    m, l, T = K.shape[0], K.shape[1], K.shape[2]
    if n != 1 or l != 2 or m != 1 or not truth.u_stable:
        for t in range(T):
            for i in range(m):
                for j in range(l):
                    Kone[0, i, j] = K[i, j, t]
            e1, e2, sub, ez, ef = score_one_inline(Kone, 0, k, truth, sws)
            out[0, row, t] = e1
            out[1, row, t] = e2
            out[2, row, t] = sub
            out[3, row, t] = ez
            out[4, row, t] = ef
        return
    S = truth.S
    consts[0], consts[1], consts[2], consts[3] = truth.Ae[k, 0, 0], truth.Be[k, 0, 0], S[0, 0], S[0, 1]
    consts[4], consts[5], consts[6], consts[7] = S[1, 1], truth.R[0, 0], truth.U[0, 0], truth.K_opt[k, 0, 0]
    consts[8], consts[9], consts[10] = truth.K_opt[k, 0, 1], truth.K_frozen[k, 0, 0], truth.K_forward[k, 0, 0]
    consts[11] = truth.frozen_cost[k]
    _score_n1(K, out, row, consts)


N1_CONSTS = 12
"""The truth's scalars :func:`score_lanes` hands the scalar case at a step."""


@njit(**JIT)  # called, not inlined: compiled on its own, its loop over the lanes vectorises whatever the caller
def _score_n1(K, out, row, consts):
    """The lanes of :func:`score_lanes` for n = q = m = 1: the gains ``K`` (1, 2, TILE) against the truth's
    scalars at the step ``consts`` (``Ae, Be, S00, S01, S11, R, U, K1*, K2*``, the frozen DARE's and the
    forward recursion's K1, the frozen-time optimal cost), the scores into ``out[:, row, :]``."""
    Ae, Be, S00, S01, S11, R, U = consts[0], consts[1], consts[2], consts[3], consts[4], consts[5], consts[6]
    K1o, K2o, K1z, K1f, cost = consts[7], consts[8], consts[9], consts[10], consts[11]
    T = K.shape[2]
    s1, s2 = np.sqrt(0.0 + K1o * K1o), np.sqrt(0.0 + K2o * K2o)  # the optimum's norms, the same in every lane
    sz, sf = np.sqrt(0.0 + K1z * K1z), np.sqrt(0.0 + K1f * K1f)
    lhs3 = 1.0 - U * U  # the Stein equation of P22: (1 - U U) P22 = ...
    ok3 = _pivot_ok(lhs3)
    for t in range(T):
        K1, K2 = K[0, 0, t], K[0, 1, t]
        d1, d2, dz, df = K1 - K1o, K2 - K2o, K1 - K1z, K1 - K1f
        out[0, row, t] = sqrt(0.0 + d1 * d1) / s1  # |K1 - K1*| / |K1*|
        out[1, row, t] = sqrt(0.0 + d2 * d2) / s2
        out[3, row, t] = sqrt(0.0 + dz * dz) / sz
        out[4, row, t] = sqrt(0.0 + df * df) / sf
        F = Ae - Be * K1  # (47) Acl = [[F, C], [0, U]], F = Ae - Be K1
        C = 0.0 - Be * K2  # C = -Be K2
        Q00 = S00 + K1 * R * K1  # Q = S + K' R K
        Q01 = S01 + K1 * R * K2
        Q11 = S11 + K2 * R * K2
        lhs1 = 1.0 - F * F  # P11 = Q11 + F' P11 F and P = I + F' P F
        ok = _pivot_ok(lhs1)
        P11 = Q00 / lhs1
        PI = 1.0 / lhs1
        PI = 0.5 * (PI + PI)
        ok = ok & (PI - 0.0 > 0.0)  # Lyapunov: F is Schur stable
        J = 0.0 + P11
        sol2 = Q01 + (0.0 + F * P11 * C)  # P12 - F' P12 U = Q12 + F' P11 C
        lhs2 = 1.0 - F * U
        ok = ok & _pivot_ok(lhs2)
        P12 = sol2 / lhs2
        T22 = Q11 + C * (0.0 + P11 * C)  # P22 - U' P22 U = Q22 + C' P11 C + U' P21 C + C' P12 U
        sol3 = T22 + (0.0 + (U * P12 * C + C * P12 * U))
        P22 = sol3 / lhs3
        J += P22
        v = J / cost - 1.0
        out[2, row, t] = where(ok & ok3, v, np.inf)


TRANSPOSE_STEPS = 64
"""Steps of a tile's scores kept in the lanes' layout (:func:`score_lanes`' rows) before :func:`lane_rows`
moves them into each lane's row: (5, 64, TILE) doubles (160 KiB for 64 lanes) stay in the core's cache."""


@njit(**INLINE)
def lane_rows(scores, lane_scores, count, k):
    """After step k: where the step ends a block of :data:`TRANSPOSE_STEPS` steps or the run (``N``, the
    length of ``lane_scores`` (5, TILE, N)), the block's rows of ``scores`` (5, TRANSPOSE_STEPS, TILE)
    (:func:`score_lanes` writes step k into row ``k % TRANSPOSE_STEPS``) into the rows of lanes
    ``0 .. count - 1``: a lane's steps one after the other, for :func:`summarise_tile`. Moved from a buffer
    of the whole run (5, N, TILE), each block's values went out to memory and came back."""
    N = lane_scores.shape[2]
    if (k + 1) % TRANSPOSE_STEPS != 0 and k != N - 1:
        return
    k0 = k - k % TRANSPOSE_STEPS
    for j in range(scores.shape[0]):
        for t in range(count):
            for kk in range(k0, k + 1):
                lane_scores[j, t, kk] = scores[j, kk - k0, t]


@njit(**INLINE)
def summarise_tile(lane_scores, count, diverged, scratch, scoring, out, b0):
    """Lanes ``0 .. count - 1`` of a tile's scores ``lane_scores`` (5, TILE, N) (:func:`lane_rows`' rows)
    reduced by :func:`toolkit.engine.score.summarise_one` into ``out[b0 + t]``, where the lane's run did not
    diverge (``diverged[t] < 0``) (``scratch`` (3N,) the selection's buffer)."""
    for t in range(count):
        if diverged[t] < 0:
            summarise_one(StepScores(lane_scores[0, t], lane_scores[1, t], lane_scores[2, t], lane_scores[3, t],
                                     lane_scores[4, t]), scoring, scratch, out, b0 + t)


@njit(**JIT, nogil=True)
def score_range(runs, outputs, truth, scoring):
    """The score of the runs ``b0 .. b1 - 1`` of a block (``runs = (b0, b1)``) from the gains they applied,
    ``outputs.gains[b - b0]`` (N, m, l) (kept by :func:`toolkit.engine.fused.run_range`), against the ground
    truth ``truth`` (a :class:`toolkit.engine.score.ScoreTruth`), reduced by
    :func:`toolkit.engine.score.summarise_one` into ``outputs.summary[b]``; a run that diverged
    (``outputs.diverged[b] >= 0``) keeps its summary undefined.

    The runs are the lanes of :func:`score_lanes` (at most :data:`toolkit.engine.lanes.TILE` at once): the
    per-run score's arithmetic in its order, so the same numbers. One compiled kernel for every method (its
    arguments name no critic), called after each chunk of a block: inlined in every method's loop, the score
    was compiled again with each, and it unpacked its ground truth and workspace, two dozen arrays whose
    reference counts it paid, at every step."""
    b0, b1 = runs
    G = outputs.gains
    N, m, l = G.shape[1], G.shape[2], G.shape[3]
    n = truth.Ae.shape[1]
    sws = score_workspace(n, l - n, m)
    Kone = np.empty((1, m, l))
    consts = np.empty(N1_CONSTS)
    T = min(TILE, b1 - b0)
    Kl = np.empty((m, l, T))
    scores = np.empty((5, TRANSPOSE_STEPS, T))
    lane_scores = np.empty((5, T, N))
    scratch = np.empty(3 * N)
    for t0 in range(b0, b1, T):
        count = min(T, b1 - t0)
        for k in range(N):
            for t in range(T):
                r = t0 + min(t, count - 1) - b0  # the spare lanes repeat the last run (computed, never read)
                for i in range(m):
                    for j in range(l):
                        Kl[i, j, t] = G[r, k, i, j]
            score_lanes(Kl, k, truth, sws, Kone, consts, scores, k % TRANSPOSE_STEPS)
            lane_rows(scores, lane_scores, count, k)
        summarise_tile(lane_scores, count, outputs.diverged[t0:t0 + count], scratch, scoring, outputs.summary, t0)

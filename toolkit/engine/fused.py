"""The fused ensemble driver: all steps of Algorithm 2 for a block of seeds in one compiled call, the
seeds split across Numba's threads, each seed scored on the fly and reduced to its statistics.

It runs any method registered with :mod:`toolkit.engine.protocol` (the step is resolved, and
inlined, from the type of ``state`` when the driver is compiled for it) and calls the same per-run
functions as the per-step path (:func:`toolkit.engine.loop.loop_one`, the critic's ``step``,
:func:`toolkit.engine.score.score_one`), so seed s of a block gives the numbers of a run of s alone.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .config import PARALLEL
from .linalg import finite
from .loop import cost_one, loop_one
from .protocol import critic_step, critic_workspace, exploration_scale, gain_row
from .score import SUMMARY, score_one_inline, score_workspace, summarise_one

__all__ = ["LoopInputs", "Scoring", "run_block", "driver_for", "new_outputs", "KERNEL_LOCK"]


class LoopInputs(NamedTuple):
    """What every seed of a scenario shares: ``x0`` (B, n) the initial positions; the reference ``P``
    (N, q) = ``p(k)``, ``UP`` = ``U p(k)`` and ``valid`` (N,) (False where k+1 is a re-trigger); the
    environment ``Ae``, ``Be`` (N, ...); ``S``, ``R`` of (49); ``xd`` (N, n) and ``S1``, ``R1`` of (44)."""

    x0: np.ndarray
    P: np.ndarray
    UP: np.ndarray
    valid: np.ndarray
    Ae: np.ndarray
    Be: np.ndarray
    S: np.ndarray
    R: np.ndarray
    xd: np.ndarray
    S1: np.ndarray
    R1: np.ndarray


class Scoring(NamedTuple):
    """The steps the statistics count (``after`` the warm-up; ``scored2`` for K2), the order statistics
    ``ranks`` and the settle threshold. (The ground truth travels beside it: Numba's parallel loops take
    named tuples of arrays, but not nested ones.)"""

    after: np.ndarray
    scored2: np.ndarray
    ranks: np.ndarray
    threshold: float


@njit(**PARALLEL)
def run_block(state, settings, inputs, noise, bound, truth, scoring, K_ref, out, cost, cost_ref, diverged):
    """All ``N`` steps of Algorithm 2 for the B runs of ``noise`` (B, N, m), in place on ``state``, the
    runs split across Numba's threads.

    Each run b, at each step k: its gain (:func:`toolkit.engine.protocol.gain_row` of ``state.K``),
    scored against the ground truth ``truth`` (a :class:`toolkit.engine.score.ScoreTruth`; ``None``: no
    score, and Numba compiles that variant without it) into the run's own arrays, reduced to ``out[b]``
    (a :data:`toolkit.engine.score.SUMMARY` record) when it ends; the closed loop with the noise
    ``noise[b, k]`` times the method's exploration factor (:func:`toolkit.engine.protocol.exploration_scale`,
    1.0 for a method without a schedule); the summand of (44) into ``cost[b]``; at a valid transition the
    method's step. With a reference schedule ``K_ref`` (N, m, l) (the ``lqr`` gains), the same pass then
    runs the reference closed loop under the noise the run applied and sums its (44) into ``cost_ref[b]``
    (the reference does not stop with the run: its cost is that of all N steps, the steps after a
    divergence with the noise as drawn).

    A run whose state becomes non-finite or exceeds ``bound`` stops there: ``diverged[b]`` is that
    step (else -1) and its summary is left undefined.
    """
    B, N, m = noise.shape
    # Named tuples are unpacked here, once, and the score's workspace once per run: an array taken out of
    # a tuple inside the step loop costs its reference count at every step (measured: 0.1 us per step).
    x0, P, UP, valid, Ae, Be, S, R, xd, S1, R1 = inputs
    n = x0.shape[1]
    q = P.shape[1]
    l = n + q
    E = noise.reshape(B * N, m)
    K = state.K
    if truth is not None:
        K_opt, tAe, tBe, U, u_stable, tS, tR, frozen_cost, K_frozen, K_forward = truth
        after, scored2, ranks, threshold = scoring
    for b in prange(B):
        x = np.empty((1, n))
        for i in range(n):
            x[0, i] = x0[b, i]
        eta, f, eta_next = np.empty((1, l)), np.empty((1, m)), np.empty((1, l))
        F, C, Q, lhs1, sol1, lhs2, sol2, lhs3, sol3, Ms, PI, Ls, T12, T22 = score_workspace(n, q, m)
        ws = critic_workspace(state, settings, l, m)
        e1s, e2s, subs, ezs, efs, scratch = np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N)
        c = 0.0
        Ea = np.empty((N, m))  # the noise this run applies: (43) times the method's exploration factor
        for k in range(N):
            for i in range(m):
                Ea[k, i] = E[b * N + k, i]
        for k in range(N):
            bad = False
            for i in range(n):
                if not (abs(x[0, i]) <= bound):
                    bad = True
            if bad:
                diverged[b] = k
                break
            kk = np.int64(gain_row(state, b, k))  # (the prange index is unsigned)
            if truth is not None:
                e1s[k], e2s[k], subs[k], ezs[k], efs[k] = score_one_inline(
                    K, kk, k, K_opt, tAe, tBe, U, u_stable, tS, tR, frozen_cost, K_frozen, K_forward,
                    F, C, Q, lhs1, sol1, lhs2, sol2, lhs3, sol3, Ms, PI, Ls, T12, T22)
            scale = exploration_scale(state, b)  # the method decides its excitation (1.0: the run's sigma)
            for i in range(m):
                Ea[k, i] = scale * Ea[k, i]
            g = loop_one(x, 0, P, UP, k, K, kk, Ea, k, Ae, Be, k, S, R, eta, f, eta_next, 0)  # (50), (1), (51)
            c += cost_one(x, 0, xd, k, f, 0, S1, R1)  # (44)
            if not (np.isfinite(g) and finite(eta_next)):
                diverged[b] = k + 1
                break
            if valid[k]:
                critic_step(np.int64(b), 0, k, eta, f, g, eta_next, state, settings, ws)  # the method's own step
            for i in range(n):
                x[0, i] = eta_next[0, i]
        cost[b] = c
        if K_ref is not None:
            xr = np.empty((1, n))
            for i in range(n):
                xr[0, i] = x0[b, i]
            etar, fr, etar_next = np.empty((1, l)), np.empty((1, m)), np.empty((1, l))
            cr = 0.0
            for k in range(N):  # the reference under the same noise: (50), (1), (44)
                loop_one(xr, 0, P, UP, k, K_ref, k, Ea, k, Ae, Be, k, S, R, etar, fr, etar_next, 0)
                cr += cost_one(xr, 0, xd, k, fr, 0, S1, R1)
                for i in range(n):
                    xr[0, i] = etar_next[0, i]
            cost_ref[b] = cr
        if truth is not None and diverged[b] < 0:
            summarise_one(e1s, e2s, subs, ezs, efs, after, scored2, ranks, threshold, scratch, out, b)


run_block_uncached = njit(error_model="numpy")(run_block.py_func)
""":func:`run_block` for methods registered from outside the package: one thread, compiled once per
process (about 30 s) and never cached, so that the package's cache index names no module another
process may lack. (A method moved into the package runs in the cached, threaded driver.)"""


def driver_for(state):
    """The driver that runs ``state``'s method: the cached one for the package's own methods."""
    return run_block if type(state).__module__.startswith("toolkit.") else run_block_uncached


def new_outputs(B: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``out`` (B,) of :data:`SUMMARY` (NaN and -1), ``cost`` (B,) and ``diverged`` (B,) for :func:`run_block`."""
    out = np.zeros(B, dtype=SUMMARY)
    for name in SUMMARY.names:
        out[name] = np.nan if SUMMARY[name].kind == "f" else -1
    return out, np.zeros(B), np.full(B, -1, dtype=np.int64)


KERNEL_LOCK = threading.Lock()
"""Numba's default threading layer (workqueue) must not run two parallel kernels at once: callers on
several threads (a Dask worker's) take turns; each call uses all of Numba's threads anyway."""

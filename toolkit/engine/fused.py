"""The one loop of Algorithm 2 (:func:`run_range`: all steps of a range of runs in one compiled call) and the
ensemble driver (:func:`run_block`: the runs of a block in chunks on several threads, each scored on the
fly and reduced to its statistics).

Both run any method registered with :mod:`toolkit.engine.protocol` (its step is resolved, and
inlined, from the type of ``state`` when the loop is compiled for it). The traced path
(:func:`toolkit.engine.stepwise.simulate`) calls :func:`run_range` with a :class:`TraceArrays`, the
ensemble without, so every branch of a critic's step runs in both and seed s of a block gives the
numbers of a run of s alone (tests/test_one_loop.py).

One compiled driver per method: what a call leaves out (the score, the reference run, the trace) is
passed as the same named tuple with zero steps (:func:`no_truth`, :func:`no_scoring`, :func:`no_reference`,
:func:`no_trace`), not as ``None``, so the argument types, and hence Numba's compiled variant, are the same
for every call of a method: the traced run, the scored ensemble and the bare one share one compile
(tests/test_one_driver.py counts them). The threads are Python's (:mod:`toolkit.engine.threads`), not
Numba's ``prange``, whose parallel driver was a second compile of the whole loop.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np
from numba import njit

from ..jit import records
from .config import JIT
from .linalg import finite
from .loop import cost_one, environment_step, impedance_force, utility
from .protocol import critic_step, critic_workspace, exploration_scale, gain_row, uncached_copy
from .score import SUMMARY, Scoring, ScoreTruth
from .score_lanes import score_range
from .threads import split

__all__ = ["LoopInputs", "Scoring", "Block", "Outputs", "TraceArrays", "run_range", "run_block", "run_for", "GAINS_BYTES",
           "new_outputs", "contiguous", "contiguous_fields", "no_truth", "no_scoring", "no_reference", "no_trace", "KERNEL_LOCK"]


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


class Block(NamedTuple):
    """What a block of B runs does not share: ``noise`` (B, N, m) the drawn exploration (43) of each run,
    ``bound`` the divergence bound on ``|x|`` and ``start`` the step index of the block's first step (the
    critic sees ``start + k``: a long run continued in chunks)."""

    noise: np.ndarray
    bound: float
    start: int


class Outputs(NamedTuple):
    """Per run b: ``summary[b]`` (a :data:`toolkit.engine.score.SUMMARY` record), ``cost[b]`` the sum
    (44), ``cost_ref[b]`` that of the reference (NaN without one), ``diverged[b]`` the step where the run
    stopped (-1: it did not); and ``gains`` (R, N, m, l), the gain every step of a scored run applied, row
    ``b - b0`` for the runs ``b0 ..`` of the call (the score's pass, :func:`toolkit.engine.score_lanes.score_range`,
    reads them; zero rows when nothing is scored)."""

    summary: np.ndarray
    cost: np.ndarray
    cost_ref: np.ndarray
    diverged: np.ndarray
    gains: np.ndarray


class TraceArrays(NamedTuple):
    """What a traced run keeps (:class:`toolkit.engine.stepwise.Trace`): the position ``X`` (N, B, n)
    and the force ``F`` (N, B, m) at step k, the gain applied ``Ks`` (N, B, m, l), the noise applied
    ``E`` (N, B, m) ((43) times the method's exploration factor) and ``x_last`` (B, n) the position
    after the last step (after a divergence: the offending one)."""

    X: np.ndarray
    F: np.ndarray
    Ks: np.ndarray
    E: np.ndarray
    x_last: np.ndarray


@njit(**JIT, nogil=True)
def run_range(runs, state, settings, inputs, block, truth, scoring, K_ref, outputs, trace):
    """All ``N`` steps of Algorithm 2 for the runs ``b0 .. b1 - 1`` of the block (``runs = (b0, b1)``), one
    after the other, in place on their rows of ``state``: the one loop every path runs (the ensemble calls
    it on chunks of its runs from several threads, :func:`run_block`; the traced path once per run with
    ``trace``). Compiled without the GIL, so that the threads run at once.

    At each step k of run b: the gain (:func:`toolkit.engine.protocol.gain_row` of ``state.K``), kept in
    ``outputs.gains[b - b0, k]`` when the call is scored (``truth`` a :class:`toolkit.engine.score.ScoreTruth`;
    one of zero steps, :func:`no_truth`: no score), for the score's pass after the call
    (:func:`toolkit.engine.score_lanes.score_range`: one compiled kernel for every method); the closed loop (45), (50), (1), (46), (51) with the drawn noise
    times the method's exploration factor (:func:`toolkit.engine.protocol.exploration_scale`, 1.0 for
    a method without a schedule); the summand of (44) into ``outputs.cost[b]``; at a valid transition
    the method's step (:func:`toolkit.engine.protocol.critic_step`). With ``K_ref`` (N, m, l) (the
    ``lqr`` gains; zero steps, :func:`no_reference`: none) the same
    pass then runs the reference closed loop under the noise the run applied and sums its (44) into
    ``outputs.cost_ref[b]`` (over all N steps, the steps after a divergence with the noise as drawn).
    With ``trace`` (a :class:`TraceArrays` of N steps; zero steps, :func:`no_trace`: nothing kept) the
    steps are written to column b of its arrays.

    A run whose state becomes non-finite or exceeds ``block.bound`` stops there:
    ``outputs.diverged[b]`` is that step (else -1) and its summary is left undefined.
    """
    # Named tuples are unpacked here, once: an array taken out of a tuple inside the step loop costs its
    # reference count at every step.
    x0, P, UP, valid, Ae, Be, S, R, xd, S1, R1 = inputs
    noise, bound, start = block
    N, m = noise.shape[1], noise.shape[2]
    n = x0.shape[1]
    q = P.shape[1]
    l = n + q
    b0, b1 = runs
    gains = outputs.gains
    K = state.K
    # what this call leaves out has zero steps (one compiled variant); the gains only where they fit
    score = truth.K_opt.shape[0] > 0 and gains.shape[0] >= b1 - b0 and gains.shape[1] == N
    keep = trace.X.shape[0] > 0
    reference = K_ref.shape[0] > 0
    for b in range(b0, b1):
        E = noise[b]
        x = np.empty((1, n))
        for i in range(n):
            x[0, i] = x0[b, i]
        eta, f, eta_next = np.empty((1, l)), np.empty((1, m)), np.empty((1, l))
        ws = critic_workspace(state, settings, l, m)
        c = 0.0
        Ea = np.empty((N, m))  # the noise this run applies: (43) times the method's exploration factor
        for k in range(N):
            for i in range(m):
                Ea[k, i] = E[k, i]
        diverged = -1
        for k in range(N):
            bad = False
            for i in range(n):
                if not (abs(x[0, i]) <= bound):
                    bad = True
            if bad:
                diverged = k
                break
            kk = np.int64(gain_row(state, b, k))
            if score:
                for i in range(m):
                    for j in range(l):
                        gains[b - b0, k, i, j] = K[kk, i, j]  # scored after the call (score_range)
            scale = exploration_scale(state, b)  # the method decides its excitation (1.0: the run's sigma)
            for i in range(m):
                Ea[k, i] = scale * Ea[k, i]
            impedance_force(x, P, k, K, kk, Ea, k, eta, f, 0)  # (45), (43), (50)
            environment_step(x, f, Ae, Be, UP, k, eta_next, 0)  # (1), (46)
            g = utility(eta, f, S, R, 0)  # (51)
            c += cost_one(x, 0, xd, k, f, 0, S1, R1)  # (44)
            if keep:
                for i in range(n):
                    trace.X[k, b, i] = x[0, i]
                for i in range(m):
                    trace.F[k, b, i] = f[0, i]
                    trace.E[k, b, i] = Ea[k, i]
                    for j in range(l):
                        trace.Ks[k, b, i, j] = K[kk, i, j]
            for i in range(n):
                x[0, i] = eta_next[0, i]
            if not (np.isfinite(g) and finite(eta_next)):
                diverged = k + 1
                break
            if valid[k]:
                critic_step(b, 0, start + k, eta, f, g, eta_next, state, settings, ws)  # the method's own step
        outputs.cost[b] = c
        outputs.diverged[b] = diverged
        if keep:
            for i in range(n):
                trace.x_last[b, i] = x[0, i]
        if reference:
            xr = np.empty((1, n))
            for i in range(n):
                xr[0, i] = x0[b, i]
            etar, fr, etar_next = np.empty((1, l)), np.empty((1, m)), np.empty((1, l))
            cr = 0.0
            for k in range(N):  # the reference under the same noise: (50), (1), (44)
                impedance_force(xr, P, k, K_ref, k, Ea, k, etar, fr, 0)
                environment_step(xr, fr, Ae, Be, UP, k, etar_next, 0)
                cr += cost_one(xr, 0, xd, k, fr, 0, S1, R1)
                for i in range(n):
                    xr[0, i] = etar_next[0, i]
            outputs.cost_ref[b] = cr


def run_block(state, settings, inputs, block, truth, scoring, K_ref, outputs, threads=None):
    """:func:`run_range` on every run b of the block (``block.noise`` (B, N, m)), in chunks of runs on
    ``threads`` threads (default: Numba's setting, :func:`toolkit.engine.threads.threads_now`), in place
    on ``state`` and ``outputs``: the compiled step the traced path runs, every branch of it, with no
    trace. A scored block (``truth`` of N steps) keeps each chunk's gains (at most :data:`GAINS_BYTES` a
    chunk) and scores them in the same thread right after (:func:`toolkit.engine.score_lanes.score_range`). A
    method registered from outside the package runs in the uncached copy, on one thread."""
    B, N, m = block.noise.shape
    n = inputs.x0.shape[1]
    l = n + inputs.P.shape[1]
    own = _own(state)
    loop = run_range if own else run_range_uncached
    trace = no_trace(n, m, l)
    threads = threads if own else 1
    if truth.K_opt.shape[0] == 0:
        split(loop, B, (state, settings, inputs, block, truth, scoring, K_ref, outputs, trace), threads)
        return

    def chunk(runs):
        out = outputs._replace(gains=np.empty((runs[1] - runs[0], N, m, l)))
        loop(runs, state, settings, inputs, block, truth, scoring, K_ref, out, trace)
        score_range(runs, out, truth, scoring)

    split(chunk, B, (), threads, most=max(1, GAINS_BYTES // max(1, 8 * N * m * l)))


GAINS_BYTES = 32 * 2 ** 20
"""The most memory one chunk of a scored block keeps its gains in (32 MiB: 80 runs of ``episodic``'s 26 000
steps for n = 1; the chunks of two threads, 64 MiB)."""


run_range_uncached = uncached_copy(run_range)
""":func:`run_range` for methods registered from outside the package: compiled once per process (about 30 s)
and never cached, so that the package's cache index names no module another process may lack; run on one
thread (a method from outside need not be safe to run on several). A method moved into the package runs in
the cached one."""


def _own(state) -> bool:
    return type(state).__module__.startswith("toolkit.")


def run_for(state):
    """:func:`run_range` for ``state``'s method: the cached one for the package's own methods."""
    return run_range if _own(state) else run_range_uncached


def contiguous(a, dtype=None) -> np.ndarray:
    """``a`` as a C-contiguous, writable array (a copy only where it is not): what the drivers take, so that
    a read-only input (a frozen environment's arrays, a broadcast view) is not another compiled variant."""
    return np.require(a, dtype=dtype, requirements=("C", "W"))


def contiguous_fields(t):
    """The named tuple ``t`` with every array field :func:`contiguous`."""
    return type(t)(*(contiguous(v) if isinstance(v, np.ndarray) else v for v in t))


def no_truth(n: int, q: int, m: int) -> ScoreTruth:
    """The ground truth of zero steps: :func:`run_range` scores nothing (the types of a real one, so the same
    compiled variant runs)."""
    l = n + q
    return ScoreTruth(K_opt=np.zeros((0, m, l)), Ae=np.zeros((0, n, n)), Be=np.zeros((0, n, m)), U=np.zeros((q, q)),
                      u_stable=False, S=np.zeros((l, l)), R=np.zeros((m, m)), frozen_cost=np.zeros(0),
                      K_frozen=np.zeros((0, m, l)), K_forward=np.zeros((0, m, l)))


def no_scoring() -> Scoring:
    """The scored steps of a run that is not scored (beside :func:`no_truth`)."""
    return Scoring(after=np.zeros(0, dtype=bool), scored2=np.zeros(0, dtype=bool), ranks=np.full(4, -1, dtype=np.int64),
                   threshold=0.0)


def no_reference(m: int, l: int) -> np.ndarray:
    """The reference gains of zero steps: :func:`run_range` runs no reference."""
    return np.zeros((0, m, l))


def no_trace(n: int, m: int, l: int) -> TraceArrays:
    """The trace of zero steps: :func:`run_range` keeps nothing (what :func:`run_block` passes)."""
    return TraceArrays(X=np.empty((0, 1, n)), F=np.empty((0, 1, m)), Ks=np.empty((0, 1, m, l)), E=np.empty((0, 1, m)),
                       x_last=np.empty((0, n)))


def new_outputs(B: int) -> Outputs:
    """:class:`Outputs` for B runs: the summaries NaN and -1, the costs 0 (the reference's NaN), no divergence,
    no gains kept (:func:`run_block` gives each scored chunk its own)."""
    out = records(B, SUMMARY)
    for name in SUMMARY.names:
        out[name] = np.nan if SUMMARY[name].kind == "f" else -1
    return Outputs(summary=out, cost=np.zeros(B), cost_ref=np.full(B, np.nan), diverged=np.full(B, -1, dtype=np.int64),
                   gains=np.zeros((0, 0, 1, 1)))


KERNEL_LOCK = threading.Lock()
"""Callers on several threads (a Dask worker's) take turns at the ensemble: each call already uses all of
the threads (:func:`run_block`), so two at once would only share the cores."""

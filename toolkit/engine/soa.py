"""The ensemble driver in structure of arrays (:func:`run_block_lanes`): the runs of a block in tiles
of :data:`toolkit.engine.lanes.TILE`, every per-run array of a tile with the run (the lane) as its last
axis, so each equation of Algorithm 2 is a loop over the lanes the compiler vectorises.

It computes, run by run, what :func:`toolkit.engine.fused.run_block` computes, in the same order of
operations (so the same numbers, bitwise; tests/test_soa.py): the closed loop (45), (50), (1), (46),
(51), the cost (44), the score against the ground truth at every step (:func:`toolkit.engine.score_lanes.score_lanes`)
reduced at the end of the tile by :func:`toolkit.engine.score.summarise_one`, the ``lqr`` reference run
under the same noise, the divergence step; the method's step is its tile step (a :class:`LaneKernel`
registered with its :class:`toolkit.engine.protocol.CriticKernel` as ``soa``), resolved from the type of
the state when the driver is compiled, as :func:`toolkit.engine.protocol.critic_step` is.

A lane whose run has stopped (diverged) computes on with its state frozen: every write of a lane's
state is a select on the lane's flag, so the other lanes never see it and its numbers stay those of
the step where it stopped. A tile with fewer runs than lanes repeats its last run in the spare lanes.
The driver applies the noise (43) as drawn: it serves methods without an exploration schedule.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload

from ..jit import interpreted
from .config import INLINE, JIT
from .lanes import TILE
from .loop_lanes_n1 import closed_loop_n1, reference_n1
from .protocol import _KERNELS, _registered
from .score import score_workspace
from .score_lanes import N1_CONSTS, TRANSPOSE_STEPS, lane_rows, score_lanes, summarise_tile
from .scratch import ScratchPool
from .threads import split

__all__ = ["LaneKernel", "CHUNK", "run_block_lanes", "run_tiles", "has_lanes", "always"]

CHUNK = 64
"""Steps of a tile's noise moved into the lanes' layout at once."""


def always(l: int, m: int) -> int:
    """The lanes for a block of any size: ``LaneKernel.min_batch`` 1."""
    return 1


class LaneKernel(NamedTuple):
    """A method's step on a tile of lanes (the ``soa`` of its :class:`toolkit.engine.protocol.CriticKernel`):

    * ``workspace(l, m)``: the tile's arrays (a ``NamedTuple`` with a field ``K`` (m, l, TILE), the
      gains the lanes apply);
    * ``load(state, b0, count, w)``: runs ``b0 .. b0 + count - 1`` of ``state`` into lanes 0 .. count - 1
      (the spare lanes repeat the last run);
    * ``step(k, eta, f, g, eta_next, go, settings, w)``: the method's step in every lane where ``go``
      (TILE,) is 1, on the lanes' transitions (``eta`` (l, TILE), ...);
    * ``store(state, b0, count, w)``: lanes 0 .. count - 1 back into the runs' state;
    * ``explore(w)`` (optional, for a method with an exploration schedule): the factors (TILE,) of the
      lanes' next noise (43), which the driver applies as the per-run driver does
      (:func:`toolkit.engine.protocol.exploration_scale`);
    * ``min_batch(l, m)``: the fewest runs of a block of the sizes ``l``, ``m`` the lanes are worth it for
      (:func:`always`: 1). A tile computes all its TILE lanes however few runs it holds, and on one thread,
      so where a lane costs a sizeable part of the per-run step a small block runs faster in the per-run
      driver (the same numbers), which also shares it over the threads. ``benchmarks/lanes_speed.py``
      measures the lane's cost against the per-run step (``--dimension`` for the general sizes).
    """

    workspace: Callable
    load: Callable
    step: Callable
    store: Callable
    explore: Callable | None = None
    min_batch: Callable = always


def has_lanes(state, settings=None, batch=None) -> bool:
    """Whether ``state``'s method has a tile step the package's cached driver runs (one of the package's
    own methods, whose exploration schedule, if it has one, its tile step has too, and with ``settings``
    not asking for the guard's fallback, which the tile step does not have; and compiled), and, given the
    ``batch`` (runs in the block), whether the block has the tile step's ``min_batch`` runs."""
    kernel = _KERNELS.get(type(state))
    return (kernel is not None and kernel.soa is not None
            and (kernel.exploration is None or kernel.soa.explore is not None)
            and (batch is None or batch >= kernel.soa.min_batch(state.K.shape[2], state.K.shape[1]))
            and type(state).__module__.startswith("toolkit.") and not getattr(settings, "fallback", False)
            and not interpreted())  # interpreted, the per-run loop: the tile step's resolution is a compiled one


def lanes_workspace(state, l, m):
    """The registered tile workspace of ``state``'s method (resolved when the driver is compiled)."""
    raise NotImplementedError("lanes_workspace runs inside compiled drivers only")


def lanes_load(state, b0, count, w):
    """The registered ``load`` of ``state``'s method (resolved when the driver is compiled)."""
    raise NotImplementedError("lanes_load runs inside compiled drivers only")


def lanes_store(state, b0, count, w):
    """The registered ``store`` of ``state``'s method (resolved when the driver is compiled)."""
    raise NotImplementedError("lanes_store runs inside compiled drivers only")


def lanes_step(state, k, eta, f, g, eta_next, go, settings, w):
    """The registered tile ``step`` of ``state``'s method (resolved when the driver is compiled)."""
    raise NotImplementedError("lanes_step runs inside compiled drivers only")


def lanes_explore(state, w, E, kc, x, alive, bound):
    """Row ``kc`` of the lanes' noise ``E`` (CHUNK, m, TILE) times the method's exploration factors
    (resolved when the driver is compiled; nothing for a method without a schedule)."""
    raise NotImplementedError("lanes_explore runs inside compiled drivers only")


def _lanes_of(state):
    cls = _registered(state)
    return None if cls is None or _KERNELS[cls].soa is None else _KERNELS[cls].soa


@overload(lanes_workspace)
def _lanes_workspace(state, l, m):
    lanes = _lanes_of(state)
    if lanes is None:
        return None
    workspace = lanes.workspace
    return lambda state, l, m: workspace(l, m)


@overload(lanes_load)
def _lanes_load(state, b0, count, w):
    lanes = _lanes_of(state)
    if lanes is None:
        return None
    load = lanes.load
    return lambda state, b0, count, w: load(state, b0, count, w)


@overload(lanes_store)
def _lanes_store(state, b0, count, w):
    lanes = _lanes_of(state)
    if lanes is None:
        return None
    store = lanes.store
    return lambda state, b0, count, w: store(state, b0, count, w)


@overload(lanes_explore)
def _lanes_explore(state, w, E, kc, x, alive, bound):
    lanes = _lanes_of(state)
    if lanes is None:
        return None
    if lanes.explore is None:
        return lambda state, w, E, kc, x, alive, bound: None
    explore = lanes.explore

    def impl(state, w, E, kc, x, alive, bound):
        # the per-run driver scales step k's noise unless the run stopped before it (toolkit.engine.fused.run_range)
        factor = explore(w)
        n, T = x.shape[0], x.shape[1]
        for t in range(T):
            on = alive[t] != 0
            for i in range(n):
                on = on and abs(x[i, t]) <= bound
            for i in range(E.shape[1]):
                E[kc, i, t] = factor[t] * E[kc, i, t] if on else E[kc, i, t]

    return impl


# Called, not inlined at the IR level: inlined (``overload(..., inline="always")``), the tile step's writes
# to the lanes' arrays did not reach them (the guard's counts stayed at their loaded values).
@overload(lanes_step)
def _lanes_step(state, k, eta, f, g, eta_next, go, settings, w):
    lanes = _lanes_of(state)
    if lanes is None:
        return None
    step = lanes.step

    def impl(state, k, eta, f, g, eta_next, go, settings, w):
        step(k, eta, f, g, eta_next, go, settings, w)

    return impl


class LoopLanes(NamedTuple):
    """A tile's closed loop, (rows, TILE) each: the position ``x``, ``eta``, the force ``f``,
    ``eta_next``, the utility ``g``, the cost (44) so far; the reference run's ``xr``, ``etar``, ``fr``,
    ``etar_next``, ``cost_ref``; per lane ``alive`` (1 until the run stops), ``diverged`` (its step, -1),
    a ``flag`` and ``tmp`` workspace; ``E`` (CHUNK, m, TILE) the next steps' noise (43)."""

    x: np.ndarray
    eta: np.ndarray
    f: np.ndarray
    eta_next: np.ndarray
    g: np.ndarray
    cost: np.ndarray
    xr: np.ndarray
    etar: np.ndarray
    fr: np.ndarray
    etar_next: np.ndarray
    cost_ref: np.ndarray
    alive: np.ndarray
    diverged: np.ndarray
    flag: np.ndarray
    tmp: np.ndarray
    E: np.ndarray


@njit(**JIT)
def loop_lanes(n, q, m):
    l = n + q
    z = np.zeros
    return LoopLanes(z((n, TILE)), z((l, TILE)), z((m, TILE)), z((l, TILE)), z(TILE), z(TILE), z((n, TILE)),
                     z((l, TILE)), z((m, TILE)), z((l, TILE)), z(TILE), np.ones(TILE, np.int64),
                     np.full(TILE, -1, np.int64), z(TILE, np.int64), z(TILE), z((CHUNK, m, TILE)))


@njit(**INLINE)
def command_lanes(x, P, k, K, E, kc, eta, f):
    """(45) ``eta = [x; p(k)]`` and (50) ``f = -K eta + e`` in every lane, the gain ``K`` (m, l, TILE) and
    the noise (43) row ``kc`` of ``E`` (CHUNK, m, TILE)."""
    n, T = x.shape[0], x.shape[1]
    q = P.shape[1]
    m = f.shape[0]
    for i in range(n):
        for t in range(T):
            eta[i, t] = x[i, t]  # (45) eta = [x; p]
    for i in range(q):
        for t in range(T):
            eta[n + i, t] = P[k, i]
    for i in range(m):
        for t in range(T):
            f[i, t] = E[kc, i, t]  # (43) e(k)
        for j in range(n + q):
            for t in range(T):
                f[i, t] -= K[i, j, t] * eta[j, t]  # (50) f = -K eta + e


@njit(**INLINE)
def reference_command_lanes(x, P, k, K, E, kc, eta, f):
    """``command_lanes`` with the one gain ``K[k]`` (N, m, l) of every lane (the ``lqr`` reference)."""
    n, T = x.shape[0], x.shape[1]
    q = P.shape[1]
    m = f.shape[0]
    for i in range(n):
        for t in range(T):
            eta[i, t] = x[i, t]
    for i in range(q):
        for t in range(T):
            eta[n + i, t] = P[k, i]
    for i in range(m):
        for t in range(T):
            f[i, t] = E[kc, i, t]
        for j in range(n + q):
            kij = K[k, i, j]
            for t in range(T):
                f[i, t] -= kij * eta[j, t]


@njit(**INLINE)
def environment_lanes(x, f, Ae, Be, UP, k, eta_next):
    """(1) ``x(k+1) = Ae x + Be f`` and (46) ``p(k+1) = U p(k)`` in every lane: (48) ``eta(k+1)``."""
    n, T = x.shape[0], x.shape[1]
    q = UP.shape[1]
    m = f.shape[0]
    for i in range(n):
        for t in range(T):
            eta_next[i, t] = 0.0
        for j in range(n):
            a = Ae[k, i, j]
            for t in range(T):
                eta_next[i, t] += a * x[j, t]  # (1)
        for j in range(m):
            b = Be[k, i, j]
            for t in range(T):
                eta_next[i, t] += b * f[j, t]
    for i in range(q):
        for t in range(T):
            eta_next[n + i, t] = UP[k, i]  # (46)


@njit(**INLINE)
def utility_lanes(eta, f, S, R, g):
    """(51) ``g = eta' S eta + f' R f`` in every lane, into ``g`` (TILE,)."""
    l, T = eta.shape[0], eta.shape[1]
    m = f.shape[0]
    for t in range(T):
        g[t] = 0.0
    for i in range(l):
        for j in range(l):
            s = S[i, j]
            for t in range(T):
                g[t] += eta[i, t] * s * eta[j, t]  # (51)
    for i in range(m):
        for j in range(m):
            s = R[i, j]
            for t in range(T):
                g[t] += f[i, t] * s * f[j, t]


@njit(**INLINE)
def cost_lanes(x, xd, k, f, S1, R1, c):
    """The summand of (44), ``(x - xd)' S1 (x - xd) + f' R1 f``, in every lane, into ``c`` (TILE,)."""
    n, T = x.shape[0], x.shape[1]
    m = f.shape[0]
    for t in range(T):
        c[t] = 0.0
    for i in range(n):
        for j in range(n):
            s, di, dj = S1[i, j], xd[k, i], xd[k, j]
            for t in range(T):
                c[t] += (x[i, t] - di) * s * (x[j, t] - dj)  # (44)
    for i in range(m):
        for j in range(m):
            s = R1[i, j]
            for t in range(T):
                c[t] += f[i, t] * s * f[j, t]  # (44)


@njit(**INLINE)
def load_noise(noise, b0, count, k0, E):
    """Steps ``k0 .. k0 + CHUNK - 1`` of the lanes' noise (43) (``noise`` (B, N, m), the runs' layout)
    into ``E`` (CHUNK, m, TILE)."""
    N, m = noise.shape[1], noise.shape[2]
    steps = min(CHUNK, N - k0)
    for t in range(E.shape[2]):
        b = b0 + min(t, count - 1)
        for kc in range(steps):
            for i in range(m):
                E[kc, i, t] = noise[b, k0 + kc, i]


@njit(**JIT, nogil=True)
def run_tiles(tiles, state, settings, inputs, block, truth, scoring, K_ref, outputs, scratch):
    """All N steps of the runs of tiles ``j0 .. j1 - 1`` of the block (``tiles = (j0, j1)``; tile j holds runs
    ``j * TILE ..``, at most TILE of them), tile after tile, in lanes: what
    :func:`toolkit.engine.fused.run_range` does for each run, in the same order, the scores kept in
    ``scratch`` (a :class:`toolkit.engine.scratch.TileScratch` of N steps; of 0 steps for a call that does
    not score). Compiled without the GIL (:func:`run_block_lanes` calls it from several threads)."""
    x0, P, UP, valid, Ae, Be, S, R, xd, S1, R1 = inputs
    noise, bound, start = block
    B, N, m = noise.shape[0], noise.shape[1], noise.shape[2]
    n = x0.shape[1]
    q = P.shape[1]
    l = n + q
    score = truth.K_opt.shape[0] > 0  # what the call leaves out has zero steps (toolkit.engine.fused.no_truth)
    reference = K_ref.shape[0] > 0
    scalar = n == 1 and q == 1 and m == 1
    sws = score_workspace(n, q, m)
    Kone = np.empty((1, m, l))
    consts = np.empty(N1_CONSTS)
    scores, lane_scores, selection = scratch  # every row of every lane rewritten by each tile
    j0, j1 = tiles
    for tile in range(j0, j1):
        b0 = tile * TILE
        count = min(TILE, B - b0)
        w = lanes_workspace(state, l, m)
        lanes_load(state, b0, count, w)
        lw = loop_lanes(n, q, m)
        T = lw.x.shape[1]  # TILE, known at run time only: the loops over lanes vectorise
        x, eta, f, eta_next, g, cost, xr, etar, fr, etar_next, cost_ref, alive, diverged, flag, tmp, E = lw
        for t in range(TILE):
            for i in range(n):
                x[i, t] = x0[b0 + min(t, count - 1), i]
                xr[i, t] = x[i, t]
        for k in range(N):
            kc = k % CHUNK
            if kc == 0:
                load_noise(noise, b0, count, k, E)
            lanes_explore(state, w, E, kc, x, alive, bound)  # (43) times the method's factor, if it has one
            if scalar:  # n = q = m = 1: the loop below fused into one pass over the lanes, the same numbers
                if score:
                    score_lanes(w.K, k, truth, sws, Kone, consts, scores, k % TRANSPOSE_STEPS)
                    lane_rows(scores, lane_scores, count, k)
                closed_loop_n1(k, kc, lw, w.K, inputs, bound)
                if valid[k]:
                    lanes_step(state, start + k, eta, f, g, eta_next, alive, settings, w)
                if reference:
                    reference_n1(k, kc, lw, K_ref, inputs)
                continue
            for t in range(T):
                flag[t] = 0
            for i in range(n):
                for t in range(T):
                    flag[t] = flag[t] if abs(x[i, t]) <= bound else 1
            for t in range(T):
                stop = alive[t] != 0 and flag[t] != 0
                diverged[t] = k if stop else diverged[t]
                alive[t] = 0 if stop else alive[t]
            for i in range(n):
                for t in range(T):
                    x[i, t] = x[i, t] if alive[t] != 0 else 0.0  # a run that stopped computes on, unseen
            if score:
                score_lanes(w.K, k, truth, sws, Kone, consts, scores, k % TRANSPOSE_STEPS)
                lane_rows(scores, lane_scores, count, k)
            command_lanes(x, P, k, w.K, E, kc, eta, f)  # (45), (43), (50)
            environment_lanes(x, f, Ae, Be, UP, k, eta_next)  # (1), (46)
            utility_lanes(eta, f, S, R, g)  # (51)
            cost_lanes(x, xd, k, f, S1, R1, tmp)  # (44)
            for t in range(T):
                cost[t] = cost[t] + tmp[t] if alive[t] != 0 else cost[t]
                flag[t] = 0 if np.isfinite(g[t]) else 1
            for i in range(l):
                for t in range(T):
                    flag[t] = flag[t] if np.isfinite(eta_next[i, t]) else 1
            for i in range(n):
                for t in range(T):
                    x[i, t] = eta_next[i, t]
            for t in range(T):
                stop = alive[t] != 0 and flag[t] != 0
                diverged[t] = k + 1 if stop else diverged[t]
                alive[t] = 0 if stop else alive[t]
            if valid[k]:
                lanes_step(state, start + k, eta, f, g, eta_next, alive, settings, w)  # the method's own step
            if reference:  # the reference under the same noise: (50), (1), (44)
                reference_command_lanes(xr, P, k, K_ref, E, kc, etar, fr)
                environment_lanes(xr, fr, Ae, Be, UP, k, etar_next)
                cost_lanes(xr, xd, k, fr, S1, R1, tmp)
                for t in range(T):
                    cost_ref[t] += tmp[t]
                for i in range(n):
                    for t in range(T):
                        xr[i, t] = etar_next[i, t]
        lanes_store(state, b0, count, w)
        for t in range(count):
            outputs.cost[b0 + t] = cost[t]
            outputs.diverged[b0 + t] = diverged[t]
            if reference:
                outputs.cost_ref[b0 + t] = cost_ref[t]
        if score:
            summarise_tile(lane_scores, count, diverged, selection, scoring, outputs.summary, b0)


def run_block_lanes(state, settings, inputs, block, truth, scoring, K_ref, outputs, threads=None, pool=None):
    """:func:`run_tiles` on every tile of the block, in chunks of tiles on ``threads`` threads (default:
    Numba's setting, :func:`toolkit.engine.threads.threads_now`), each chunk with a scratch from ``pool``
    (a :class:`toolkit.engine.scratch.ScratchPool`; default: one for this call)."""
    B = block.noise.shape[0]
    steps = block.noise.shape[1] if truth.K_opt.shape[0] > 0 else 0  # a call that does not score keeps no scores
    pool = ScratchPool() if pool is None else pool

    def chunk(tiles):
        scratch = pool.take(steps)
        try:
            run_tiles(tiles, state, settings, inputs, block, truth, scoring, K_ref, outputs, scratch)
        finally:
            pool.give(scratch)

    split(chunk, (B + TILE - 1) // TILE, (), threads)

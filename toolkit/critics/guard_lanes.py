"""The guard of :mod:`toolkit.critics.guard` on a tile of lanes (the last axis of every array, TILE
long): the watchdog and the guarded policy improvement (22)/(52), lane by lane the arithmetic and the
branches of :func:`toolkit.critics.guard.watchdog` and :func:`toolkit.critics.guard.improve`, the
branches as selects."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..engine.config import INLINE
from .guard import GAIN_NOT_FINITE, GAIN_TOO_LARGE, H_NOT_PD, HFF_NOT_PD
from ..engine.lanes import TILE, is_pd_lanes, solve_lanes
from ..engine.simd import sqrt, where


GUARD_FIELDS = ("rejected", "clipped", "h_not_pd_steps", "first_step", "first_reason", "fell_back", "limit")
"""The fields of a :data:`toolkit.critics.guard.GUARD` record; a critic's lanes hold each as an array
(TILE,) of the same name (float64: the counts are exact up to 2^53), beside the improvement's workspace: ``L`` (d, d,
TILE), ``Hff`` (m, m, TILE), ``Ms`` (m, m + l, TILE) the solve's, ``Knew`` (m, l, TILE), int64 (TILE,)
``okH``, ``okF``, ``okS``, ``piv``, ``reason`` and float (TILE,) ``s``, ``best``, ``norm``, ``step``, ``old``.
(Fields of the critic's one named tuple: the watchdog and the improvement take that tuple.)"""


@njit(**INLINE)
def load_guard(guard, b0, count, w):
    """Lanes t < count from records ``guard[b0 + t]``; the rest repeat the last."""
    for t in range(TILE):
        rec = guard[b0 + min(t, count - 1)]
        w.rejected[t] = rec.rejected
        w.clipped[t] = rec.clipped
        w.h_not_pd_steps[t] = rec.h_not_pd_steps
        w.first_step[t] = rec.first_step
        w.first_reason[t] = rec.first_reason
        w.fell_back[t] = rec.fell_back
        w.limit[t] = rec.limit


@njit(**INLINE)
def store_guard(guard, b0, count, w):
    for t in range(count):
        rec = guard[b0 + t]
        rec.rejected = int(w.rejected[t])
        rec.clipped = int(w.clipped[t])
        rec.h_not_pd_steps = int(w.h_not_pd_steps[t])
        rec.first_step = int(w.first_step[t])
        rec.first_reason = int(w.first_reason[t])
        rec.fell_back = int(w.fell_back[t])
        rec.limit = w.limit[t]


@njit(**INLINE)
def watchdog_lanes(k, eta, eta_next, factor, go, w):
    """:func:`toolkit.critics.guard.watchdog` in every lane where ``go`` (TILE,) is 1, on the critic's
    lanes ``w`` (its gains ``K``, ``K0`` (m, l, TILE), the guard's fields): ``w.learn`` (TILE,) receives 1
    where the lane learns this step (``go``, and no trip now or before). ``eta``, ``eta_next`` (l, TILE)."""
    K, K0, learn, scale, big = w.K, w.K0, w.learn, w.norm, w.step  # norm, step: free until improve_lanes
    l, T = eta.shape[0], eta.shape[1]
    m = K.shape[0]
    fell_back, limits = w.fell_back, w.limit  # out of the tuple once (each access is a reference count)
    for t in range(T):
        scale[t] = 0.0
        big[t] = 0.0
    for i in range(l):
        for t in range(T):
            scale[t] = max(scale[t], abs(eta[i, t]))  # |eta(0)|, max norm
            v = abs(eta_next[i, t])
            big[t] = np.inf if (not np.isfinite(v) or big[t] == np.inf) else max(big[t], v)
    for t in range(T):
        live = go[t] != 0 and fell_back[t] < 0
        limit = factor * max(scale[t], 1e-12) if limits[t] <= 0.0 else limits[t]
        limits[t] = limit if live else limits[t]
        trip = live and big[t] > limit  # |eta(k+1)| beyond factor |eta(0)|: learning stops, K0 applies
        fell_back[t] = k if trip else fell_back[t]
        learn[t] = 1 if (live and not trip) else 0
        big[t] = 1.0 if trip else 0.0
    for i in range(m):
        for j in range(l):
            for t in range(T):
                K[i, j, t] = K0[i, j, t] if big[t] != 0.0 else K[i, j, t]


@njit(**INLINE)
def improve_lanes(k, H, l, settings, w):
    """:func:`toolkit.critics.guard.improve` (22)/(52) ``K = H_ff^-1 H_f_eta`` in every lane where
    ``w.learn`` is 1, kept only where it is safe: :func:`improve_held_lanes` with no column held
    (``w.hold`` is l in every lane)."""
    improve_held_lanes(k, H, l, w.hold, w.learn, settings, w)


@njit(**INLINE)
def improve_held_lanes(k, H, l, hold, on, settings, w):
    """:func:`toolkit.critics.guard.improve_held` (22)/(52) ``K = H_ff^-1 H_f_eta`` in every lane where
    ``on`` (TILE,) is 1, kept only where it is safe, the columns ``hold[t] .. l - 1`` of lane t held;
    ``H`` (d, d, TILE), ``w`` the critic's lanes (its gains ``K`` (m, l, TILE), the guard's fields and the
    workspace of :data:`GUARD_FIELDS`, ``Kold`` (m, l, TILE), ``rel`` (TILE,)). Each branch of the per-run
    function is a select here: H not positive definite (counted; a rejection when ``require_h_pd``), H_ff
    not positive definite or its solve singular, the gain not finite, its norm over ``gain_limit``
    (rejections: the gain stays, the first recorded), and the trust region (a step longer than
    ``max_gain_step * max(|K|, 1)`` is clipped, counted). ``w.rel`` receives each lane's relative step
    ``|K_new - K| / |K|`` of the gain applied (0 where it stays), as the per-run function returns it."""
    gain_limit, max_gain_step, require = settings.gain_limit, settings.max_gain_step, settings.require_h_pd
    d = H.shape[0]
    m = d - l
    T = H.shape[2]
    # out of the tuple once: inside a loop, each access of a tuple's array costs a reference count
    L, Hff, Ms, Knew, K, Kold, rel, reason = w.L, w.Hff, w.Ms, w.Knew, w.K, w.Kold, w.rel, w.reason
    norms, steps, olds, alpha, okH, okF, okS = w.norm, w.step, w.old, w.s, w.okH, w.okF, w.okS
    h_not_pd, rejections, first_step, first_reason, clipped = w.h_not_pd_steps, w.rejected, w.first_step, \
        w.first_reason, w.clipped
    is_pd_lanes(H, d, L, okH, alpha)  # Lemma 2: H > 0
    for t in range(T):
        bad = okH[t] == 0
        h_not_pd[t] += 1 if (bad and on[t] != 0) else 0
        reason[t] = H_NOT_PD if (bad and require) else 0
    for i in range(m):
        for j in range(m):
            for t in range(T):
                Hff[i, j, t] = H[l + i, l + j, t]  # (14) the f-f block
                Ms[i, j, t] = H[l + i, l + j, t]
        for j in range(l):
            for t in range(T):
                Ms[i, m + j, t] = H[l + i, j, t]  # (14) the f-eta block
    is_pd_lanes(Hff, m, L, okF, alpha)
    solve_lanes(Ms, m, l, Knew, okS, w.piv, w.best)  # (52) K_new = H_ff^-1 H_f_eta
    for t in range(T):
        r = reason[t]
        r = HFF_NOT_PD if (r == 0 and okF[t] == 0) else r
        r = HFF_NOT_PD if (r == 0 and okS[t] == 0) else r
        reason[t] = r
        norms[t] = 0.0
        steps[t] = 0.0
        olds[t] = 0.0
    for i in range(m):
        for j in range(l):
            for t in range(T):
                kn = Knew[i, j, t]
                norms[t] += kn * kn  # the checks see the whole candidate
                Knew[i, j, t] = where(j >= hold[t], K[i, j, t], kn)  # held: the data say nothing new
                dk = Knew[i, j, t] - K[i, j, t]
                steps[t] += dk * dk
                olds[t] += K[i, j, t] * K[i, j, t]
    for t in range(T):
        norm = sqrt(norms[t])
        r = reason[t]
        if r == 0:
            r = GAIN_NOT_FINITE if not np.isfinite(norm) else (GAIN_TOO_LARGE if norm > gain_limit else 0)
        reason[t] = r
        live = on[t] != 0
        rejected = live and r != 0
        rejections[t] += 1 if rejected else 0
        first = rejected and first_step[t] < 0
        first_step[t] = k if first else first_step[t]
        first_reason[t] = r if first else first_reason[t]
        radius = max_gain_step * max(sqrt(olds[t]), 1.0)  # the trust region
        root = sqrt(steps[t])
        clip = root > radius
        accept = live and r == 0
        clipped[t] += 1 if (accept and clip) else 0
        alpha[t] = (radius / root if clip else 1.0) if accept else 0.0  # 0: the gain stays
        rel[t] = 0.0
    for i in range(m):
        for j in range(l):
            for t in range(T):
                Kold[i, j, t] = K[i, j, t]
                v = K[i, j, t] + alpha[t] * (Knew[i, j, t] - K[i, j, t])
                K[i, j, t] = where(alpha[t] != 0.0, v, K[i, j, t])
                dk = K[i, j, t] - Kold[i, j, t]
                rel[t] += dk * dk
    for t in range(T):
        rel[t] = where(alpha[t] != 0.0, sqrt(rel[t]) / max(sqrt(olds[t]), 1e-300), 0.0)

"""The guard every learning critic shares: policy improvement (22)/(52) kept only where it is safe,
and the watchdog that falls back to the initial policy (``v0`` of Algorithm 1).

The checks are model-free: the estimated ``H`` positive definite (Lemma 2), its ``H_ff`` block
positive definite (so that (52) is a minimiser), the gain finite, its norm at most ``gain_limit``;
otherwise the previous gain stays (the safe policy). An accepted gain is approached by a step of at
most ``max_gain_step * max(|K|, 1)`` (a trust region: the optimal gain of a slowly varying
environment does not jump, a badly conditioned estimate does). The watchdog: once ``|eta|`` exceeds
``watchdog * |eta(0)|`` the run stops learning and applies ``K0`` for good.

Each run's record is one element of a structured array of dtype :data:`GUARD`; the compiled
functions update it in place, :func:`report` turns it into the summary's words.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..engine.config import INLINE, JIT
from ..engine.linalg import is_pd, solve
from ..jit import records

__all__ = ["GUARD", "REJECTION_REASONS", "GainWorkspace", "new_guard", "gain_workspace", "initial_gain", "improve", "improve_held", "watchdog",
           "report"]

GUARD = np.dtype([("rejected", np.int64), ("clipped", np.int64), ("h_not_pd_steps", np.int64),
                  ("first_step", np.int64), ("first_reason", np.int64), ("fell_back", np.int64),
                  ("limit", np.float64)], align=True)
"""Per run: rejected and clipped updates, steps with H not positive definite, the first rejection
(step and reason, -1 for none), the watchdog's step (-1 for none) and its limit on ``|eta|``."""

REJECTION_REASONS = (
    "",
    "estimated H is not positive definite (Lemma 2)",
    "estimated H_ff is not positive definite: (52) has no minimum",
    "gain is not finite",
    "gain norm exceeds gain_limit",
)
H_NOT_PD, HFF_NOT_PD, GAIN_NOT_FINITE, GAIN_TOO_LARGE = 1, 2, 3, 4


def new_guard(batch: int) -> np.ndarray:
    """A fresh record per run: nothing rejected, no watchdog trip."""
    guard = records(batch, GUARD)
    guard["first_step"] = -1
    guard["fell_back"] = -1
    return guard


class GainWorkspace(NamedTuple):
    """``L`` (d, d), ``Hff`` (m, m), ``Hfx`` (m, l), which receives the new gain, ``Msolve`` (m, m + l) the
    solve's workspace, ``Kold`` (m, l) the gain before the step."""

    L: np.ndarray
    Hff: np.ndarray
    Hfx: np.ndarray
    Msolve: np.ndarray
    Kold: np.ndarray


@njit(**JIT)
def gain_workspace(l, m):
    d = l + m
    return GainWorkspace(np.empty((d, d)), np.empty((m, m)), np.empty((m, l)), np.empty((m, m + l)), np.empty((m, l)))


def initial_gain(H0: np.ndarray, l: int) -> np.ndarray:
    """(52) ``K0 = H_ff^{-1} H_f_eta`` of the prior ``H0`` (d, d): the initial policy of a critic."""
    return np.linalg.solve(H0[l:, l:], H0[l:, :l])


@njit(**INLINE)
def improve(b, k, H, l, K, settings, guard, gw):
    """Policy improvement (22)/(52) ``K = H_ff^{-1} H_f_eta`` for run b, kept only where it is safe.
    ``settings`` are the critic's (any named tuple with ``gain_limit``, ``max_gain_step`` and
    ``require_h_pd``); ``gw`` a :class:`GainWorkspace`. Returns the relative step of the gain
    (:func:`improve_held`)."""
    return improve_held(b, k, H, l, l, K, settings, guard, gw)


@njit(**INLINE)
def improve_held(b, k, H, l, hold_from, K, settings, guard, gw):
    """:func:`improve` with the gain's columns ``hold_from .. l-1`` held at their value (a critic holds
    the reference columns K2 while the data do not excite ``p``); ``hold_from = l`` holds none. The
    checks see the whole candidate gain; the trust region and the update the held one.

    Returns the relative step ``|K_new - K| / |K|`` of the gain applied (0 when the guard kept the gain):
    a critic that iterates (22) stops once it is small."""
    L, Hff, Hfx, Msolve, Kold = gw.L, gw.Hff, gw.Hfx, gw.Msolve, gw.Kold
    gain_limit, max_gain_step = settings.gain_limit, settings.max_gain_step
    d = H.shape[0]
    m = d - l
    rec = guard[b]
    reason = 0
    if not is_pd(H, 0.0, L):  # Lemma 2: H > 0
        rec.h_not_pd_steps += 1
        if settings.require_h_pd:
            reason = H_NOT_PD
    for i in range(m):
        for j in range(m):
            Hff[i, j] = H[l + i, l + j]  # (14) the f-f block
        for j in range(l):
            Hfx[i, j] = H[l + i, j]  # (14) the f-eta block
    if reason == 0 and not is_pd(Hff, 0.0, L):
        reason = HFF_NOT_PD
    if reason == 0:
        if not solve(Hff, Hfx, Hfx, Msolve):  # (52) K_new = H_ff^-1 H_f_eta, into Hfx
            reason = HFF_NOT_PD
    K_new = Hfx
    step = 0.0
    old = 0.0
    if reason == 0:
        norm = 0.0
        for i in range(m):
            for j in range(l):
                norm += K_new[i, j] * K_new[i, j]
        norm = np.sqrt(norm)
        for i in range(m):
            for j in range(hold_from, l):
                K_new[i, j] = K[b, i, j]  # held: the data say nothing new about these columns
        for i in range(m):
            for j in range(l):
                dk = K_new[i, j] - K[b, i, j]
                step += dk * dk
                old += K[b, i, j] * K[b, i, j]
        if not np.isfinite(norm):
            reason = GAIN_NOT_FINITE
        elif norm > gain_limit:
            reason = GAIN_TOO_LARGE

    if reason != 0:
        rec.rejected += 1
        if rec.first_step < 0:
            rec.first_step = k
            rec.first_reason = reason
        return 0.0
    radius = max_gain_step * max(np.sqrt(old), 1.0)  # the trust region
    alpha = 1.0
    if np.sqrt(step) > radius:
        alpha = radius / np.sqrt(step)
        rec.clipped += 1
    for i in range(m):
        for j in range(l):
            Kold[i, j] = K[b, i, j]
            K[b, i, j] += alpha * (K_new[i, j] - K[b, i, j])
    applied = 0.0
    for i in range(m):
        for j in range(l):
            dk = K[b, i, j] - Kold[i, j]
            applied += dk * dk
    return np.sqrt(applied) / max(np.sqrt(old), 1e-300)


@njit(**INLINE)
def watchdog(b, k, eta, r, eta_next, K, K0, factor, guard):
    """The safe policy: once ``|eta(k+1)|`` exceeds ``factor * |eta(0)|`` (max norms), run b (whose
    ``eta`` and ``eta_next`` are row ``r``) stops learning and applies the initial policy ``K0`` for
    the rest of the run. Returns True when run b is (now) in that state."""
    rec = guard[b]
    if rec.fell_back >= 0:
        return True
    if rec.limit <= 0.0:
        scale = 0.0
        for i in range(eta.shape[1]):
            scale = max(scale, abs(eta[r, i]))
        rec.limit = factor * max(scale, 1e-12)
    big = 0.0
    for i in range(eta_next.shape[1]):
        v = abs(eta_next[r, i])
        if not np.isfinite(v):
            big = np.inf
            break
        big = max(big, v)
    if big > rec.limit:
        rec.fell_back = k
        for i in range(K.shape[1]):
            for j in range(K.shape[2]):
                K[b, i, j] = K0[b, i, j]
        return True
    return False


def report(guard: np.ndarray, b: int, watchdog_factor: float) -> dict:
    """Run b's guard record in the words of ``summary.json``."""
    rec = guard[b]
    fell_back = int(rec["fell_back"])
    return {
        "rejected_updates": int(rec["rejected"]),
        "clipped_updates": int(rec["clipped"]),
        "h_not_pd_steps": int(rec["h_not_pd_steps"]),
        "first_rejection_step": None if rec["first_step"] < 0 else int(rec["first_step"]),
        "first_rejection_reason": REJECTION_REASONS[int(rec["first_reason"])] or None,
        "safe_policy": "keep the last accepted gain; after a watchdog trip, the initial gain K0",
        "watchdog_step": None if fell_back < 0 else fell_back,
        "watchdog_reason": None if fell_back < 0 else
        f"|eta| exceeded {watchdog_factor:g} x |eta(0)| = {float(rec['limit']):.3g}: learning stopped, "
        "the initial gain K0 applied from then on",
    }

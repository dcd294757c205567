"""The guard every learning critic shares: policy improvement (22)/(52) kept only where it is safe,
and the watchdog that falls back to the initial policy (``v0`` of Algorithm 1).

The checks are model-free: the estimated ``H`` positive definite (Lemma 2), its ``H_ff`` block
positive definite (so that (52) is a minimiser), the gain finite, its norm at most ``gain_limit``;
otherwise the previous gain stays (the safe policy). An accepted gain is approached by a step of at
most ``max_gain_step * max(|K|, 1)`` (a trust region: the optimal gain of a slowly varying
environment does not jump, a badly conditioned estimate does). The watchdog: once ``|eta|`` exceeds
``watchdog * |eta(0)|`` the run stops learning and applies ``K0`` for good.

The fallback (an option of every critic that calls :func:`fallback`; off unless its settings say
``fallback``): a closed loop whose measured state grows geometrically returns to the last gain known
to contract, and never to one that is not known to (``K0`` is not, unless measured so). The growth
monitor reads the smoothed energy ``E <- (E + |eta(k+1)|^2) / 2`` (it falls at most by half per step,
so a zero crossing of the state is no rise from nothing) against its mean over ``fallback_mean``
(outside rises): ``grow_steps`` rising steps ending ``growth^2`` above both the energy before the rise
and that mean, or one sample ``growth^4`` above the mean, trip it (each sample enters the mean clipped
at ``growth^2`` times it, so an excursion does not raise the reference). A gain is known to contract when,
over the ``grow_steps`` steps after it was applied, the energy did not grow (``E`` at the end at most
``E`` at the start, and at most ``growth^2`` over the mean): "not growing". On a trip the gain returns
to the last such gain and is held (no improvement) for ``fallback_hold`` samples, doubled on each trip
that follows before a gain other than the safe one is certified; a trip while that gain is held withdraws it (the
environment has changed under it); without a gain known to contract the gain is kept and learning
goes on (the data of a growing loop excite it).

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
from ..validation import check_flag, check_range

__all__ = ["GUARD", "REJECTION_REASONS", "GainWorkspace", "new_guard", "gain_workspace", "initial_gain", "improve",
           "improve_held", "watchdog", "fallback", "return_to_safe", "holding", "fallback_settings", "safe_gains", "report",
           "fallback_report"]

GUARD = np.dtype([("rejected", np.int64), ("clipped", np.int64), ("h_not_pd_steps", np.int64),
                  ("first_step", np.int64), ("first_reason", np.int64), ("fell_back", np.int64),
                  ("limit", np.float64), ("last_k", np.int64), ("up", np.int64), ("window", np.int64),
                  ("hold", np.int64), ("strikes", np.int64), ("safe", np.int64), ("trips", np.int64),
                  ("first_trip", np.int64), ("unsafe_trips", np.int64), ("certified", np.int64),
                  ("lnorm", np.float64), ("rise_from", np.float64), ("elong", np.float64), ("lwin", np.float64),
                  ("certified_at", np.int64)],
                 align=True)
"""Per run: rejected and clipped updates, steps with H not positive definite, the first rejection
(step and reason, -1 for none), the watchdog's step (-1 for none) and its limit on ``|eta|``; the
fallback's record: the last step it saw, the growth monitor's rising streak, the steps of the present
certification window, the samples the safe gain is still held, the trips since the last certified
gain, whether a gain is known to contract, the trips (count, first step), those without a safe gain,
the certifications, the log of the smoothed energy, its value before a rise, its mean and its value at
the window's start, and the step of the last certification (-1: none)."""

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
    guard["last_k"] = -1
    guard["first_trip"] = -1
    guard["certified_at"] = -1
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


@njit(**INLINE)
def _growth(rec, e2, settings):
    """The growth monitor on the measured energy ``e2 = |eta(k+1)|^2`` (module docstring): True on a trip."""
    log_growth = np.log(settings.growth)
    prev = rec.lnorm
    rec.lnorm = np.log(0.5 * np.exp(prev) + 0.5 * e2)
    tripped = False
    if rec.lnorm > prev:
        if rec.up == 0:
            rec.rise_from = prev
        rec.up += 1
        rise = rec.lnorm - max(rec.rise_from, rec.elong)
        fast = np.log(e2) - rec.elong > 4.0 * log_growth  # growth^2 in one sample: no noise does that
        if (rec.up >= settings.grow_steps and rise > 2.0 * log_growth) or fast:
            rec.up = 0
            tripped = True
    else:
        rec.up = 0
    if rec.up == 0:  # the reference: the energy's mean outside a rise (a rise is not absorbed), each sample
        c = settings.fallback_mean  # clipped at growth^2 times it (the decay after a trip is no new level)
        mean = np.exp(rec.elong)
        rec.elong = np.log(c * mean + (1.0 - c) * min(e2, mean * settings.growth * settings.growth))
    return tripped


@njit(**INLINE)
def fallback(b, k, eta_next, r, K, Ksafe, settings, guard):
    """The fallback of run b (module docstring) on the measured ``eta(k+1)`` (row ``r``), before the
    critic learns from step k: ``K[b]`` the gain applied at step k, ``Ksafe[b]`` (2, m, l) the gain known
    to contract and the candidate (the gain at the start of the present window). ``settings``: the
    critic's, with ``fallback``, ``growth``, ``grow_steps``, ``fallback_hold`` and ``fallback_mean``.

    Returns 0 (nothing), 1 (a trip: ``K[b]`` is the gain known to contract again) or 2 (a trip without a
    gain known to contract: ``K[b]`` kept). While :func:`holding`, the critic does not improve its gain."""
    if not settings.fallback:
        return 0
    rec = guard[b]
    if rec.hold > 0:
        rec.hold -= 1
    e2 = 0.0
    for i in range(eta_next.shape[1]):
        e2 += eta_next[r, i] * eta_next[r, i]
    e2 = max(e2, 1e-300)
    m, l = K.shape[1], K.shape[2]
    start = rec.last_k < 0
    if start or k - rec.last_k > 1:  # the start or a re-trigger of (46): the monitor restarts on the new eta
        rec.lnorm = np.log(e2)
        rec.elong = rec.lnorm  # the new reference moves eta: the old mean is another level's
        rec.up = 0
        _restart_window(rec, Ksafe, K, b)
        rec.last_k = k
        return 0
    rec.last_k = k
    code = 0
    if _growth(rec, e2, settings):
        rec.trips += 1
        if rec.first_trip < 0:
            rec.first_trip = k
        if rec.hold > 0:  # the safe gain itself grows: the environment changed under it
            rec.safe = 0
        if rec.safe > 0:
            for i in range(m):
                for j in range(l):
                    K[b, i, j] = Ksafe[b, 0, i, j]
            rec.hold = settings.fallback_hold * (1 << min(rec.strikes, 10))  # longer after each failed retry
            rec.strikes += 1
            code = 1
        else:
            rec.unsafe_trips += 1
            rec.hold = 0
            code = 2
        _restart_window(rec, Ksafe, K, b)
        return code
    rec.window += 1
    if rec.window >= settings.grow_steps:  # "not growing" over the window: its first gain contracts
        if rec.lnorm <= rec.lwin and rec.lnorm <= rec.elong + 2.0 * np.log(settings.growth):
            learned = False  # a gain other than the safe one contracts: the retries start afresh
            for i in range(m):
                for j in range(l):
                    learned = learned or Ksafe[b, 1, i, j] != Ksafe[b, 0, i, j]
                    Ksafe[b, 0, i, j] = Ksafe[b, 1, i, j]
            rec.safe = 1
            rec.certified += 1
            rec.certified_at = k
            if learned:
                rec.strikes = 0
        _restart_window(rec, Ksafe, K, b)
    return code


@njit(**INLINE)
def _restart_window(rec, Ksafe, K, b):
    """The certification window restarts on run b's present gain ``K[b]``: its candidate ``Ksafe[b, 1]`` and
    the energy at its start."""
    rec.window = 0
    rec.lwin = rec.lnorm
    for i in range(K.shape[1]):
        for j in range(K.shape[2]):
            Ksafe[b, 1, i, j] = K[b, i, j]


@njit(**JIT)
def return_to_safe(b, K, Ksafe, guard):
    """Run b's gain ``K[b]`` back to the gain known to contract, ``Ksafe[b, 0]``, the certification window
    restarted on it (a critic's own decision to withdraw a gain; the growth monitor's trips do the same)."""
    for i in range(K.shape[1]):
        for j in range(K.shape[2]):
            K[b, i, j] = Ksafe[b, 0, i, j]
    _restart_window(guard[b], Ksafe, K, b)


@njit(**INLINE)
def holding(guard, b):
    """Whether run b's fallback holds its safe gain (the critic does not improve it meanwhile)."""
    return guard[b].hold > 0


def fallback_settings(fallback: bool, growth: float, grow_steps: int, memory: float) -> dict:
    """The fallback's settings for a critic whose memory is ``memory`` samples: the option, the growth
    factor and streak (checked here), the hold ``memory`` samples and the reference mean over five memories."""
    return dict(fallback=check_flag("fallback", fallback), growth=check_range("growth", growth, 1.0 + 1e-9, 1e12),
                grow_steps=check_range("grow_steps", grow_steps, 2, 10 ** 6, True),
                fallback_hold=max(int(memory), 1), fallback_mean=1.0 - 1.0 / (5.0 * memory))


def safe_gains(K0: np.ndarray) -> np.ndarray:
    """The fallback's gains (B, 2, m, l) for the initial gains ``K0`` (B, m, l): none yet known to contract."""
    return np.stack([K0, K0], axis=1).copy()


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


def fallback_report(guard: np.ndarray, b: int) -> dict:
    """Run b's fallback record in the words of ``summary.json`` (a critic with the fallback on adds it)."""
    rec = guard[b]
    return {"fallback_trips": int(rec["trips"]),
            "first_fallback_step": None if rec["first_trip"] < 0 else int(rec["first_trip"]),
            "fallback_trips_without_safe_gain": int(rec["unsafe_trips"]),
            "contracting_gains_certified": int(rec["certified"])}

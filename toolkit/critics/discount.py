"""Discount annealing (Perdomo et al., 2021) for a critic whose loop grows with no gain known to contract.

The Q-function of a gain whose closed loop grows does not exist: its estimated H is indefinite and every
gain step (52) is refused. Policy evaluation (21) then evaluates the gain discounted by
``gamma = exp(-2 g)``, ``g`` the measured growth of ``log |eta|^2`` per step (a mean over ``grow_steps``):
the discounted loop ``sqrt(gamma) (A - B K)`` contracts as fast as the loop grows, its Q-function exists,
``psi = gamma T(K) chi``, and the improved gain is optimal for the discounted problem. ``gamma`` returns
to 1 once the guard's fallback (:func:`toolkit.critics.guard.fallback`) certifies a gain that contracts.

The critic's per-run record holds ``lgrow`` (the growth), ``gamma`` and ``certified_seen`` (the guard's
certifications already seen).
"""

from __future__ import annotations

import math

from numba import njit

from ..engine.config import JIT

__all__ = ["anneal", "discount_to_growth", "discount_map"]


@njit(**JIT)
def discount_to_growth(rec):
    """Discount so that the measured loop contracts: ``gamma = min(gamma, exp(-2 g))``."""
    rec.gamma = min(rec.gamma, math.exp(-2.0 * rec.lgrow))


@njit(**JIT)
def anneal(rec, eta, eta_next, r0, gap, tripped, certified, grow_steps):
    """The growth of ``log |eta|^2`` per step from row ``r0`` of the data (``gap`` steps since the last
    sample: measured only over one), the discount after a fallback trip with no gain known to contract
    (``tripped == 2``) while the loop grows, and ``gamma = 1`` once the guard has certified a gain again
    (``certified`` its count of certifications)."""
    l = eta.shape[1]
    e0 = 1e-300
    e1 = 1e-300
    for i in range(l):
        e0 += eta[r0, i] * eta[r0, i]
        e1 += eta_next[r0, i] * eta_next[r0, i]
    if gap == 1:
        rec.lgrow += (math.log(e1 / e0) - rec.lgrow) / grow_steps  # log of the energy's growth per step
    if tripped == 2 and rec.lgrow > 0.0:  # evaluate K discounted so that the measured loop contracts
        discount_to_growth(rec)
    if certified > rec.certified_seen:  # a gain contracts again: undiscounted (21)
        rec.certified_seen = certified
        rec.gamma = 1.0


@njit(**JIT)
def discount_map(T, gamma):
    """``T(K)`` of (21) scaled in place by ``gamma``: the discounted Q-function's ``psi = gamma T(K) chi``."""
    for i in range(T.shape[0]):
        for j in range(T.shape[1]):
            T[i, j] *= gamma

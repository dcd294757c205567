"""Order statistics of a run's per-step scores: the values of given ranks among the scored steps (the
median and the 95th percentile of :func:`toolkit.engine.score.summarise_one`).

An order statistic is a value, not a computation: every exact selection returns the same number, so the
fast path below changes no figure. :func:`two_ranks` brackets each wanted rank between two values of
a sorted sample (Floyd and Rivest's selection), keeps the values inside the bracket in one pass without
branches, brackets again among those until fewer than :data:`DIRECT` are left, and selects within
those (:func:`select`, Hoare's). Where the brackets miss a rank (an
unlucky sample) or a value is NaN (unordered), it falls back to :func:`select` on all the values, the
selection it replaced. A run's summary (its ten order statistics over 26 000 steps) costs 34 ns per
step on a real run's scores, against 40-58 by the full selection, and 37 against 105 on scores in random
order (``python benchmarks/summary_cost.py``, one thread).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .config import JIT

__all__ = ["select", "two_ranks", "SAMPLE", "SPREAD", "DIRECT"]

SAMPLE = 256
"""Values sampled (evenly spaced in the run) to bracket a rank."""

SPREAD = 24
"""Sample ranks on each side of a wanted rank's place in the sample: the bracket. The rank lies outside
it with a probability of about ``exp(-2 SPREAD^2 / SAMPLE)`` per side for values in random order (a few in a
thousand); then the full selection runs, so this sets the speed only, never the result."""

DIRECT = 4 * SAMPLE
"""Below this many values the full selection runs directly (the sample would cost more than it saves)."""


@njit(**JIT)
def select(v, lo, hi, k):
    """The value of rank k (0-based) among ``v[lo..hi]``, by Hoare's selection (reorders ``v[lo..hi]``
    so that ``v[lo..k-1] <= v[k] <= v[k+1..hi]``)."""
    while hi > lo:
        mid = (lo + hi) // 2
        a, b, c = v[lo], v[mid], v[hi]
        pivot = max(min(a, b), min(max(a, b), c))  # median of three
        i, j = lo, hi
        while i <= j:
            while v[i] < pivot:
                i += 1
            while v[j] > pivot:
                j -= 1
            if i <= j:
                t = v[i]
                v[i] = v[j]
                v[j] = t
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return v[k]
    return v[k]


@njit(**JIT)
def _bracket(sample, n, r):
    """Values ``a <= b`` of the sorted ``sample`` that most likely hold rank r of the n values between
    them (-inf or inf past the sample's ends)."""
    s = sample.shape[0]
    j = (r * s) // n
    a = sample[j - SPREAD] if j - SPREAD >= 0 else -np.inf
    b = sample[j + SPREAD] if j + SPREAD < s else np.inf
    return a, b


@njit(**JIT)
def _narrow(x, n, r, out):
    """One bracketing pass for rank r of ``x[:n]`` (only read): the values inside the bracket into
    ``out``; ``(m, below)`` their count and the count below it, or ``(-1, 0)`` where the bracket missed
    the rank or a value is NaN."""
    sample = np.empty(SAMPLE)
    for i in range(SAMPLE):
        sample[i] = x[(i * n) // SAMPLE]
    sample.sort()
    a, b = _bracket(sample, n, r)
    below, m, ordered = 0, 0, 0
    for k in range(n):  # no branch: every value is written, the count says which stay
        v = x[k]
        lt, gt = v < a, v > b
        inside = (v >= a) & (v <= b)
        out[m] = v
        m += inside
        below += lt
        ordered += lt | inside | gt  # a NaN is none of the three
    if ordered != n or not (below <= r < below + m):
        return -1, 0
    return m, below


@njit(**JIT)
def _bracketed(x, n, r, buf):
    """Rank r of ``x[:n]`` (only read) by brackets narrowed until few values are left: ``(True, value)``,
    or ``(False, NaN)`` where a bracket missed or a value is NaN. ``buf`` (2n,) is the work."""
    src, n_src = x, n
    level = 0
    while n_src >= DIRECT:
        dst = buf[:n] if level % 2 == 0 else buf[n:]
        m, below = _narrow(src, n_src, r, dst)
        if m < 0:
            return False, np.nan
        narrowed = m <= n_src // 2  # ties (a run of equal scores) can keep every value inside
        src, n_src, r = dst, m, r - below
        level += 1
        if not narrowed:
            break
    if level == 0:
        return False, np.nan
    return True, select(src, 0, n_src - 1, r)


@njit(**JIT)
def two_ranks(values, mask, r_low, r_high, scratch):
    """The values of ranks ``r_low <= r_high`` among ``values[mask]`` (NaN, NaN when ``r_low < 0``: no
    values); ``scratch`` the work, (3N,) (shorter, at least (N,): the brackets allocate their own). The
    same numbers as :func:`select` on all of them, faster on long runs (the module's docstring)."""
    if r_low < 0:
        return np.nan, np.nan
    n = 0
    for k in range(values.shape[0]):
        if mask[k]:
            scratch[n] = values[k]
            n += 1
    if n >= DIRECT:
        buf = scratch[n:3 * n] if scratch.shape[0] >= 3 * n else np.empty(2 * n)
        ok, low = _bracketed(scratch, n, r_low, buf)
        ok2, high = _bracketed(scratch, n, r_high, buf) if (ok and r_high > r_low) else (ok, low)
        if ok2:
            return low, high
    low = select(scratch, 0, n - 1, r_low)
    return low, (select(scratch, r_low + 1, n - 1, r_high) if r_high > r_low else low)

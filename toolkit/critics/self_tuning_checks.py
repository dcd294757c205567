"""The self-tuning critic's decisions (:mod:`toolkit.critics.self_tuning` has the critic): the change
test, the relative standard error of its gain K1, and Lemma 2 tested where H is determined (its fallback
is the guard's, :func:`toolkit.critics.guard.fallback`).

* The change test: a one-sided CUSUM (Page 1954) of the standardised log of ``w res^2`` (the log makes the
  heavy-tailed squared residual nearly Gaussian), reference ``k = 1`` (a shift of two standard
  deviations), threshold ``h`` from Siegmund's approximation of the in-control average run length,
  ``ARL0 = (exp(2 k h') - 2 k h' - 1) / (2 k^2)``, ``h' = h + 1.166``, set to ``1 / false_alarm``.
* The standard error of K1: the residual variance ``s2`` (the weighted mean of ``w res^2`` over the
  memory) and the sandwich covariance of the frozen part of (21),
  ``Cov(theta0) = s2 A^-1 (M0 / (1 + lambda)) A^-T`` (``A = M0 - C0 T(K)'``, the ``1/(1 + lambda)`` the
  ratio of ``sum lambda^2i`` to ``sum lambda^i``), give by the delta method
  ``dK = H_ff^-1 (dH_f_eta - dH_ff K)`` of (52) the standard error of every entry of K1; its norm over
  ``|K1|`` is ``se_rel``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..engine.config import JIT
from ..engine.linalg import is_pd, solve
from .drift_detector import record_change
from .guard import return_to_safe

__all__ = ["LOG_FLOOR", "H_TESTS", "cusum_step", "change_test", "relative_gain_error", "regulator_definite",
           "excited_basis", "excited_definite", "refuse_gain", "average_run_length", "cusum_threshold", "withdraw_gain"]

H_TESTS = ("full", "inputs", "regulator", "excited", "regulator-excited")
"""What the gain step (52) requires positive definite (``h_test``, an index of this tuple): ``full`` all
of H (Lemma 2, the guard's test), ``inputs`` only H_ff (the guard's test of (52) alone), ``regulator``
the block of ``[x; f]`` (Lemma 2 on the invariant subspace p = 0,
:func:`toolkit.critics.self_tuning_checks.regulator_definite`), ``excited`` H on the span of the samples
``z`` (Lemma 2 where the data determine H, :func:`toolkit.critics.self_tuning_checks.excited_definite`),
``regulator-excited`` both of the last two."""
H_FULL, H_INPUTS, H_REGULATOR, H_EXCITED, H_BOTH = 0, 1, 2, 3, 4

LOG_FLOOR = 1e-300
"""Added to ``w res^2`` before its log: a residual that is exactly zero stays finite."""


@njit(**JIT)
def cusum_step(rec, rn2, se):
    """One sample ``rn2 = w res^2`` of the change test on run ``rec``: the standardised log residual
    ``y`` against its running mean and variance (forgetting ``cd_forgetting``), the one-sided CUSUM
    ``S = max(0, S + y - k)``; True (and S restarts) when ``S > h`` after the warm-up."""
    x = math.log(rn2 + LOG_FLOOR)
    fired = False
    if rec.cd_n == 0:
        rec.lmean = x
        rec.lvar = 0.0
    else:
        dev = x - rec.lmean
        if rec.cd_n >= se.cd_warm and rec.lvar > 0.0:
            y = dev / math.sqrt(rec.lvar)
            rec.cusum = max(0.0, rec.cusum + y - se.cd_reference)
            fired = rec.cusum > se.cd_threshold
        if fired:
            rec.cusum = 0.0
        else:
            c = se.cd_forgetting if rec.cd_n >= se.cd_warm else 1.0 - 1.0 / (rec.cd_n + 1.0)  # warm-up: plain mean
            rec.lmean += (1.0 - c) * dev
            rec.lvar = c * (rec.lvar + (1.0 - c) * dev * dev)
    rec.cd_n += 1
    return fired


@njit(**JIT)
def change_test(rec, rn2, k, se):
    """The change test at step k on run ``rec``: :func:`cusum_step` on ``rn2`` once ``cd_skip`` samples
    have passed since a re-trigger of (46), an alarm counted only after ``cd_warm`` samples since the start
    or the last change. On an alarm (True) the alarm is recorded, the test restarts and the exploration
    returns to its budget; the caller resets the estimator."""
    changed = False
    if rec.after_retrigger >= se.cd_skip:
        changed = cusum_step(rec, rn2, se) and rec.since >= se.cd_warm
    rec.after_retrigger += 1
    if changed:
        record_change(rec, k)
        rec.cd_n = 0
        rec.cusum = 0.0
        rec.explore = se.explore_max
    return changed


@njit(**JIT)
def relative_gain_error(b, theta, mom, cmom, K, n, l, lam, s2, ws):
    """The standard error of K1 over ``|K1|`` from the sandwich covariance of the frozen part of (21)
    and the delta method of (52) (module docstring); inf when it cannot be formed."""
    rows, cols, T = ws.rows, ws.cols, ws.T
    p = rows.shape[0]
    r = T.shape[1]
    m = K.shape[1]
    A, Y, Z = ws.A1, ws.Y, ws.Z
    for a in range(p):
        for i in range(p):
            s = mom[0, a, i]
            for j in range(r):
                s -= cmom[0, a, j] * T[i, j]  # (21) A = M0 - C0 T(K)'
            A[a, i] = s
            Y[a, i] = mom[0, a, i] / (1.0 + lam)
    if not solve(A, Y, Y, ws.Ms):  # A^-1 M0 / (1 + lambda)
        return np.inf
    for a in range(p):
        for i in range(p):
            Z[a, i] = Y[i, a]
    if not solve(A, Z, Z, ws.Ms):  # A^-1 (A^-1 M0)' = A^-1 M0 A^-T (M0 symmetric)
        return np.inf
    H = ws.H
    for i in range(p):
        v = theta[i]
        if rows[i] == cols[i]:
            H[rows[i], rows[i]] = v
        else:
            H[rows[i], cols[i]] = 0.5 * v
            H[cols[i], rows[i]] = 0.5 * v
    Hinv = ws.Hinv
    if m == 1:
        if not H[l, l] > 0.0:
            return np.inf
        Hinv[0, 0] = 1.0 / H[l, l]
    else:
        for i in range(m):
            for j in range(m):
                Hinv[i, j] = H[l + i, l + j]
        eye = np.eye(m)
        if not solve(Hinv.copy(), eye, Hinv, np.empty((m, 2 * m))):
            return np.inf
    G = ws.G
    G[:] = 0.0
    for a in range(p):  # dK/dtheta_a = H_ff^-1 (dH_f_eta - dH_ff K), (52)
        i, j = rows[a], cols[a]
        if j < l:
            continue
        for u in range(m):
            for v in range(l):
                g = 0.0
                if i < l:  # an H_f_eta entry: H[j, i] = theta_a / 2
                    g += Hinv[u, j - l] * (0.5 if v == i else 0.0)
                else:  # an H_ff entry
                    fi, fj = i - l, j - l
                    if fi == fj:
                        g -= Hinv[u, fi] * K[b, fi, v]
                    else:
                        g -= 0.5 * (Hinv[u, fi] * K[b, fj, v] + Hinv[u, fj] * K[b, fi, v])
                G[a, u, v] = g
    var = 0.0
    norm = 0.0
    for u in range(m):
        for v in range(n):
            norm += K[b, u, v] * K[b, u, v]
            s = 0.0
            for a in range(p):
                if G[a, u, v] == 0.0:
                    continue
                for c in range(p):
                    s += G[a, u, v] * Z[a, c] * G[c, u, v]
            var += max(s, 0.0)
    return math.sqrt(s2 * var) / max(math.sqrt(norm), 1e-12)

@njit(**JIT)
def regulator_definite(H, l, n, Hs, Ls):
    """Lemma 2 on the invariant subspace ``p = 0``: the block of ``z = [x; 0; f]`` of H positive definite.

    The subspace ``p = 0`` is invariant under (47) (``A = diag(Ae, U)``, ``B = [Be; 0]``), so the
    Q-function restricted to it is the Q-function of the regulation of x alone, whose H (the ``[x; f]``
    rows and columns of (14)) is positive definite by Lemma 2 of that problem. The closed loop's
    eigenvalues are those of ``Ae - Be K1`` and of ``U``: K1, the gain of that block, decides stability,
    and the ``p`` rows (estimated only while the decaying reference excites them) do not enter it.
    ``Hs``, ``Ls`` (d, d) are workspaces."""
    m = H.shape[0] - l
    k = n + m
    for i in range(k):
        ii = i if i < n else l + i - n
        for j in range(k):
            Hs[i, j] = H[ii, j if j < n else l + j - n]  # the [x; f] rows and columns of (14)
    return is_pd(Hs[:k, :k], 0.0, Ls)


@njit(**JIT)
def excited_basis(zmom, tol, U):
    """The directions of z the window's samples excite: the eigenvectors of ``zmom = sum lambda^i w z z'``
    (d, d) whose eigenvalues exceed ``tol`` times the largest, into the first columns of ``U`` (d, d).
    Returns their number."""
    d = zmom.shape[0]
    ev, V = np.linalg.eigh(zmom)
    floor = tol * ev[d - 1]
    k = 0
    for c in range(d):
        if ev[c] > floor:
            for i in range(d):
                U[i, k] = V[i, c]
            k += 1
    return k


@njit(**JIT)
def excited_definite(H, U, k, Hs, Ls):
    """Lemma 2 where the data determine H: ``U' H U`` positive definite for the k excited directions
    ``U[:, :k]`` (:func:`toolkit.critics.self_tuning_checks.excited_basis`); along a direction z never
    takes, ``z' H z`` is the prior's and the regularisation's, not the data's."""
    d = H.shape[0]
    for a in range(k):
        for c in range(k):
            s = 0.0
            for i in range(d):
                for j in range(d):
                    s += U[i, a] * H[i, j] * U[j, c]
            Hs[a, c] = s  # U' H U
    return is_pd(Hs[:k, :k], 0.0, Ls)


@njit(**JIT)
def refuse_gain(guard, b, k):
    """Run b's gain step at step k refused for H not positive definite where it is determined, in the
    guard's record (:data:`toolkit.critics.guard.GUARD`) as the guard records its own refusals."""
    rec = guard[b]
    rec.rejected += 1
    rec.h_not_pd_steps += 1
    if rec.first_step < 0:
        rec.first_step = k
        rec.first_reason = 1  # H not positive definite (Lemma 2)


def average_run_length(h: float, k: float) -> float:
    """Siegmund's approximation of the in-control average run length of a one-sided CUSUM of unit-variance
    Gaussian samples with reference ``k`` and threshold ``h``."""
    hp = h + 1.166
    return (math.exp(2 * k * hp) - 2 * k * hp - 1) / (2 * k * k)

def cusum_threshold(false_alarm: float, k: float = 0.5) -> float:
    """The threshold h whose in-control average run length is ``1 / false_alarm`` (bisection of
    :func:`average_run_length`)."""
    target = 1.0 / false_alarm
    lo, hi = 0.0, 200.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if average_run_length(mid, k) < target else (lo, mid)
    return 0.5 * (lo + hi)


@njit(**JIT)
def withdraw_gain(rec, guard, b, k, K, Ksafe, hold):
    """Run b's gain withdrawn at step k when ``h_test`` has refused ``hold`` (a memory of) gain steps in a row
    (``rec.refused_streak``) under a gain other than the guard's gain known to contract, ``Ksafe[b, 0]``, and
    that gain was certified within five memories (the growth monitor's horizon): the guard returns to it
    (:func:`toolkit.critics.guard.return_to_safe`). A loop that diverges by a percent a step is too slow for
    the growth monitor, and a refused estimate cannot correct its gain. Returns whether the gain was
    withdrawn."""
    if rec.refused_streak < hold or guard[b].safe <= 0 or k - guard[b].certified_at > 5 * hold:
        return False
    differs = False
    for i in range(K.shape[1]):
        for j in range(K.shape[2]):
            if K[b, i, j] != Ksafe[b, 0, i, j]:
                differs = True
    if not differs:  # the gain is the certified one: nothing to withdraw
        return False
    return_to_safe(b, K, Ksafe, guard)
    rec.withdrawn += 1
    rec.refused_streak = 0
    return True

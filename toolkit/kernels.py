"""Compiled kernels (Numba) for the hot loop.

The equations are written once, as functions of *one* run (``*_one``): the closed loop (50)/(1)/(51),
the watchdog, the LSTD-Q critic, the paper's critic (38)-(42) and (52), and the score of a gain
against the ground truth. Two drivers call them: the per-step batch kernels (``closed_loop_step``,
``lstdq_observe``, ``paper_observe``; one call per step for a batch, used by :func:`toolkit.simulate.simulate`
and the robot loop) and the fused ensemble kernel :func:`ensemble_run` (all steps of a batch in one
call, the batch split across threads, used by :mod:`toolkit.ensemble`). The tests check each kernel
against the NumPy modules (``critics/basis.py``, ``critics/ewrls.py``, ``stability.py``) and the two
drivers against each other.

Small dense solves are written out (Gaussian elimination with partial pivoting, Cholesky tests of
definiteness) into caller-owned workspaces, because a LAPACK call or an allocation costs more than
the arithmetic at these sizes. Every kernel uses NumPy's error model: a division by zero gives
``inf``/``nan`` as in NumPy (and skips Python's per-division zero check) instead of raising.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["all_finite", "solve_small", "is_pd_shifted", "closed_loop_step", "lstdq_observe",
           "paper_observe", "score_gains", "tracking_cost", "ensemble_run", "critic_settings",
           "summarise_rows", "FIXED", "LSTDQ", "PAPER", "REJECTED", "CLIPPED", "H_NOT_PD_STEPS", "FIRST_STEP", "FIRST_REASON", "FELL_BACK"]

# reasons a learned gain is rejected (indices into critics.base.REJECTION_REASONS)
H_NOT_PD, HFF_NOT_PD, GAIN_NOT_FINITE, GAIN_TOO_LARGE = 1, 2, 3, 4

# the kinds of method the fused ensemble kernel runs
FIXED, LSTDQ, PAPER = 0, 1, 2

# columns of a guard's counters (B, 6), int64 (critics.base.GainGuard)
REJECTED, CLIPPED, H_NOT_PD_STEPS, FIRST_STEP, FIRST_REASON, FELL_BACK = 0, 1, 2, 3, 4, 5

# entries of a critic's settings, float64 (critic_settings)
S_LAM, S_REG, S_RHO0, S_RHO1, S_GAIN_LIMIT, S_MAX_STEP, S_REQUIRE_PD, S_WATCHDOG = range(8)


def critic_settings(forgetting: float, gain_limit: float, max_gain_step: float, require_h_pd: bool,
                    watchdog_factor: float, reg: float = 0.0, rho0: float = 1.0, rho1: float = 0.0) -> np.ndarray:
    """A critic's scalar settings as the float array the kernels take (one argument instead of eight:
    CPython passes a call of more than 30 arguments as ``*args``, which Numba cannot inline)."""
    out = np.zeros(8)
    out[S_LAM], out[S_REG], out[S_RHO0], out[S_RHO1] = forgetting, reg, rho0, rho1
    out[S_GAIN_LIMIT], out[S_MAX_STEP], out[S_REQUIRE_PD], out[S_WATCHDOG] = (gain_limit, max_gain_step,
                                                                              float(require_h_pd), watchdog_factor)
    return out


@njit(cache=True, error_model="numpy")
def _finite(a):
    for v in a.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True, error_model="numpy")
def all_finite(a, b, c, d):
    """True when every entry of the four arrays is finite (the measurement check of every learning step)."""
    return _finite(a) and _finite(b) and _finite(c) and _finite(d)


@njit(cache=True, error_model="numpy")
def _solve(A, Bm, X, M):
    """``solve_small`` with the workspace ``M`` (p, p + r) given."""
    p = A.shape[0]
    r = Bm.shape[1]
    for i in range(p):
        for j in range(p):
            M[i, j] = A[i, j]
        for j in range(r):
            M[i, p + j] = Bm[i, j]
    for c in range(p):
        piv = c
        best = abs(M[c, c])
        for i in range(c + 1, p):
            v = abs(M[i, c])
            if v > best:
                best, piv = v, i
        if not (best > 0.0) or not np.isfinite(best):
            return False
        if piv != c:
            for j in range(c, p + r):
                t = M[c, j]
                M[c, j] = M[piv, j]
                M[piv, j] = t
        inv = 1.0 / M[c, c]
        for i in range(c + 1, p):
            fct = M[i, c] * inv
            if fct != 0.0:
                for j in range(c, p + r):
                    M[i, j] -= fct * M[c, j]
    for j in range(r):
        for i in range(p - 1, -1, -1):
            s = M[i, p + j]
            for t in range(i + 1, p):
                s -= M[i, t] * X[t, j]
            X[i, j] = s / M[i, i]
    return True


@njit(cache=True, error_model="numpy")
def solve_small(A, Bm, X):
    """Solve ``A X = Bm`` for X (p x r) by Gaussian elimination with partial pivoting; A, Bm untouched.

    Returns False (X undefined) when a pivot is zero or not finite.
    """
    return _solve(A, Bm, X, np.empty((A.shape[0], A.shape[0] + Bm.shape[1])))


@njit(cache=True, error_model="numpy")
def _is_pd(M, shift, L):
    """``is_pd_shifted`` with the workspace ``L`` (p, p) given (only its lower triangle is written and read)."""
    p = M.shape[0]
    for j in range(p):
        s = M[j, j] - shift
        for t in range(j):
            s -= L[j, t] * L[j, t]
        if not (s > 0.0):
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, p):
            s = M[i, j]
            for t in range(j):
                s -= L[i, t] * L[j, t]
            L[i, j] = s / L[j, j]
    return True


@njit(cache=True, error_model="numpy")
def is_pd_shifted(M, shift):
    """Whether ``M - shift I`` (symmetric) is positive definite, by attempting a Cholesky factorisation."""
    return _is_pd(M, shift, np.zeros(M.shape))


# ---------------------------------------------------------------------------------------------------
# one run: the closed loop, the guard, the critics, the score
#
# These functions index their arrays (``x[r, i]``, ``K[b, i, j]``) instead of taking views (``x[r]``):
# a view is a new reference, and its reference counting costs more than the arithmetic at these sizes.
# Workspaces are passed one array at a time for the same reason.


@njit(cache=True, error_model="numpy", inline="always")
def _loop_one(x, xr, P, UP, pk, K, kk, E, er, Ae, Be, ak, S, R, eta, f, eta_next, r):
    """One step of (50) and (1) for one run; returns the utility (51).

    ``eta = [x; p]`` (45), ``f = -K eta + e`` (50)/(43), ``x+ = Ae x + Be f`` (1),
    ``eta+ = [x+; U p]`` (48), ``g = eta' S eta + f' R f`` (51). The run's state is row ``xr`` of ``x``,
    ``p(k)`` and ``U p(k)`` rows ``pk`` of ``P`` and ``UP``, its gain ``K[kk]``, its noise row ``er`` of
    ``E``, the environment ``Ae[ak]``, ``Be[ak]``; it writes row ``r`` of ``eta``, ``f``, ``eta_next``.
    """
    n = x.shape[1]
    q = P.shape[1]
    m = E.shape[1]
    l = n + q
    for i in range(n):
        eta[r, i] = x[xr, i]
    for i in range(q):
        eta[r, n + i] = P[pk, i]
    for i in range(m):
        s = E[er, i]
        for j in range(l):
            s -= K[kk, i, j] * eta[r, j]
        f[r, i] = s
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += Ae[ak, i, j] * x[xr, j]
        for j in range(m):
            s += Be[ak, i, j] * f[r, j]
        eta_next[r, i] = s
    for i in range(q):
        eta_next[r, n + i] = UP[pk, i]
    s = 0.0
    for i in range(l):
        for j in range(l):
            s += eta[r, i] * S[i, j] * eta[r, j]
    for i in range(m):
        for j in range(m):
            s += f[r, i] * R[i, j] * f[r, j]
    return s


@njit(cache=True, error_model="numpy", inline="always")
def _cost_one(x, xr, xd, k, f, r, S1, R1):
    """The summand of (44): ``(x - xd)' S1 (x - xd) + f' R1 f`` for row ``xr`` of x, ``xd[k]``, row ``r`` of f."""
    n = x.shape[1]
    m = f.shape[1]
    s = 0.0
    for i in range(n):
        for j in range(n):
            s += (x[xr, i] - xd[k, i]) * S1[i, j] * (x[xr, j] - xd[k, j])
    for i in range(m):
        for j in range(m):
            s += f[r, i] * R1[i, j] * f[r, j]
    return s


@njit(cache=True, error_model="numpy")
def closed_loop_step(k, x, P, UP, K, e_k, Ae, Be, S, R, X, F, Ks, eta, f, eta_next, g):
    """One step of (50) and (1) for every run b of the batch (:func:`_loop_one`); writes step k of the
    trace arrays. ``P``, ``UP`` (N, q), ``Ae``, ``Be`` (N, ...) are indexed at k; ``K`` may have batch size 1."""
    B, n = x.shape
    m = e_k.shape[1]
    l = eta.shape[1]
    for b in range(B):
        kb = b if K.shape[0] > 1 else 0
        g[b] = _loop_one(x, b, P, UP, k, K, kb, e_k, b, Ae, Be, k, S, R, eta, f, eta_next, b)
        for i in range(n):
            X[k, b, i] = x[b, i]
        for i in range(m):
            F[k, b, i] = f[b, i]
            for j in range(l):
                Ks[k, b, i, j] = K[kb, i, j]


@njit(cache=True, error_model="numpy")
def tracking_cost(x, xd, f, S1, R1):
    """(44) ``sum_k (x - xd)' S1 (x - xd) + f' R1 f`` per run; ``x`` (N, B, n), ``xd`` (N, n), ``f`` (N, B, m)."""
    N, B, n = x.shape
    x2 = x.reshape(N * B, n)
    f2 = f.reshape(N * B, f.shape[2])
    out = np.zeros(B)
    for b in range(B):
        s = 0.0
        for k in range(N):
            s += _cost_one(x2, k * B + b, xd, k, f2, k * B + b, S1, R1)
        out[b] = s
    return out


@njit(cache=True, error_model="numpy", inline="always")
def _h_from_theta(theta, b, rows, cols, H):
    for i in range(rows.shape[0]):
        r, c = rows[i], cols[i]
        if r == c:
            H[r, r] = theta[b, i]
        else:
            H[r, c] = 0.5 * theta[b, i]
            H[c, r] = 0.5 * theta[b, i]


@njit(cache=True, error_model="numpy")
def _gain_workspace(l, m):
    """``L``, ``Hff``, ``Hfx`` (which receives the new gain) and ``Msolve`` of :func:`_improve`."""
    d = l + m
    return np.empty((d, d)), np.empty((m, m)), np.empty((m, l)), np.empty((m, m + l))


@njit(cache=True, error_model="numpy", inline="always")
def _improve(b, k, H, l, K, gain_limit, max_gain_step, require_h_pd, counters, L, Hff, Hfx, Msolve):
    """Policy improvement (22)/(52) ``K = H_ff^{-1} H_f_eta`` for run b, kept only where it is safe.

    The checks of :class:`toolkit.critics.base.GainGuard`: H positive definite (Lemma 2), H_ff
    positive definite, a finite gain with norm <= gain_limit; otherwise K[b] stays. An accepted
    gain moves K[b] towards it by at most ``max_gain_step * max(|K|, 1)`` (counted in ``clipped``).
    The workspace is :func:`_gain_workspace`'s (``Msolve`` may be larger).
    """
    d = H.shape[0]
    m = d - l
    reason = 0
    if not _is_pd(H, 0.0, L):
        counters[b, H_NOT_PD_STEPS] += 1
        if require_h_pd:
            reason = H_NOT_PD
    for i in range(m):
        for j in range(m):
            Hff[i, j] = H[l + i, l + j]
        for j in range(l):
            Hfx[i, j] = H[l + i, j]
    if reason == 0 and not _is_pd(Hff, 0.0, L):
        reason = HFF_NOT_PD
    if reason == 0:
        if not _solve(Hff, Hfx, Hfx, Msolve):  # K_new into Hfx (_solve reads its right side before writing X)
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
            for j in range(l):
                dk = K_new[i, j] - K[b, i, j]
                step += dk * dk
                old += K[b, i, j] * K[b, i, j]
        if not np.isfinite(norm):
            reason = GAIN_NOT_FINITE
        elif norm > gain_limit:
            reason = GAIN_TOO_LARGE

    if reason != 0:
        counters[b, REJECTED] += 1
        if counters[b, FIRST_STEP] < 0:
            counters[b, FIRST_STEP] = k
            counters[b, FIRST_REASON] = reason
        return
    radius = max_gain_step * max(np.sqrt(old), 1.0)
    alpha = 1.0
    if np.sqrt(step) > radius:
        alpha = radius / np.sqrt(step)
        counters[b, CLIPPED] += 1
    for i in range(m):
        for j in range(l):
            K[b, i, j] += alpha * (K_new[i, j] - K[b, i, j])


@njit(cache=True, error_model="numpy", inline="always")
def _watchdog_one(b, k, eta, r, eta_next, K, K0, watchdog_factor, limit, counters):
    """The safe policy: once ``|eta(k+1)|`` exceeds ``watchdog_factor * |eta(0)|`` (max norms), run b
    (whose ``eta`` and ``eta_next`` are row ``r``) stops learning and applies the initial policy ``K0``
    (``v0`` of Algorithm 1, stabilising by assumption) for the rest of the run. Returns True when
    run b is (now) in that state."""
    if counters[b, FELL_BACK] >= 0:
        return True
    if limit[b] <= 0.0:
        scale = 0.0
        for i in range(eta.shape[1]):
            scale = max(scale, abs(eta[r, i]))
        limit[b] = watchdog_factor * max(scale, 1e-12)
    big = 0.0
    for i in range(eta_next.shape[1]):
        v = abs(eta_next[r, i])
        if not np.isfinite(v):
            big = np.inf
            break
        big = max(big, v)
    if big > limit[b]:
        counters[b, FELL_BACK] = k
        for i in range(K.shape[1]):
            for j in range(K.shape[2]):
                K[b, i, j] = K0[b, i, j]
        return True
    return False


@njit(cache=True, error_model="numpy")
def _lstdq_workspace(l, m):
    """``z``, ``phi``, ``lhs``, ``rhs`` (which receives the solution), ``M``, ``H``, ``Msolve`` (also the
    gain's), ``T`` of :func:`_lstdq_one`."""
    d = l + m
    p = d * (d + 1) // 2
    r = l * (l + 1) // 2
    return (np.empty(d), np.empty(p), np.empty((p, p)), np.empty((p, 1)), np.zeros((d, l)), np.empty((d, d)),
            np.empty((p, p + l)), np.empty((p, r)))


@njit(cache=True, error_model="numpy")
def _lstdq_one(b, r0, k, eta, f, g, eta_next, stats, theta, K, settings, rows, cols, counters, K0, limit,
               z, phi, lhs, rhs, M, H, Msolve, T, L, Hff, Hfx):
    """One step of the exponentially weighted LSTD-Q critic for run b, whose data are row ``r0`` of
    ``eta``, ``f``, ``eta_next`` (see ``critics/lstdq.py``).

    ``stats[b] = sum_i lam^(k-i) phi_i [phi_i', chi_i', g_i]`` with ``chi_i`` the r = l(l+1)/2 distinct
    monomials ``eta_c eta_e`` (c <= e) of ``eta(i+1)``; then policy evaluation
    ``(sum phi (phi - T(K) chi)' + mu I) theta = sum phi g + mu theta_prev``, where
    ``psi = phi([eta+; -K eta+]) = T(K) chi``, and policy improvement (52).
    """
    if _watchdog_one(b, k, eta, r0, eta_next, K, K0, settings[S_WATCHDOG], limit, counters):
        return
    lam, reg = settings[S_LAM], settings[S_REG]
    l = eta.shape[1]
    m = f.shape[1]
    p = rows.shape[0]
    r = T.shape[1]
    for i in range(l):
        z[i] = eta[r0, i]
    for i in range(m):
        z[l + i] = f[r0, i]
    for i in range(p):
        phi[i] = z[rows[i]] * z[cols[i]]  # (38)
    for a in range(p):
        pa = phi[a]
        for j in range(p + r + 1):
            stats[b, a, j] *= lam  # (39) exponential weighting
        for j in range(p):
            stats[b, a, j] += pa * phi[j]
        j = p
        for c in range(l):
            for e in range(c, l):
                stats[b, a, j] += pa * (eta_next[r0, c] * eta_next[r0, e])
                j += 1
        stats[b, a, p + r] += pa * g
    # M = [I; -K]: the next state-action under the policy being evaluated, z(k+1) = M eta(k+1)
    for i in range(l):
        for j in range(l):
            M[i, j] = 1.0 if i == j else 0.0
    for i in range(m):
        for j in range(l):
            M[l + i, j] = -K[b, i, j]
    for i in range(p):  # T(K): phi_i(M eta) = sum_(c<=e) T[i, ce] eta_c eta_e
        ri, ci = rows[i], cols[i]
        j = 0
        for c in range(l):
            T[i, j] = M[ri, c] * M[ci, c]
            j += 1
            for e in range(c + 1, l):
                T[i, j] = M[ri, c] * M[ci, e] + M[ri, e] * M[ci, c]
                j += 1
    trace = 0.0
    for a in range(p):
        trace += stats[b, a, a]
    mu = reg * trace / p + 1e-300
    for a in range(p):
        for i in range(p):
            s = stats[b, a, i]
            for j in range(r):
                s -= stats[b, a, p + j] * T[i, j]
            lhs[a, i] = s
        lhs[a, a] += mu
        rhs[a, 0] = stats[b, a, p + r] + mu * theta[b, a]
    if _solve(lhs, rhs, rhs, Msolve):  # policy evaluation (21) in closed form
        for a in range(p):
            theta[b, a] = rhs[a, 0]
    _h_from_theta(theta, b, rows, cols, H)
    _improve(b, k, H, l, K, settings[S_GAIN_LIMIT], settings[S_MAX_STEP], settings[S_REQUIRE_PD] != 0.0, counters,
             L, Hff, Hfx, Msolve)


@njit(cache=True, error_model="numpy")
def lstdq_observe(k, eta, f, g, eta_next, stats, theta, K, settings, rows, cols, counters, K0, limit):
    """One step of the LSTD-Q critic (:func:`_lstdq_one`) for every run of the batch."""
    B, l = eta.shape
    m = f.shape[1]
    z, phi, lhs, rhs, M, H, Msolve, T = _lstdq_workspace(l, m)
    L, Hff, Hfx, _ = _gain_workspace(l, m)
    for b in range(B):
        _lstdq_one(b, b, k, eta, f, g[b], eta_next, stats, theta, K, settings, rows, cols, counters, K0, limit,
                   z, phi, lhs, rhs, M, H, Msolve, T, L, Hff, Hfx)


@njit(cache=True, error_model="numpy")
def _paper_workspace(l, m):
    """``z``, ``zn``, ``phi``, ``Wphi``, ``H``, ``Wb``, ``Lw`` of :func:`_paper_one`."""
    d = l + m
    p = d * (d + 1) // 2
    return np.empty(d), np.empty(d), np.empty(p), np.empty(p), np.empty((d, d)), np.empty((p, p)), np.empty((p, p))


@njit(cache=True, error_model="numpy")
def _paper_one(b, r0, k, eta, f, g, eta_next, theta, W, K, settings, rows, cols, resets, info_bound, counters, K0,
               limit, z, zn, phi, Wphi, H, Wb, Lw, L, Hff, Hfx, Msolve):
    """One step of the paper's critic (Algorithm 1 by EWRLS, (38)-(42), then (52)) for run b, whose
    data are row ``r0`` of ``eta``, ``f``, ``eta_next``.

    The test of (42), ``sigma_min(W) <= rho1``, is exact (a Cholesky factorisation of ``W - rho1 I``,
    O(p^3)) but only run when it can fire: (41) is ``W^-1 <- lam W^-1 + phi phi'``, so by Weyl's
    inequality ``sigma_max(W^-1) <= info_bound[b]``, updated as ``lam * bound + |phi|^2`` (and ``1/rho0``
    after a reset); while ``info_bound[b] < 1/rho1``, ``sigma_min(W) > rho1`` for certain and the
    factorisation is skipped, so that a step costs O(p^2) as the covariance update does.
    """
    if _watchdog_one(b, k, eta, r0, eta_next, K, K0, settings[S_WATCHDOG], limit, counters):
        return
    lam, rho0, rho1 = settings[S_LAM], settings[S_RHO0], settings[S_RHO1]
    l = eta.shape[1]
    m = f.shape[1]
    p = rows.shape[0]
    for i in range(l):
        z[i] = eta[r0, i]
        zn[i] = eta_next[r0, i]
    for i in range(m):
        z[l + i] = f[r0, i]
        s = 0.0
        for j in range(l):
            s -= K[b, i, j] * eta_next[r0, j]
        zn[l + i] = s  # v_j(xi(k+1)) of (21)
    target = g
    pred = 0.0
    for i in range(p):
        phi[i] = z[rows[i]] * z[cols[i]]  # (38)
        target += theta[b, i] * zn[rows[i]] * zn[cols[i]]  # d(k) of (39)
        pred += theta[b, i] * phi[i]
    denom = lam
    for i in range(p):
        s = 0.0
        for j in range(p):
            s += W[b, i, j] * phi[j]
        Wphi[i] = s
        denom += phi[i] * s
    resid = target - pred
    phi2 = 0.0
    for i in range(p):
        theta[b, i] += Wphi[i] / denom * resid  # (40)
        phi2 += phi[i] * phi[i]
    info_bound[b] = lam * info_bound[b] + phi2  # >= sigma_max(W^-1) after (41)
    for i in range(p):
        for j in range(i, p):
            w = (W[b, i, j] - Wphi[i] * Wphi[j] / denom) / lam  # (41)
            W[b, i, j] = w
            W[b, j, i] = w
            Wb[i, j] = w
            Wb[j, i] = w
    if info_bound[b] * rho1 >= 1.0 and not _is_pd(Wb, rho1, Lw):  # (42): sigma_min(W) <= rho1
        for i in range(p):
            for j in range(p):
                W[b, i, j] = rho0 if i == j else 0.0
        resets[b] += 1
        info_bound[b] = 1.0 / rho0
    _h_from_theta(theta, b, rows, cols, H)
    _improve(b, k, H, l, K, settings[S_GAIN_LIMIT], settings[S_MAX_STEP], settings[S_REQUIRE_PD] != 0.0, counters,
             L, Hff, Hfx, Msolve)


@njit(cache=True, error_model="numpy")
def paper_observe(k, eta, f, g, eta_next, theta, W, K, settings, rows, cols, resets, info_bound, counters, K0, limit):
    """One step of the paper's critic (:func:`_paper_one`) for every run of the batch."""
    B, l = eta.shape
    m = f.shape[1]
    z, zn, phi, Wphi, H, Wb, Lw = _paper_workspace(l, m)
    L, Hff, Hfx, Msolve = _gain_workspace(l, m)
    for b in range(B):
        _paper_one(b, b, k, eta, f, g[b], eta_next, theta, W, K, settings, rows, cols, resets, info_bound, counters,
                   K0, limit, z, zn, phi, Wphi, H, Wb, Lw, L, Hff, Hfx, Msolve)


@njit(cache=True, error_model="numpy")
def _score_workspace(n, q, m):
    """The workspace of :func:`_score_one`, in its argument order."""
    l = n + q
    nn, nq, qq = n * n, n * q, q * q
    big = max(nn, nq, qq)
    return (np.empty((n, n)), np.empty((n, q)), np.empty((l, l)), np.empty((nn, nn)), np.empty((nn, 2)),
            np.empty((nq, nq)), np.empty((nq, 1)), np.empty((qq, qq)), np.empty((qq, 1)), np.empty((big, big + 2)),
            np.empty((n, n)), np.empty((n, n)), np.empty((n, q)), np.empty((q, q)))


@njit(cache=True, error_model="numpy", inline="always")
def _stein_lhs(Ml, Mr, lhs):
    """The Kronecker form of ``X - Ml' X Mr`` (X of shape (r, s), row-major ``vec``): (r s, r s)."""
    r, s = Ml.shape[0], Mr.shape[0]
    for i in range(r):
        for j in range(s):
            row = i * s + j
            for a in range(r):
                for c in range(s):
                    lhs[row, a * s + c] = (1.0 if (a == i and c == j) else 0.0) - Ml[a, i] * Mr[c, j]


@njit(cache=True, error_model="numpy")
def _score_one(K, kk, K_opt, k, Ae, Be, U, u_stable, S, R, frozen_cost,
               F, C, Q, lhs1, sol1, lhs2, sol2, lhs3, sol3, Msolve, PI, L, T12, T22):
    """The gain ``K[kk]`` (m, l) of one run at step k against the ground truth of that step.

    Returns ``(|K1 - K1*| / |K1*|, |K2 - K2*| / |K2*|, J(K) / J(K_dare) - 1)``: the relative errors of
    the x and p parts against the time-varying optimum (9) ``K_opt[k]`` and the frozen-time
    suboptimality, where ``J(K) = trace(P_K)``, ``P_K = Q + Acl' P_K Acl``, ``Q = S + K'RK`` (as
    :func:`toolkit.stability.gain_cost`).

    The augmented closed loop (47) is block upper triangular, ``Acl = [[F, C], [0, U]]`` with
    ``F = Ae - Be K1``, ``C = -Be K2``, so the Lyapunov equation splits into three Stein equations
    solved in turn (sizes n^2, nq, q^2 instead of (n+q)^2):
    ``P11 = Q11 + F' P11 F``; ``P12 - F' P12 U = Q12 + F' P11 C``;
    ``P22 - U' P22 U = Q22 + C' P11 C + U' P21 C + C' P12 U``. ``J`` is ``inf`` unless ``Acl`` is Schur
    stable, that is unless U is (``u_stable``) and F is; F's test is Lyapunov's: ``P = I + F' P F`` has a
    positive definite solution (solved with the factorisation of the P11 equation).
    """
    m, l = K.shape[1], K.shape[2]
    n = F.shape[0]
    q = l - n
    num1 = 0.0
    den1 = 0.0
    num2 = 0.0
    den2 = 0.0
    for i in range(m):
        for j in range(l):
            dk = K[kk, i, j] - K_opt[k, i, j]
            d2 = dk * dk
            r2 = K_opt[k, i, j] * K_opt[k, i, j]
            if j < n:
                num1 += d2
                den1 += r2
            else:
                num2 += d2
                den2 += r2
    e1 = np.sqrt(num1) / np.sqrt(den1)
    e2 = np.sqrt(num2) / np.sqrt(den2)
    if not u_stable:
        return e1, e2, np.inf
    for i in range(n):
        for j in range(l):
            s = Ae[k, i, j] if j < n else 0.0
            for c in range(m):
                s -= Be[k, i, c] * K[kk, c, j]
            if j < n:
                F[i, j] = s
            else:
                C[i, j - n] = s
    for i in range(l):
        for j in range(l):
            s = S[i, j]
            for a in range(m):
                for c in range(m):
                    s += K[kk, a, i] * R[a, c] * K[kk, c, j]
            Q[i, j] = s
    # P11 = Q11 + F' P11 F, and the stability test P = I + F' P F
    _stein_lhs(F, F, lhs1)
    for i in range(n):
        for j in range(n):
            sol1[i * n + j, 0] = Q[i, j]
            sol1[i * n + j, 1] = 1.0 if i == j else 0.0
    if not _solve(lhs1, sol1, sol1, Msolve):  # in place: _solve reads its right side before writing X
        return e1, e2, np.inf
    for i in range(n):
        for j in range(n):
            PI[i, j] = 0.5 * (sol1[i * n + j, 1] + sol1[j * n + i, 1])
    if not _is_pd(PI, 0.0, L):
        return e1, e2, np.inf
    J = 0.0
    for i in range(n):
        J += sol1[i * n + i, 0]
    # P12 - F' P12 U = Q12 + F' P11 C
    for i in range(n):
        for j in range(q):
            s = 0.0
            for a in range(n):
                for c in range(n):
                    s += F[a, i] * sol1[a * n + c, 0] * C[c, j]
            sol2[i * q + j, 0] = Q[i, n + j] + s
    _stein_lhs(F, U, lhs2)
    if not _solve(lhs2, sol2, sol2, Msolve):
        return e1, e2, np.inf
    # P22 - U' P22 U = Q22 + C' P11 C + U' P21 C + C' P12 U
    for i in range(n):  # T12 = P11 C
        for j in range(q):
            s = 0.0
            for c in range(n):
                s += sol1[i * n + c, 0] * C[c, j]
            T12[i, j] = s
    for i in range(q):
        for j in range(q):
            s = Q[n + i, n + j]
            for a in range(n):
                s += C[a, i] * T12[a, j]
            T22[i, j] = s
    for i in range(q):
        for j in range(q):
            s = 0.0
            for a in range(n):
                for c in range(q):
                    # (U' P21 C)[i, j] = sum U[c, i] P12[a, c] C[a, j]; (C' P12 U)[i, j] = sum C[a, i] P12[a, c] U[c, j]
                    s += U[c, i] * sol2[a * q + c, 0] * C[a, j] + C[a, i] * sol2[a * q + c, 0] * U[c, j]
            sol3[i * q + j, 0] = T22[i, j] + s
    _stein_lhs(U, U, lhs3)
    if not _solve(lhs3, sol3, sol3, Msolve):
        return e1, e2, np.inf
    for i in range(q):
        J += sol3[i * q + i, 0]
    return e1, e2, J / frozen_cost[k] - 1.0


@njit(cache=True, error_model="numpy")
def score_gains(K, K_opt, Ae, Be, U, u_stable, S, R, frozen_cost):
    """:func:`_score_one` at every step of one run's gains ``K`` (N, m, l): three arrays (N,)."""
    N, m, l = K.shape
    n = Ae.shape[1]
    e1, e2, sub = np.empty(N), np.empty(N), np.empty(N)
    F, C, Q, lhs1, sol1, lhs2, sol2, lhs3, sol3, Msolve, PI, L, T12, T22 = _score_workspace(n, l - n, m)
    for k in range(N):
        e1[k], e2[k], sub[k] = _score_one(K, k, K_opt, k, Ae, Be, U, u_stable, S, R, frozen_cost, F, C, Q, lhs1,
                                          sol1, lhs2, sol2, lhs3, sol3, Msolve, PI, L, T12, T22)
    return e1, e2, sub


# ---------------------------------------------------------------------------------------------------
# per-run summaries of the per-step scores (the statistics of toolkit.metrics)

# columns of the float and int summaries
F_K1_MED, F_K1_P95, F_K2_MED, F_K2_P95, F_SUB_MED, F_SUB_P95 = range(6)
I_SETTLE, I_UNSTABLE, I_FIRST_UNSTABLE = range(3)


@njit(cache=True, error_model="numpy")
def _select(v, lo, hi, k):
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


@njit(cache=True, error_model="numpy")
def _two_ranks(values, mask, r_low, r_high, scratch, out, b, col):
    """The values of ranks ``r_low < r_high`` among ``values[mask]`` into ``out[b, col]``, ``out[b, col+1]``
    (NaN when ``r_low < 0``: no values)."""
    if r_low < 0:
        out[b, col] = np.nan
        out[b, col + 1] = np.nan
        return
    n = 0
    for k in range(values.shape[0]):
        if mask[k]:
            scratch[n] = values[k]
            n += 1
    out[b, col] = _select(scratch, 0, n - 1, r_low)
    out[b, col + 1] = _select(scratch, r_low + 1, n - 1, r_high) if r_high > r_low else out[b, col]


@njit(cache=True, error_model="numpy")
def _summarise_one(e1, e2, sub, after, scored2, ranks, threshold, scratch, fout, iout, b):
    """Run b's statistics from its per-step scores (N,): the median and 95th percentile (the order
    statistics of ``ranks``: those of NumPy's ``inverted_cdf``) of the K1 error and the suboptimality
    after the warm-up, of the K2 error where ``scored2``; the settle step (-1 for never); the unstable
    steps and the first of them (-1 for none)."""
    N = e1.shape[0]
    _two_ranks(e1, after, ranks[0], ranks[1], scratch, fout, b, F_K1_MED)
    _two_ranks(e2, scored2, ranks[2], ranks[3], scratch, fout, b, F_K2_MED)
    _two_ranks(sub, after, ranks[0], ranks[1], scratch, fout, b, F_SUB_MED)
    last = -1
    unstable = 0
    first = -1
    for k in range(N):
        if not (e1[k] < threshold):
            last = k
        if not np.isfinite(sub[k]):
            unstable += 1
            if first < 0:
                first = k
    iout[b, I_SETTLE] = 0 if last < 0 else (-1 if last == N - 1 else last + 1)
    iout[b, I_UNSTABLE] = unstable
    iout[b, I_FIRST_UNSTABLE] = first


@njit(cache=True, error_model="numpy")
def summarise_rows(E1, E2, SUB, after, scored2, ranks, threshold):
    """:func:`_summarise_one` for every row of the per-step scores (B, N): (B, 6) floats, (B, 3) ints."""
    B, N = E1.shape
    fout = np.empty((B, 6))
    iout = np.empty((B, 3), dtype=np.int64)
    scratch = np.empty(N)
    for b in range(B):
        _summarise_one(E1[b], E2[b], SUB[b], after, scored2, ranks, threshold, scratch, fout, iout, b)
    return fout, iout


# ---------------------------------------------------------------------------------------------------
# the fused ensemble kernel

# The fused kernel inlines the critic's step and the score (the same Python functions compiled with
# Numba's ``inline="always"``): 2.0 instead of 1.4 million seed-steps per second, for a longer first
# compilation. The per-step path calls them as functions, and compiles faster.
_lstdq_one_inline = njit(error_model="numpy", inline="always")(_lstdq_one.py_func)
_score_one_inline = njit(error_model="numpy", inline="always")(_score_one.py_func)


@njit(parallel=True, cache=True, error_model="numpy")
def ensemble_run(kind, x0, P, UP, valid, noise, Ae, Be, S, R, xd, S1, R1, K_sched, score, K_opt, U, u_stable,
                 frozen_cost, bound, K, stats, theta, W, settings, rows, cols, resets, info_bound, counters, K0,
                 limit, after, scored2, ranks, threshold, fout, iout, cost, diverged):
    """All ``N`` steps of Algorithm 2 for a batch of B runs in one call, the runs split across threads.

    Each run b, at each step k: the gain (``K_sched[k]`` for ``kind == FIXED``, else the critic's ``K[b]``),
    scored against the ground truth when ``score`` (:func:`_score_one`, into the run's own arrays, which
    :func:`_summarise_one` reduces to ``fout[b]``, ``iout[b]`` once the run ends); the closed loop
    (:func:`_loop_one`) with the noise ``noise[b, k]``; the summand of (44) into ``cost[b]``; at a valid
    transition the critic's step (:func:`_lstdq_one` or :func:`_paper_one`). The same functions as the
    per-step path, so a run here equals the same run of :func:`toolkit.simulate.simulate`.

    A run whose state becomes non-finite or exceeds ``bound`` stops there: ``diverged[b]`` is that
    step (else -1) and its summary is left undefined.
    """
    B, N, m = noise.shape
    n = x0.shape[1]
    q = P.shape[1]
    l = n + q
    E = noise.reshape(B * N, m)
    for b in prange(B):
        x = np.empty((1, n))
        for i in range(n):
            x[0, i] = x0[b, i]
        eta, f, eta_next = np.empty((1, l)), np.empty((1, m)), np.empty((1, l))
        F, C, Q, lhs1, sol1, lhs2, sol2, lhs3, sol3, Ms, PI, Ls, T12, T22 = _score_workspace(n, q, m)
        z, phi, lhs, rhs, M, H, Msolve, T = _lstdq_workspace(l, m)
        pz, zn, pphi, Wphi, pH, Wb, Lw = _paper_workspace(l, m)
        L, Hff, Hfx, _ = _gain_workspace(l, m)
        Ksrc = K_sched if kind == FIXED else K
        e1s, e2s, subs, scratch = np.empty(N), np.empty(N), np.empty(N), np.empty(N)
        c = 0.0
        for k in range(N):
            bad = False
            for i in range(n):
                if not (abs(x[0, i]) <= bound):
                    bad = True
            if bad:
                diverged[b] = k
                break
            kk = np.int64(k) if kind == FIXED else np.int64(b)  # (the prange index is unsigned)
            if score:
                e1s[k], e2s[k], subs[k] = _score_one_inline(Ksrc, kk, K_opt, k, Ae, Be, U, u_stable, S, R, frozen_cost,
                                                                  F, C, Q, lhs1, sol1, lhs2, sol2, lhs3, sol3, Ms, PI,
                                                                  Ls, T12, T22)
            g = _loop_one(x, 0, P, UP, k, Ksrc, kk, E, b * N + k, Ae, Be, k, S, R, eta, f, eta_next, 0)
            c += _cost_one(x, 0, xd, k, f, 0, S1, R1)
            if not (np.isfinite(g) and _finite(eta_next)):
                diverged[b] = k + 1
                break
            if valid[k]:
                if kind == LSTDQ:
                    _lstdq_one_inline(b, 0, k, eta, f, g, eta_next, stats, theta, K, settings, rows, cols, counters,
                                      K0, limit, z, phi, lhs, rhs, M, H, Msolve, T, L, Hff, Hfx)
                elif kind == PAPER:
                    _paper_one(b, 0, k, eta, f, g, eta_next, theta, W, K, settings, rows, cols, resets, info_bound,
                               counters, K0, limit, pz, zn, pphi, Wphi, pH, Wb, Lw, L, Hff, Hfx, Msolve)
            for i in range(n):
                x[0, i] = eta_next[0, i]
        cost[b] = c
        if score and diverged[b] < 0:
            _summarise_one(e1s, e2s, subs, after, scored2, ranks, threshold, scratch, fout, iout, b)

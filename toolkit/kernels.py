"""Compiled per-step kernels (Numba) for the hot loop: one call per step for a whole batch of runs.

The equations are the same as in the NumPy modules (``critics/basis.py``, ``critics/ewrls.py``,
``riccati.py``); the tests check each kernel against them. Small dense solves are written out
(Gaussian elimination with partial pivoting, Cholesky tests of definiteness), because a LAPACK
call costs more than the arithmetic at these sizes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["all_finite", "solve_small", "is_pd_shifted", "closed_loop_step", "improve_gain", "watchdog", "lstdq_observe",
           "paper_observe"]

# reasons a learned gain is rejected (indices into critics.base.REJECTION_REASONS)
H_NOT_PD, HFF_NOT_PD, GAIN_NOT_FINITE, GAIN_TOO_LARGE = 1, 2, 3, 4


@njit(cache=True)
def _finite(a):
    for v in a.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True)
def all_finite(a, b, c, d):
    """True when every entry of the four arrays is finite (the measurement check of every learning step)."""
    return _finite(a) and _finite(b) and _finite(c) and _finite(d)


@njit(cache=True)
def solve_small(A, Bm, X):
    """Solve ``A X = Bm`` for X (p x r) by Gaussian elimination with partial pivoting; A, Bm untouched.

    Returns False (X undefined) when a pivot is zero or not finite.
    """
    p = A.shape[0]
    r = Bm.shape[1]
    M = np.empty((p, p + r))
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


@njit(cache=True)
def is_pd_shifted(M, shift):
    """Whether ``M - shift I`` (symmetric) is positive definite, by attempting a Cholesky factorisation."""
    p = M.shape[0]
    L = np.zeros((p, p))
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


@njit(cache=True)
def closed_loop_step(k, x, p_k, Up_k, K, e_k, Ae_k, Be_k, S, R, X, F, Ks, eta, f, eta_next, g):
    """One step of (50) and (1) for every run b of the batch; writes step k of the trace arrays.

    ``eta = [x; p]`` (45), ``f = -K eta + e`` (50)/(43), ``x+ = Ae x + Be f`` (1),
    ``eta+ = [x+; U p]`` (48), ``g = eta' S eta + f' R f`` (51). ``K`` may have batch size 1.
    """
    B, n = x.shape
    q = p_k.shape[0]
    m = e_k.shape[1]
    l = n + q
    for b in range(B):
        kb = b if K.shape[0] > 1 else 0
        for i in range(n):
            eta[b, i] = x[b, i]
            X[k, b, i] = x[b, i]
        for i in range(q):
            eta[b, n + i] = p_k[i]
        for i in range(m):
            s = e_k[b, i]
            for j in range(l):
                s -= K[kb, i, j] * eta[b, j]
                Ks[k, b, i, j] = K[kb, i, j]
            f[b, i] = s
            F[k, b, i] = s
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += Ae_k[i, j] * x[b, j]
            for j in range(m):
                s += Be_k[i, j] * f[b, j]
            eta_next[b, i] = s
        for i in range(q):
            eta_next[b, n + i] = Up_k[i]
        s = 0.0
        for i in range(l):
            for j in range(l):
                s += eta[b, i] * S[i, j] * eta[b, j]
        for i in range(m):
            for j in range(m):
                s += f[b, i] * R[i, j] * f[b, j]
        g[b] = s


@njit(cache=True)
def _h_from_theta(theta_b, rows, cols, H):
    for i in range(rows.shape[0]):
        r, c = rows[i], cols[i]
        if r == c:
            H[r, r] = theta_b[i]
        else:
            H[r, c] = 0.5 * theta_b[i]
            H[c, r] = 0.5 * theta_b[i]


@njit(cache=True)
def improve_gain(b, k, H, l, K, gain_limit, max_gain_step, require_h_pd, rejected, clipped, h_not_pd, first_step, first_reason):
    """Policy improvement (22)/(52) ``K = H_ff^{-1} H_f_eta`` for run b, kept only where it is safe.

    The checks of :class:`toolkit.critics.base.GainGuard`: H positive definite (Lemma 2), H_ff
    positive definite, a finite gain with norm <= gain_limit; otherwise K[b] stays. An accepted
    gain moves K[b] towards it by at most ``max_gain_step * max(|K|, 1)`` (counted in ``clipped``).
    """
    d = H.shape[0]
    m = d - l
    reason = 0
    if not is_pd_shifted(H, 0.0):
        h_not_pd[b] += 1
        if require_h_pd:
            reason = H_NOT_PD
    Hff = H[l:, l:].copy()
    if reason == 0 and not is_pd_shifted(Hff, 0.0):
        reason = HFF_NOT_PD
    K_new = np.empty((m, l))
    if reason == 0:
        if not solve_small(Hff, H[l:, :l].copy(), K_new):
            reason = HFF_NOT_PD
    if reason == 0:
        norm = 0.0
        for i in range(m):
            for j in range(l):
                norm += K_new[i, j] * K_new[i, j]
        norm = np.sqrt(norm)
        step = 0.0
        old = 0.0
        for i in range(m):
            for j in range(l):
                step += (K_new[i, j] - K[b, i, j]) ** 2
                old += K[b, i, j] * K[b, i, j]
        if not np.isfinite(norm):
            reason = GAIN_NOT_FINITE
        elif norm > gain_limit:
            reason = GAIN_TOO_LARGE

    if reason != 0:
        rejected[b] += 1
        if first_step[b] < 0:
            first_step[b] = k
            first_reason[b] = reason
        return
    radius = max_gain_step * max(np.sqrt(old), 1.0)
    alpha = 1.0
    if np.sqrt(step) > radius:
        alpha = radius / np.sqrt(step)
        clipped[b] += 1
    for i in range(m):
        for j in range(l):
            K[b, i, j] += alpha * (K_new[i, j] - K[b, i, j])


@njit(cache=True)
def watchdog(b, k, eta, eta_next, K, K0, watchdog_factor, limit, fell_back):
    """The safe policy: once ``|eta(k+1)|`` exceeds ``watchdog_factor * |eta(0)|`` (max norms), run b
    stops learning and applies the initial policy ``K0`` (``v0`` of Algorithm 1, stabilising by
    assumption) for the rest of the run. Returns True when run b is (now) in that state."""
    if fell_back[b] >= 0:
        return True
    if limit[b] <= 0.0:
        scale = 0.0
        for i in range(eta.shape[1]):
            scale = max(scale, abs(eta[b, i]))
        limit[b] = watchdog_factor * max(scale, 1e-12)
    big = 0.0
    for i in range(eta_next.shape[1]):
        v = abs(eta_next[b, i])
        if not np.isfinite(v):
            big = np.inf
            break
        big = max(big, v)
    if big > limit[b]:
        fell_back[b] = k
        for i in range(K.shape[1]):
            for j in range(K.shape[2]):
                K[b, i, j] = K0[b, i, j]
        return True
    return False


@njit(cache=True)
def lstdq_observe(k, eta, f, g, eta_next, stats, theta, K, lam, reg, gain_limit, max_gain_step, require_h_pd,
                  rows, cols, rejected, clipped, h_not_pd, first_step, first_reason,
                  K0, watchdog_factor, limit, fell_back):
    """One step of the exponentially weighted LSTD-Q critic for every run (see ``critics/lstdq.py``).

    ``stats[b] = sum_i lam^(k-i) phi_i [phi_i', vec(eta_{i+1} eta_{i+1}')', g_i]``; then policy
    evaluation ``(sum phi (phi - T(K) vec(eta+ eta+'))' + mu I) theta = sum phi g + mu theta_prev``
    and policy improvement (52).
    """
    B, l = eta.shape
    m = f.shape[1]
    d = l + m
    p = rows.shape[0]
    ll = l * l
    z = np.empty(d)
    phi = np.empty(p)
    lhs = np.empty((p, p))
    rhs = np.empty((p, 1))
    sol = np.empty((p, 1))
    M = np.zeros((d, l))
    H = np.empty((d, d))
    for b in range(B):
        if watchdog(b, k, eta, eta_next, K, K0, watchdog_factor, limit, fell_back):
            continue
        for i in range(l):
            z[i] = eta[b, i]
        for i in range(m):
            z[l + i] = f[b, i]
        for i in range(p):
            phi[i] = z[rows[i]] * z[cols[i]]  # (38)
        for a in range(p):
            row = stats[b, a]
            for j in range(p + ll + 1):
                row[j] *= lam  # (39) exponential weighting
            for j in range(p):
                row[j] += phi[a] * phi[j]
            for c in range(l):
                for e in range(l):
                    row[p + c * l + e] += phi[a] * eta_next[b, c] * eta_next[b, e]
            row[p + ll] += phi[a] * g[b]
        # M = [I; -K]: the next action under the policy being evaluated
        for i in range(l):
            for j in range(l):
                M[i, j] = 1.0 if i == j else 0.0
        for i in range(m):
            for j in range(l):
                M[l + i, j] = -K[b, i, j]
        trace = 0.0
        for a in range(p):
            trace += stats[b, a, a]
        mu = reg * trace / p + 1e-300
        for a in range(p):
            for i in range(p):
                s = stats[b, a, i]
                ri, ci = rows[i], cols[i]
                for c in range(l):
                    mr = M[ri, c]
                    if mr != 0.0:
                        for e in range(l):
                            s -= stats[b, a, p + c * l + e] * mr * M[ci, e]
                lhs[a, i] = s + (mu if a == i else 0.0)
            rhs[a, 0] = stats[b, a, p + ll] + mu * theta[b, a]
        if solve_small(lhs, rhs, sol):  # policy evaluation (21) in closed form
            for a in range(p):
                theta[b, a] = sol[a, 0]
        _h_from_theta(theta[b], rows, cols, H)
        improve_gain(b, k, H, l, K, gain_limit, max_gain_step, require_h_pd, rejected, clipped, h_not_pd, first_step, first_reason)


@njit(cache=True)
def paper_observe(k, eta, f, g, eta_next, theta, W, K, lam, rho0, rho1, gain_limit, max_gain_step, require_h_pd,
                  rows, cols, resets, rejected, clipped, h_not_pd, first_step, first_reason,
                  K0, watchdog_factor, limit, fell_back):
    """One step of the paper's critic (Algorithm 1 by EWRLS, (38)-(42), then (52)) for every run."""
    B, l = eta.shape
    m = f.shape[1]
    d = l + m
    p = rows.shape[0]
    z = np.empty(d)
    zn = np.empty(d)
    phi = np.empty(p)
    Wphi = np.empty(p)
    H = np.empty((d, d))
    for b in range(B):
        if watchdog(b, k, eta, eta_next, K, K0, watchdog_factor, limit, fell_back):
            continue
        for i in range(l):
            z[i] = eta[b, i]
            zn[i] = eta_next[b, i]
        for i in range(m):
            z[l + i] = f[b, i]
            s = 0.0
            for j in range(l):
                s -= K[b, i, j] * eta_next[b, j]
            zn[l + i] = s  # v_j(xi(k+1)) of (21)
        target = g[b]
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
        for i in range(p):
            theta[b, i] += Wphi[i] / denom * resid  # (40)
        for i in range(p):
            for j in range(i, p):
                w = (W[b, i, j] - Wphi[i] * Wphi[j] / denom) / lam  # (41)
                W[b, i, j] = w
                W[b, j, i] = w
        if not is_pd_shifted(W[b], rho1):  # (42): sigma_min(W) <= rho1
            for i in range(p):
                for j in range(p):
                    W[b, i, j] = rho0 if i == j else 0.0
            resets[b] += 1
        _h_from_theta(theta[b], rows, cols, H)
        improve_gain(b, k, H, l, K, gain_limit, max_gain_step, require_h_pd, rejected, clipped, h_not_pd, first_step, first_reason)

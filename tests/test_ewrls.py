"""EWRLS (39)-(42): the NumPy reference equals the batch exponentially weighted least-squares solution;
the compiled paper critic equals the reference step by step."""

import numpy as np
from reference import EWRLS

from toolkit.critics.basis import QuadraticBasis
from toolkit.critics.paper import PaperCritic


def test_ewrls_equals_batch_weighted_least_squares(rng):
    p, N, lam, rho0 = 4, 60, 0.95, 1e3
    theta_true = rng.standard_normal(p)
    Phi = rng.standard_normal((N, p))
    d = Phi @ theta_true + 0.01 * rng.standard_normal(N)
    theta0 = rng.standard_normal(p)
    est = EWRLS(theta0[None], forgetting=lam, rho0=rho0)
    for k in range(N):
        est.update(Phi[k][None], d[k:k + 1])
        # batch: min lam^(k+1)/rho0 |theta - theta0|^2 + sum_i lam^(k-i) (d_i - phi_i' theta)^2
        w = lam ** (k - np.arange(k + 1))
        G = (Phi[:k + 1].T * w) @ Phi[:k + 1] + lam ** (k + 1) / rho0 * np.eye(p)
        b = (Phi[:k + 1].T * w) @ d[:k + 1] + lam ** (k + 1) / rho0 * theta0
        np.testing.assert_allclose(est.theta[0], np.linalg.solve(G, b), rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(est.W[0], np.linalg.inv(G), rtol=1e-7, atol=1e-12)


def test_covariance_reset_fires_below_rho1(rng):
    est = EWRLS(np.zeros((1, 2)), forgetting=1.0, rho0=10.0, rho1=0.5)
    for _ in range(200):
        est.update(rng.standard_normal((1, 2)), rng.standard_normal(1))
    assert est.resets[0] > 0
    assert np.linalg.eigvalsh(est.W[0])[0] > 0.5  # (42) keeps sigma_min(W) above rho1


def _step_both(crit, ref, basis, rng, k):
    """One random transition for the compiled paper critic and, by hand, for the NumPy EWRLS:
    the target (38) under the critic's current gain, then one EWRLS step (40)-(42)."""
    B, l, m = crit.K.shape[0], crit.K.shape[2], crit.K.shape[1]
    eta, f, eta_next = rng.standard_normal((B, l)), rng.standard_normal((B, m)), rng.standard_normal((B, l))
    g = rng.random(B)
    z_next = np.concatenate([eta_next, -np.einsum("bij,bj->bi", crit.K, eta_next)], axis=1)
    d = g + np.einsum("bi,bi->b", basis.features(z_next), ref.theta)
    ref.update(basis.features(np.concatenate([eta, f], axis=1)), d)
    crit.observe(k, eta, f, g, eta_next, True)


def test_paper_critic_kernel_equals_ewrls_class(rng):
    """One step of the compiled paper critic is the target (38) plus one EWRLS step (40)-(41)."""
    l, m, B = 2, 1, 3
    crit = PaperCritic(l, m, batch=B, forgetting=0.97, rho0=50.0, rho1=1e-9)
    ref = EWRLS(crit.state.theta.copy(), forgetting=0.97, rho0=50.0)
    basis = QuadraticBasis(l, m)
    for k in range(5):
        _step_both(crit, ref, basis, rng, k)
        np.testing.assert_allclose(crit.state.theta, ref.theta, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(crit.state.W, ref.W, rtol=1e-10, atol=1e-12)


def test_paper_critic_resets_like_the_exact_test_every_step(rng):
    """The kernel runs (42)'s Cholesky test only when the Weyl bound on sigma_max(W^-1) allows a
    reset; the NumPy EWRLS tests the smallest eigenvalue at every step. Same resets, same estimates."""
    l, m, B = 2, 1, 2
    crit = PaperCritic(l, m, batch=B, forgetting=0.999, rho0=10.0, rho1=0.05, require_h_pd=False)
    ref = EWRLS(crit.state.theta.copy(), forgetting=0.999, rho0=10.0, rho1=0.05)
    basis = QuadraticBasis(l, m)
    skipped = 0
    for k in range(400):
        _step_both(crit, ref, basis, rng, k)
        skipped += int(np.sum(crit.state.info_bound * 0.05 < 1.0))
        np.testing.assert_array_equal(crit.state.resets, ref.resets)
        np.testing.assert_allclose(crit.state.theta, ref.theta, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(crit.state.W, ref.W, rtol=1e-8, atol=1e-10)
        assert np.all(crit.state.info_bound >= np.linalg.eigvalsh(np.linalg.inv(crit.state.W))[:, -1] * (1 - 1e-9))
    assert np.all(ref.resets >= 3)  # (42) fired, and
    assert skipped > 0  # the factorisation was skipped where the bound allowed


def test_indirect_identification_is_the_same_ewrls(rng):
    """``indirect`` regresses x(k+1) on [x(k); f(k)] with the compiled EWRLS (40)-(41): each output
    column of its estimate equals the NumPy reference run on that column's targets."""
    from toolkit.critics.baselines import IndirectMethod

    n, m, B, lam, rho0 = 1, 1, 2, 0.9, 100.0
    ind = IndirectMethod(n, m, np.array([[0.99]]), np.eye(2), np.array([[0.2]]), batch=B, forgetting=lam, rho0=rho0)
    ref = EWRLS(np.zeros((B, n + m)), forgetting=lam, rho0=rho0)
    for k in range(30):
        eta, f, eta_next = rng.standard_normal((B, 2)), rng.standard_normal((B, m)), rng.standard_normal((B, 2))
        ind.observe(k, eta, f, rng.random(B), eta_next, True)
        ref.update(np.concatenate([eta[:, :n], f], axis=1), eta_next[:, 0])
        np.testing.assert_allclose(ind.Theta[:, :, 0], ref.theta, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(ind.W, ref.W, rtol=1e-10, atol=1e-12)

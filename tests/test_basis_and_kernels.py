"""The Q-function basis (35)-(38) and the compiled linear algebra against their NumPy definitions."""

import numpy as np
import pytest

from reference import next_features_map

from toolkit.critics.basis import QuadraticBasis, indices
from toolkit.engine import linalg


@pytest.mark.parametrize("l,m", [(2, 1), (3, 2), (7, 1)])
def test_features_reproduce_the_quadratic_form(l, m, rng):
    basis = QuadraticBasis(l, m)
    assert basis.size == (l + m) * (l + m + 1) // 2
    M = rng.standard_normal((l + m, l + m))
    H = M + M.T
    z = rng.standard_normal((5, l + m))
    theta = basis.theta_from_h(H)
    np.testing.assert_allclose(basis.features(z) @ theta, np.einsum("bi,ij,bj->b", z, H, z), rtol=1e-12)
    np.testing.assert_allclose(basis.h_from_theta(theta), H, rtol=1e-14)
    # (35): the same as the paper's Kronecker form vec(H)' (z (x) z)
    kron = np.einsum("bi,bj->bij", z, z).reshape(5, -1) @ H.reshape(-1)
    np.testing.assert_allclose(basis.features(z) @ theta, kron, rtol=1e-12)


def test_next_features_map(rng):
    l, m = 3, 2
    basis = QuadraticBasis(l, m)
    K = rng.standard_normal((4, m, l))
    eta = rng.standard_normal((4, l))
    z = np.concatenate([eta, -np.einsum("bij,bj->bi", K, eta)], axis=1)
    T = next_features_map(basis, K)
    outer = np.einsum("bi,bj->bij", eta, eta).reshape(4, -1)
    np.testing.assert_allclose(np.einsum("bij,bj->bi", T, outer), basis.features(z), rtol=1e-12)


def test_solve_small_matches_numpy(rng):
    for p in (1, 3, 6, 10):
        A = rng.standard_normal((p, p)) + p * np.eye(p)
        B = rng.standard_normal((p, 2))
        X = np.empty((p, 2))
        assert linalg.solve_small(A, B, X)
        np.testing.assert_allclose(X, np.linalg.solve(A, B), rtol=1e-11)
    X = np.empty((2, 1))
    assert not linalg.solve_small(np.zeros((2, 2)), np.ones((2, 1)), X)


def test_is_pd_shifted_matches_eigenvalues(rng):
    for _ in range(50):
        M = rng.standard_normal((4, 4))
        S = M @ M.T - 0.5 * np.eye(4)
        shift = 0.1
        assert linalg.is_pd_shifted(S, shift) == (np.linalg.eigvalsh(S)[0] > shift)


@pytest.mark.parametrize("d", [1, 3, 6])
def test_compiled_indices_are_numpys_upper_triangle(d):
    rows, cols = indices(d)
    np.testing.assert_array_equal(rows, np.triu_indices(d)[0])
    np.testing.assert_array_equal(cols, np.triu_indices(d)[1])

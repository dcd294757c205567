"""Stability checks against python-control's dlyap and by hand."""

import numpy as np
import pytest

from toolkit.truth.riccati import frozen_dare
from toolkit.truth.stability import gain_cost, gain_cost_control, is_positive_definite, min_eigenvalue, spectral_radius


def test_scalar_gain_cost_by_hand():
    # P = (q + k^2 r) / (1 - (a - b k)^2)
    a, b, q, r, k = 0.9, 0.5, 1.0, 0.2, 0.4
    J = gain_cost(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]), np.array([[k]]))
    assert J == pytest.approx((q + k * k * r) / (1 - (a - b * k) ** 2), rel=1e-13)


def test_gain_cost_matches_dlyap_and_is_minimised_by_the_dare_gain(paper_scenario, rng):
    pb = paper_scenario.problem
    A, B = pb.A[0], pb.B[0]
    K_opt = frozen_dare(A, B, pb.S, pb.R).K
    J_opt = gain_cost(A, B, pb.S, pb.R, K_opt)
    assert J_opt == pytest.approx(gain_cost_control(A, B, pb.S, pb.R, K_opt), rel=1e-10)
    for _ in range(20):
        K = K_opt + 0.3 * rng.standard_normal(K_opt.shape)
        J = gain_cost(A, B, pb.S, pb.R, K)
        assert J == pytest.approx(gain_cost_control(A, B, pb.S, pb.R, K), rel=1e-9)
        assert J >= J_opt * (1 - 1e-12)


def test_gain_cost_infinite_when_unstable():
    A, B = np.array([[0.6, 0.0], [0.0, 0.99]]), np.array([[-1.0], [0.0]])
    K = np.array([[-1.685, 1.9]])  # the initial environment's gain at the strongest environment: |0.6 - 1.685| > 1
    assert spectral_radius(A - B @ K) > 1
    assert gain_cost(A, B, np.eye(2), np.eye(1), K) == np.inf
    assert gain_cost_control(A, B, np.eye(2), np.eye(1), K) == np.inf


def test_positive_definiteness():
    assert is_positive_definite(np.eye(3))
    assert not is_positive_definite(np.diag([1.0, 0.0, 1.0]))
    H = np.array([[[2.0, 1.0], [1.0, 2.0]], [[1.0, 2.0], [2.0, 1.0]]])
    np.testing.assert_allclose(min_eigenvalue(H), [1.0, -1.0])
    assert is_positive_definite(H).tolist() == [True, False]

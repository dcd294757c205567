"""Rungs 1-3 for Section III-A: closed forms, residuals, agreement with python-control."""

import functools

import numpy as np
import pytest

from toolkit.model.augmented import Weights, augment
from toolkit.model.environment import constant_environment, paper_profile
from toolkit.model.reference import Reference
from toolkit.truth.riccati import (backward_riccati, forward_riccati, frozen_dare, frozen_dare_control, gain_from_q,
                             q_matrix, value_from_q)


def scalar_dare(a, b, q, r):
    """By hand: (P - q)(r + b^2 P) = a^2 r P, i.e. b^2 P^2 + (r - q b^2 - a^2 r) P - q r = 0."""
    c1 = r - q * b * b - a * a * r
    return (-c1 + np.sqrt(c1 * c1 + 4 * b * b * q * r)) / (2 * b * b)


@pytest.mark.parametrize("a,b,q,r", [(0.9636, -0.0909, 1.0, 0.2), (0.6, -1.0, 1.0, 0.01), (1.2, 0.5, 0.5, 0.2)])
def test_scalar_dare_closed_form(a, b, q, r):
    sol = frozen_dare(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    P = scalar_dare(a, b, q, r)
    assert sol.P[0, 0] == pytest.approx(P, rel=1e-12)
    assert sol.K[0, 0] == pytest.approx(b * P * a / (r + b * b * P), rel=1e-12)


def _residual(A, B, S, R, P):
    BtPB = R + B.T @ P @ B
    return A.T @ P @ A - P + S - A.T @ P @ B @ np.linalg.solve(BtPB, B.T @ P @ A)


def test_frozen_dare_residual_and_python_control(rng):
    env = paper_profile(26000)
    pb = augment(env, Reference(0.99, 1.0, 0.4), Weights(1.0, 0.2))
    steps = np.concatenate([[0, 9425], rng.integers(0, 26000, 30)])
    ours = frozen_dare(pb.A[steps], pb.B[steps], pb.S, pb.R)
    theirs = frozen_dare_control(pb.A[steps], pb.B[steps], pb.S, pb.R)
    for i in range(len(steps)):
        P = ours.P[i]
        res = _residual(pb.A[steps[i]], pb.B[steps[i]], pb.S, pb.R, P)
        assert np.max(np.abs(res)) <= 1e-11 * np.max(np.abs(P))
    np.testing.assert_allclose(ours.P, theirs.P, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(ours.K, theirs.K, rtol=1e-10, atol=1e-12)


def test_frozen_dare_matrix_case_python_control(rng):
    # n = 2 positions, q = 1 reference state, m = 2 forces
    Ae = np.array([[0.9, 0.1], [-0.05, 0.8]])
    Be = np.array([[-0.1, 0.02], [0.0, -0.2]])
    env = constant_environment(Ae, Be, 3)
    ref = Reference(np.array([[0.99]]), np.array([[1.0], [0.5]]), [0.4])
    pb = augment(env, ref, Weights(np.diag([1.0, 0.5]), np.diag([0.2, 0.1])))
    ours = frozen_dare(pb.A[0], pb.B[0], pb.S, pb.R)
    theirs = frozen_dare_control(pb.A[0], pb.B[0], pb.S, pb.R)
    np.testing.assert_allclose(ours.P, theirs.P, rtol=1e-10)
    np.testing.assert_allclose(ours.K, theirs.K, rtol=1e-10, atol=1e-13)


def test_frozen_dare_rejects_unstabilisable():
    A = np.array([[1.2, 0.0], [0.0, 0.5]])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="no stabilising solution"):
        frozen_dare(A, B, np.eye(2), np.eye(1))


@functools.lru_cache(maxsize=None)
def _dare_kernel():
    from numba import njit

    from toolkit.engine.dare import dare_gain

    return njit(lambda A, B, S, R, K, ws: dare_gain(A, B, S, R, 1e-13, 100, K, ws))


def _compiled_dare(A, B, S, R):
    from toolkit.engine.dare import dare_workspace

    K = np.empty((B.shape[1], A.shape[0]))
    ok = _dare_kernel()(A, B, S, R, K, dare_workspace(A.shape[0], B.shape[1]))
    return ok, K


def test_compiled_dare_equals_frozen_dare_and_python_control(rng):
    """The compiled doubling ``indirect`` solves at every step (toolkit/engine/dare.py) against the NumPy one
    and python-control's ``dare``: the paper's frozen systems, a 2-force matrix case and random stabilisable
    ones; a system without a stabilising solution is refused (False), where frozen_dare says NaN."""
    env = paper_profile(26000)
    pb = augment(env, Reference(0.99, 1.0, 0.4), Weights(1.0, 0.2))
    cases = [(pb.A[k], pb.B[k], pb.S, pb.R) for k in (0, 9425, 20000)]
    Ae = np.array([[0.9, 0.1], [-0.05, 0.8]])
    Be = np.array([[-0.1, 0.02], [0.0, -0.2]])
    pb2 = augment(constant_environment(Ae, Be, 3), Reference(np.array([[0.99]]), np.array([[1.0], [0.5]]), [0.4]),
                  Weights(np.diag([1.0, 0.5]), np.diag([0.2, 0.1])))
    cases.append((pb2.A[0], pb2.B[0], pb2.S, pb2.R))
    for _ in range(20):
        l, m = int(rng.integers(1, 5)), int(rng.integers(1, 3))
        A = rng.standard_normal((l, l)) * 0.7
        B = rng.standard_normal((l, m))
        Q = rng.standard_normal((l, l))
        cases.append((A, B, Q @ Q.T + 0.1 * np.eye(l), np.eye(m) * rng.uniform(0.1, 2.0)))
    for A, B, S, R in cases:
        ok, K = _compiled_dare(A, B, S, R)
        assert ok
        np.testing.assert_allclose(K, frozen_dare(A, B, S, R).K, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(K, frozen_dare_control(A, B, S, R).K, rtol=1e-8, atol=1e-10)
    A = np.array([[1.2, 0.0], [0.0, 0.5]])
    B = np.array([[0.0], [1.0]])
    assert np.isnan(frozen_dare(A, B, np.eye(2), np.eye(1), strict=False).K).all()
    assert not _compiled_dare(A, B, np.eye(2), np.eye(1))[0]
    assert not _compiled_dare(np.eye(2), np.zeros((2, 1)), np.eye(2), np.eye(1))[0]  # B = 0: the estimate at the start


def test_backward_recursion_equals_dare_on_frozen_environment():
    """Where the environment is frozen and the terminal value is the DARE solution, (9) stays at it."""
    env = constant_environment(0.6, -1.0, 200)
    pb = augment(env, Reference(0.99, 1.0, 0.4), Weights(1.0, 0.2))
    sol = backward_riccati(pb)
    dare = frozen_dare_control(pb.A[:1], pb.B[:1], pb.S, pb.R)
    np.testing.assert_allclose(sol.K, np.broadcast_to(dare.K, sol.K.shape), rtol=1e-10)
    np.testing.assert_allclose(sol.P, np.broadcast_to(dare.P, sol.P.shape), rtol=1e-10)


def test_q_matrix_gain_and_relation_18(paper_scenario):
    pb = paper_scenario.problem
    sol = backward_riccati(pb)
    l = pb.l
    # (14)-(15) and (16)
    H = q_matrix(pb.A, pb.B, pb.S, pb.R, sol.P[1:])
    np.testing.assert_allclose(H, sol.H, rtol=1e-14)
    np.testing.assert_allclose(gain_from_q(sol.H, l), sol.K, rtol=1e-13)
    # (18): P(k) = [I L'] H(k) [I L']'
    np.testing.assert_allclose(value_from_q(sol.H, sol.K), sol.P[:-1], rtol=1e-12)
    # H positive definite
    assert np.all(np.linalg.eigvalsh(sol.H)[:, 0] > 0)


def test_forward_recursion_converges_to_dare_on_frozen_environment():
    """Remark 2: for a time-invariant system (7) from P(0) = 0 converges to the DARE solution."""
    env = constant_environment(0.9636, -0.0909, 3000)
    pb = augment(env, Reference(0.99, 1.0, 0.4), Weights(1.0, 0.2))
    fwd = forward_riccati(pb)
    dare = frozen_dare(pb.A[0], pb.B[0], pb.S, pb.R)
    np.testing.assert_allclose(fwd.P[-1], dare.P, rtol=1e-9)
    np.testing.assert_allclose(fwd.K[-1], dare.K, rtol=1e-9)
    assert np.allclose(fwd.P[0], 0.0)


def test_forward_recursion_lags_backward_on_time_varying_environment(episodic_scenario):
    """On the time-varying profile (7) and (9) are not the same sequence: (7) lags behind."""
    pb = episodic_scenario.problem
    bwd = backward_riccati(pb)
    fwd = forward_riccati(pb)
    # past the transient of (7), both are close to the frozen DARE, but not equal
    gap = np.abs(fwd.K[2000:] - bwd.K[2000:]).max() / np.abs(bwd.K).max()
    assert 1e-6 < gap < 0.1


def test_q_function_at_the_optimal_action_is_the_cost_to_go(paper_scenario, rng):
    """(17): ``Q(xi, L xi) = V*(xi)``, i.e. (19) at ``u = -K xi`` equals (12), at every step."""
    from toolkit.truth.riccati import cost_to_go, q_value

    sol = backward_riccati(paper_scenario.problem)
    xi = rng.standard_normal((paper_scenario.steps, 2))
    u = -np.einsum("kij,kj->ki", sol.K, xi)
    np.testing.assert_allclose(q_value(sol.H, xi, u), cost_to_go(sol.P[:-1], xi), rtol=1e-10)

"""The critics: equations checked step by step, then convergence to the DARE gain where the answer is known."""

from dataclasses import replace

import numpy as np
import pytest

from reference import next_features_map

from toolkit.critics.basis import QuadraticBasis
from toolkit.critics.lstdq import LSTDQCritic
from toolkit.model.augmented import augment
from toolkit.model.environment import constant_environment
from toolkit.study.metrics import relative_error
from toolkit.study.run import run
from toolkit.truth.riccati import frozen_dare


def test_lstdq_kernel_equals_the_batch_lstdq_solution(rng):
    """theta = (sum lam^(k-i) phi_i (phi_i - psi_i(K))' + mu I)^-1 (sum lam^(k-i) phi_i g_i + mu theta_prev)."""
    l, m, lam, reg = 2, 1, 0.9, 1e-6
    crit = LSTDQCritic(l, m, batch=1, forgetting=lam, reg=reg, require_h_pd=False, max_gain_step=np.inf)
    basis = QuadraticBasis(l, m)
    data = []
    for k in range(12):
        eta, f, eta_next = rng.standard_normal((1, l)), rng.standard_normal((1, m)), rng.standard_normal((1, l))
        g = rng.random(1)
        data.append((basis.features(np.concatenate([eta, f], 1))[0], eta_next[0], g[0]))
        K, theta_prev = crit.K.copy(), crit.theta.copy()
        crit.observe(k, eta, f, g, eta_next, True)
        T = next_features_map(basis, K)[0]
        w = lam ** (k - np.arange(k + 1))
        Phi = np.array([d[0] for d in data])
        Psi = np.array([T @ np.outer(d[1], d[1]).ravel() for d in data])
        G = np.array([d[2] for d in data])
        gram = (Phi.T * w) @ Phi
        mu = reg * np.trace(gram) / basis.size
        lhs = (Phi.T * w) @ (Phi - Psi) + mu * np.eye(basis.size)
        theta = np.linalg.solve(lhs, (Phi.T * w) @ G + mu * theta_prev[0])
        np.testing.assert_allclose(crit.theta[0], theta, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("Ae,Be", [(0.9636, -0.0909), (0.6, -1.0)])
def test_lstdq_converges_to_the_dare_gain_on_a_time_invariant_environment(paper_scenario, Ae, Be):
    env = constant_environment(Ae, Be, 1500)
    sc = replace(paper_scenario, env=env, problem=augment(env, paper_scenario.ref, paper_scenario.weights))
    res = run(sc, "critic", seeds=(0, 1))
    K_dare = frozen_dare(sc.problem.A[0], sc.problem.B[0], sc.problem.S, sc.problem.R).K
    for b in range(2):
        err = relative_error(res.trace.K[-1, b], K_dare)
        assert err < 1e-8  # exact data (no measurement noise): policy iteration reaches the DARE gain
        assert res.diagnostics[b]["watchdog_step"] is None


def test_paper_critic_converges_slowly_on_a_time_invariant_environment(episodic_scenario):
    """The faithful critic is value iteration in disguise: it gets there, in thousands of steps
    (with the episodic re-triggering that keeps p excited)."""
    env = constant_environment(0.9636, -0.0909, 20000)
    sc = replace(episodic_scenario, env=env, problem=augment(env, episodic_scenario.ref, episodic_scenario.weights))
    res = run(sc, "paper", seeds=(0,), params={"forgetting": 0.99, "rho0": 100.0, "rho1": 1e-3, "h0_scale": 1.0},
              noise=0.1)  # the settings this test was written for (the defaults are now tuned)
    K_dare = frozen_dare(sc.problem.A[0], sc.problem.B[0], sc.problem.S, sc.problem.R).K
    err = relative_error(res.trace.K[:, 0], K_dare)
    assert err[1000] > 0.5  # not learned after 1000 steps
    assert err[-1] < 0.01  # learned after 20000


def test_watchdog_falls_back_to_the_safe_policy(paper_scenario):
    """A critic made to learn garbage (PD check off, no trust region, tiny memory) trips the watchdog,
    says where and why, and the run finishes on the initial gain instead of diverging."""
    res = run(paper_scenario, "paper", seeds=(0,), noise=0.3,
              params={"forgetting": 0.5, "require_h_pd": False, "watchdog": 2.0})
    diag = res.diagnostics[0]
    assert diag["watchdog_step"] is not None
    assert "exceeded" in diag["watchdog_reason"]
    k = diag["watchdog_step"]
    assert np.all(res.trace.K[k + 1:, 0] == 0.0)  # K0 of H0 = I
    assert np.all(np.isfinite(res.trace.x))


def test_rejected_estimates_are_reported(paper_scenario):
    """Lemma 2's check rejects the early estimates (the data do not yet excite every monomial): each
    rejection is counted, and the first is named with its step and reason."""
    res = run(paper_scenario, "lstdq", seeds=(0, 1, 2))  # the LSTD-Q critic (the default before issue 11)
    for diag in res.diagnostics:
        assert diag["rejected_updates"] == diag["h_not_pd_steps"]  # every rejection here is Lemma 2's
    rejected = [d for d in res.diagnostics if d["rejected_updates"]]
    assert rejected, "expected at least one seed with a rejected early estimate"
    for diag in rejected:
        assert diag["first_rejection_reason"].startswith("estimated H is not positive definite")
        assert isinstance(diag["first_rejection_step"], int) and diag["first_rejection_step"] < 50


@pytest.mark.parametrize("method", ["critic", "paper", "indirect"])
def test_a_non_finite_measurement_is_refused(paper_scenario, method):
    from toolkit.critics.registry import make as make_method
    from toolkit.errors import InputError
    from toolkit.truth.ground_truth import cached_ground_truth
    crit = make_method(method, paper_scenario, cached_ground_truth(paper_scenario.problem), 1, {})
    eta, f, g = np.array([[0.4, 0.4]]), np.array([[0.1]]), np.array([0.3])
    with pytest.raises(InputError, match=r"measurement eta\(k\+1\).*step 7.*finite"):
        crit.observe(7, eta, f, g, np.array([[np.nan, 0.396]]), True)


def test_a_run_in_chunks_equals_the_run_in_one_piece(episodic_scenario):
    """simulate_chunks (the constant-memory long run) continues state, reference and noise exactly."""
    from toolkit.critics.registry import make as make_method
    from toolkit.engine.noise import exploration_noise
    from toolkit.engine.stepwise import simulate, simulate_chunks
    from toolkit.model.environment import paper_profile
    from toolkit.model.scenarios import build_scenario
    sc = build_scenario("episodic", steps=1000)
    whole = simulate(sc.problem, sc.env, sc.ref, make_method("critic", sc, None, 2, {}), sc.x0,
                     exploration_noise([3, 4], 1000, 1, 0.1).transpose(1, 0, 2))
    method = make_method("critic", sc, None, 2, {})
    parts = list(simulate_chunks(lambda s, n: paper_profile(n, start=s), sc.ref, sc.weights, method, sc.x0, 1000,
                                 [3, 4], 0.1, chunk=256))
    np.testing.assert_array_equal(np.concatenate([t.x for *_, t in parts]), whole.x)
    np.testing.assert_array_equal(np.concatenate([t.K for *_, t in parts]), whole.K)

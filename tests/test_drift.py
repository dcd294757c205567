"""The drift critic (issue 11) in rungs: closed forms of its estimator on synthetic data (a frozen
system, the moments' time shift, a Q-function linear in time), its change detector on the paper's
profile and on the abrupt one, the per-step path against the fused ensemble, its exploration hook,
its settings, and the issue's targets on a few seeds."""

from pathlib import Path

import numpy as np
import pytest

from toolkit.critics import registry
from toolkit.critics.basis import QuadraticBasis
from toolkit.critics.drift import DriftCritic
from toolkit.critics.lstdq import LSTDQCritic
from toolkit.engine.noise import exploration_noise
from toolkit.errors import InputError
from toolkit.model.environment import abrupt_profile, from_csv
from toolkit.model.scenarios import build_scenario
from toolkit.study.run import run
from toolkit.truth.riccati import frozen_dare

ENV_ABRUPT = str(Path(__file__).resolve().parents[1] / "envs" / "abrupt.csv")
L, M, N_X = 2, 1, 1  # eta = [x; p], f scalar
QUIET = dict(fast_steps=0, first_improve=10 ** 9, cd_warm=10 ** 9)  # the drift estimator alone, K fixed, no detector


def _feed(critic, etas, fs, gs, nexts, steps):
    for k, eta, f, g, nxt in zip(steps, etas, fs, gs, nexts):
        critic.observe(int(k), eta[None], f[None], np.array([g]), nxt[None], True)


def _frozen_data(rng, count):
    Ae, Be, U = 0.96, -0.09, 0.99
    A = np.array([[Ae, 0.0], [0.0, U]])
    B = np.array([[Be], [0.0]])
    S = np.array([[1.0, -1.0], [-1.0, 1.0]])
    R = np.array([[0.2]])
    etas = rng.standard_normal((count, L))
    fs = rng.standard_normal((count, M))
    nexts = etas @ A.T + fs @ B.T  # (48)
    gs = np.einsum("ki,ij,kj->k", etas, S, etas) + np.einsum("ki,ij,kj->k", fs, R, fs)  # (51)
    return A, B, S, R, etas, fs, gs, nexts


def test_frozen_system_gives_theta1_zero_and_the_lstdq_theta(rng):
    """Noise-free data of a frozen system under the policy K = 0: the drift estimator finds no drift
    (theta1 = 0) and the Q-function of that policy, as LSTD-Q does and as the Lyapunov equation gives."""
    A, B, S, R, etas, fs, gs, nexts = _frozen_data(rng, 120)
    drift = DriftCritic(L, M, N_X, reg=0.0, reg_drift=0.0, **QUIET)
    lstdq = LSTDQCritic(L, M, reg=0.0, gain_limit=1e-12)  # every improvement rejected: K stays 0
    _feed(drift, etas, fs, gs, nexts, range(len(gs)))
    _feed(lstdq, etas, fs, gs, nexts, range(len(gs)))
    # closed form: P = S + A' P A (the value of K = 0), H = diag(S, R) + [A B]' P [A B]   (14)-(15)
    P = np.linalg.solve(np.eye(L * L) - np.kron(A.T, A.T), S.ravel()).reshape(L, L)
    AB = np.hstack([A, B])
    H = np.block([[S, np.zeros((L, M))], [np.zeros((M, L)), R]]) + AB.T @ P @ AB
    theta_exact = QuadraticBasis(L, M).theta_from_h(H)
    p = theta_exact.size
    np.testing.assert_allclose(drift.theta[0, :p], theta_exact, rtol=1e-8)
    np.testing.assert_allclose(drift.theta[0, p:], 0.0, atol=1e-8 * np.abs(theta_exact).max())
    np.testing.assert_allclose(drift.theta[0, :p], lstdq.theta[0], rtol=1e-8)
    assert np.all(drift.K == 0.0)


def test_the_binomial_time_shift_equals_the_moments_recomputed(rng):
    """The moments moved step by step (tau <- tau - delta, forgetting (39)), across a skipped step (a
    re-trigger), equal sum_i w_i lambda^(k-i) tau_i^a phi_i phi_i' recomputed from the samples."""
    A, B, S, R, etas, fs, gs, nexts = _frozen_data(rng, 40)
    steps = np.array([k if k < 20 else k + 1 for k in range(40)])  # step 20 is a re-trigger: not learned from
    lam = 0.9
    critic = DriftCritic(L, M, N_X, forgetting=lam, **QUIET)
    _feed(critic, etas, fs, gs, nexts, steps)
    basis = QuadraticBasis(L, M)
    z = np.hstack([etas, fs])
    phi = basis.features(z)
    chi = np.stack([nexts[:, c] * nexts[:, e] for c in range(L) for e in range(c, L)], axis=1)
    w = (np.sum(z * z, axis=1) + critic.settings.w_eps) ** -critic.settings.w_pow
    k = steps[-1]
    delta = 1 - lam
    tau = (steps - k) * delta
    decay = w * lam ** (k - steps)
    for a in range(3):
        np.testing.assert_allclose(critic.state.mom[0, a], np.einsum("i,ij,ik->jk", decay * tau ** a, phi, phi),
                                   rtol=1e-11, atol=1e-14)
        np.testing.assert_allclose(critic.state.cmom[0, a], np.einsum("i,ij,ik->jk", decay * tau ** a, phi, chi),
                                   rtol=1e-11, atol=1e-14)
    for a in range(2):
        np.testing.assert_allclose(critic.state.gmom[0, a], np.einsum("i,ij,i->j", decay * tau ** a, phi, gs),
                                   rtol=1e-11, atol=1e-14)


def test_a_q_function_linear_in_time_is_recovered_exactly(rng):
    """Synthetic samples whose Bellman equation (21) holds for theta(t) = c0 + t c1 (a drifting Q):
    at step k the estimator gives theta0 = theta(k) and theta1 = c1 / delta (tau = (t - k) delta)."""
    basis = QuadraticBasis(L, M)
    H0 = np.array([[3.0, -2.0, 0.5], [-2.0, 2.5, -0.4], [0.5, -0.4, 1.2]])
    H1 = np.array([[0.01, 0.004, -0.002], [0.004, -0.006, 0.001], [-0.002, 0.001, 0.003]])
    c0, c1 = basis.theta_from_h(H0), basis.theta_from_h(H1)
    count = 80
    etas = rng.standard_normal((count, L))
    fs = rng.standard_normal((count, M))
    nexts = rng.standard_normal((count, L))  # any successor: (21) is a linear equation in theta
    zn = np.hstack([nexts, np.zeros((count, M))])  # the policy K = 0 acts at the next step
    t = np.arange(count, dtype=float)
    gs = (np.einsum("ij,ij->i", basis.features(np.hstack([etas, fs])), c0 + t[:, None] * c1)
          - np.einsum("ij,ij->i", basis.features(zn), c0 + (t[:, None] + 1) * c1))  # (21)/(38)
    lam = 0.95
    critic = DriftCritic(L, M, N_X, forgetting=lam, reg=0.0, reg_drift=0.0, **QUIET)
    _feed(critic, etas, fs, gs, nexts, range(count))
    p = basis.size
    k = count - 1
    np.testing.assert_allclose(critic.theta[0, :p], c0 + k * c1, rtol=1e-7)
    np.testing.assert_allclose(critic.theta[0, p:], c1 / (1 - lam), rtol=1e-6)


@pytest.mark.parametrize("ratio, false_alarms", [(400.0, 0), (None, 3)])
def test_the_detector_is_silent_on_episodic_and_fires_within_3_steps_of_each_abrupt_change(ratio, false_alarms):
    """At the side study's ratio 400 the detector never fires on (53) (nominal peaks 75-140 times the
    scale, changes 1e3-1e8: docs/studies/critic11.md); the default 133.1 (benchmarks/calibration/drift_gates,
    which weighed a false alarm's cost, a reset and 20 steps of raised exploration, against the gates)
    fires at most 3 times in a 26000-step run, and at both abrupt changes."""
    seeds = (0, 1, 2)
    params = {} if ratio is None else {"cd_ratio": ratio}
    quiet = run(build_scenario("episodic"), "drift", seeds=seeds, traces=False, params=params)
    assert all(d["changes_detected"] <= false_alarms for d in quiet.diagnostics), quiet.diagnostics
    if ratio is None:
        return
    abrupt = run(build_scenario("episodic", env_file=ENV_ABRUPT), "drift", seeds=seeds, traces=False, params=params)
    for d in abrupt.diagnostics:
        steps = d["first_and_last_change_steps"]
        assert d["changes_detected"] == 2, steps
        # the damping changes at step 2000 (Ae(2000) moves x(2000) to x(2001)) and at 4000
        assert 2000 <= steps[0] <= 2002 and 4000 <= steps[1] <= 4002, steps


def test_the_abrupt_file_is_the_abrupt_profile():
    env, file = abrupt_profile(), from_csv(ENV_ABRUPT)
    assert np.array_equal(env.Ae, file.Ae) and np.array_equal(env.Be, file.Be)
    assert env.steps == 6000
    d = -0.01 / env.Be[:, 0, 0]  # the damping, recovered from Be = -0.01 / d
    assert d[2000] / d[1999] == pytest.approx(0.25, rel=1e-3) and d[4000] / d[3999] == pytest.approx(4.0, rel=1e-3)


def test_per_step_path_and_fused_ensemble_agree(tmp_path):
    """As for the package's other critics (tests/test_protocol.py): seed s of a fused block gives the
    metrics of the per-step run, to 1e-12, the detector's re-trigger bookkeeping and the exploration
    factor included (the abrupt profile, cut to 4400 steps, has both changes)."""
    env = abrupt_profile(4400)
    path = tmp_path / "abrupt4400.csv"
    path.write_text("Ae,Be\n" + "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in zip(env.Ae[:, 0, 0], env.Be[:, 0, 0])))
    sc = build_scenario("episodic", env_file=str(path))
    traced = run(sc, "drift", seeds=(0, 1, 2))
    fused = run(sc, "drift", seeds=(0, 1, 2), traces=False, block=2)
    for a, b in zip(traced.metrics, fused.metrics):
        for key, value in a.items():
            if isinstance(value, float):
                assert b[key] == pytest.approx(value, rel=1e-12, abs=0.0), key
            else:
                assert b[key] == value, key
    assert [d["first_and_last_change_steps"] for d in traced.diagnostics] == [d["first_and_last_change_steps"] for d in fused.diagnostics]
    assert all(d["changes_detected"] == 2 for d in traced.diagnostics)


def test_the_critic_decides_its_exploration_and_the_run_sigma_scales_it():
    sc = build_scenario("episodic", steps=700)
    sigma = registry.spec("drift").default_noise
    xi = exploration_noise([0], sc.steps, 1, 1.0)[0, :, 0]
    base = run(sc, "drift", seeds=(0,))
    se = DriftCritic(L, M, N_X).settings
    factor = base.trace.e[:, 0, 0] / (sigma * xi)
    start = se.explore_start_steps
    np.testing.assert_allclose(factor[:start], se.explore_start, rtol=1e-12)  # explore_start at first
    assert 1.0 < factor[-1] < factor[start + 10] < se.explore_info  # then decaying from explore_info to the floor
    double = run(sc, "drift", seeds=(0,), noise=2 * sigma)
    np.testing.assert_array_equal(double.trace.e, 2 * base.trace.e)  # no detection: the same schedule, twice the sigma
    # a method without a schedule applies the noise as drawn, bit for bit
    lstdq = run(sc, "lstdq", seeds=(0,))
    np.testing.assert_array_equal(lstdq.trace.e, exploration_noise([0], sc.steps, 1, 0.1).transpose(1, 0, 2))


@pytest.mark.parametrize("name, value", [("forgetting", 1.5), ("forgetting", 0.0), ("explore_half", 0.0),
                                         ("explore_start", -1.0), ("sweeps", 0), ("solve_every", 2.5),
                                         ("cd_keep", 2.0), ("drift", 0.5), ("w_pow", 4.0), ("cd_ratio", 0.5),
                                         ("prior_step", 10 ** 6), ("prior_step", -2), ("first_improve", 0)])
def test_every_setting_is_checked_and_the_error_names_it(paper_scenario, name, value):
    with pytest.raises(InputError, match=name):
        registry.check_params("drift", paper_scenario, {name: value})


def test_the_nominal_prior_starts_from_the_dare_gain_of_that_step(paper_scenario):
    pb = paper_scenario.problem
    critic = registry.make("drift", paper_scenario, None, 1, {"prior_step": 0})
    K_dare = frozen_dare(pb.A[0], pb.B[0], pb.S, pb.R).K
    np.testing.assert_allclose(critic.K[0], K_dare, rtol=1e-9)
    assert np.all(registry.make("drift", paper_scenario, None, 1, {}).K == 0.0)  # off by default


# --- the issue's targets, on a few seeds (benchmarks/issue11.py measures all 20) -----------------

def _targets(sc, seeds, late=None, changes=()):
    cost_opt = run(sc, "lqr", seeds=(0,), noise=0.0).metrics[0]["cost"]
    res = run(sc, "drift", seeds=seeds)
    after = np.arange(sc.steps) >= sc.spec.warmup
    out = []
    for s, m in zip(res.scores, res.metrics):
        e1, e2, sub = (np.asarray(a) for a in s[:3])
        row = dict(cost_ratio=m["cost"] / cost_opt, K1_med=np.median(e1[after]),
                   K1_p95=np.percentile(e1[after], 95, method="inverted_cdf"), K2_med=np.median(e2[after]),
                   settle=m["settle_step"], unstable=int(np.sum(~np.isfinite(sub))))
        if late is not None:
            row["K2_late"] = np.median(e2[late[0]:late[1] + 1])
        row["relearn"] = []
        for ch in changes:
            bad = np.nonzero(~(e1[ch:ch + 1000] < 0.05))[0]
            row["relearn"].append(0 if bad.size == 0 else int(bad[-1] + 1))
        out.append(row)
    return out


def test_issue11_targets_on_episodic():
    rows = _targets(build_scenario("episodic"), (0, 1, 2))
    assert np.median([r["cost_ratio"] for r in rows]) <= 1.05  # target; measured 1.021 over 20 seeds
    assert np.median([r["K1_med"] for r in rows]) <= 0.005
    assert all(r["K1_p95"] <= 0.02 for r in rows)
    assert np.median([r["K2_med"] for r in rows]) <= 0.01  # all scored steps, not only the excited ones
    assert sum(r["unstable"] for r in rows) == 0
    assert np.median([r["settle"] for r in rows]) <= 300


def test_issue11_targets_on_paper_and_its_long_run():
    rows = _targets(build_scenario("paper"), (0, 1, 2))
    assert np.median([r["cost_ratio"] for r in rows]) <= 2.0  # the transient from K = 0 included
    assert np.median([r["settle"] for r in rows]) <= 25
    long = _targets(build_scenario("paper", steps=2600), (0, 1, 2), late=(1500, 2599))
    assert np.median([r["K2_late"] for r in long]) <= 0.02  # K2 kept while p has decayed


def test_issue11_targets_after_an_abrupt_change():
    rows = _targets(build_scenario("episodic", env_file=ENV_ABRUPT), (0, 1, 2), changes=(2000, 4000))
    assert all(max(r["relearn"]) <= 100 for r in rows), [r["relearn"] for r in rows]
    assert np.median([r["cost_ratio"] for r in rows]) <= 1.1


def test_the_paper_critic_takes_the_same_schedule_and_keeps_its_noise_by_default():
    """Issue 11, item 4: the paper's critic gets the exploration schedule too; its defaults leave the
    noise as drawn (bit for bit), a schedule multiplies it, in the per-step path and the ensemble alike."""
    sc = build_scenario("episodic", steps=800)
    sigma = registry.spec("paper").default_noise
    drawn = exploration_noise([0, 1], sc.steps, 1, sigma).transpose(1, 0, 2)
    assert np.array_equal(run(sc, "paper", seeds=(0, 1)).trace.e, drawn)
    params = dict(explore_start=2.0, explore_start_steps=5, explore_info=0.5, explore_half=50.0)
    traced = run(sc, "paper", seeds=(0, 1), params=params)
    np.testing.assert_allclose(traced.trace.e[:5], 2.0 * drawn[:5], rtol=1e-15)
    assert np.all(np.abs(traced.trace.e[100:]) < np.abs(drawn[100:]))  # decays below the run's sigma (info < 1)
    fused = run(sc, "paper", seeds=(0, 1), params=params, traces=False)
    for a, b in zip(traced.metrics, fused.metrics):
        assert b["cost"] == pytest.approx(a["cost"], rel=1e-12) and b["cost_lqr"] == pytest.approx(a["cost_lqr"], rel=1e-12)

"""The certificate of a time-varying closed loop (issue 21): closed forms, brute-force transition
products, the LMI cross-check with cvxpy and Clarabel, and the two counter-examples to the frozen check."""

import numpy as np
import pytest

from toolkit.errors import InputError
from toolkit.truth.certificate import certify_gains, certify_schedule
from toolkit.truth.lyapunov import lyapunov_certificate, lyapunov_sequence, terminal_weight
from toolkit.truth.slow_variation import slow_variation
from toolkit.truth.transition import closed_loop_schedule, monodromy, transition_growth


def transitions(A):
    """Every ``|Phi(k, j)|_2``, k > j, by brute force (O(N^2) products): {(j, k): norm}."""
    N = A.shape[0]
    out = {}
    for j in range(N):
        P = np.eye(A.shape[1])
        for k in range(j + 1, N + 1):
            P = A[k - 1] @ P
            out[(j, k)] = np.linalg.norm(P, 2)
    return out


def rotating(omega, steps, M=((0.5, 2.0), (0.0, 0.5))):
    """``A_cl(k) = R(k omega) M R(k omega)'``: every frozen loop has M's eigenvalues (0.5), and the loop's
    state in the rotating frame obeys ``w(k+1) = R(-omega) M w(k)``."""
    M = np.array(M)
    out = []
    for k in range(steps):
        c, s = np.cos(k * omega), np.sin(k * omega)
        R = np.array([[c, -s], [s, c]])
        out.append(R @ M @ R.T)
    return np.array(out)


# --- the counter-examples of the docs (docs/topics/certificate.md) -------------------------------

def counter_example_environment(steps=200, omega=np.pi / 2):
    """A 2-D environment whose stiffness direction turns by omega each step, ``Ae = R A0 R'``, ``Be = 0.1 I``,
    under the gains ``K1 = R (4 I) R'``: each frozen loop is ``R [[0.5, 2], [0, 0.5]] R'`` (radius 0.5)."""
    A0 = np.array([[0.9, 2.0], [0.0, 0.9]])
    Ae, K1 = [], []
    for k in range(steps):
        c, s = np.cos(k * omega), np.sin(k * omega)
        R = np.array([[c, -s], [s, c]])
        Ae.append(R @ A0 @ R.T)
        K1.append(R @ (4.0 * np.eye(2)) @ R.T)
    return np.array(Ae), np.broadcast_to(0.1 * np.eye(2), (steps, 2, 2)).copy(), np.array(K1)


def test_frozen_stable_loop_whose_state_grows_is_not_certified():
    Ae, Be, K1 = counter_example_environment()
    A = closed_loop_schedule(Ae, Be, K1)
    c = certify_gains(Ae, Be, K1)
    assert c.frozen_unstable_steps == 0 and c.frozen_max_radius == pytest.approx(0.5)  # the frozen check passes
    x = np.array([1.0, 0.0])
    for k in range(200):
        x = A[k] @ x
    assert np.linalg.norm(x) > 1e40  # the state grows: |w(k+1)| ~ 1.866 |w(k)| in the rotating frame
    assert not c.certified and not c.transition.contracts and c.agrees
    assert not c.slow.holds  # Desoer's condition warns that the frozen check cannot be trusted here
    assert c.transition.final_growth == pytest.approx(np.log(np.linalg.norm(np.linalg.multi_dot(A[::-1]), 2)), rel=1e-9)


def test_frozen_unstable_step_between_contracting_ones_is_certified():
    A = np.array([np.diag([0.5, 0.6])] * 100)
    A[40] = [[1.5, 0.0], [0.3, 0.5]]  # one frozen loop with radius 1.5
    c = certify_schedule(A)
    assert c.frozen_unstable_steps == 1 and c.frozen_first_unstable_step == 40
    assert c.certified and c.transition.contracts and c.agrees
    pairs = transitions(A)
    peak = max(pairs.values())
    assert c.transition.peak == pytest.approx(peak, rel=1e-12)  # L <= peak_length: the exact max over all pairs
    for (j, k), v in pairs.items():
        assert v <= c.lyapunov.bound(k - j) * (1 + 1e-12)


def test_monodromy_of_the_periodic_counter_example_is_exact():
    A = rotating(np.pi / 2, 40)  # period 4
    m = monodromy(A, 4)
    assert m.periodic
    assert m.spectral_radius == pytest.approx(np.max(np.abs(np.linalg.eigvals(A[3] @ A[2] @ A[1] @ A[0]))), rel=1e-12)
    w = np.array([[0.0, 1.0], [-1.0, 0.0]]) @ np.array([[0.5, 2.0], [0.0, 0.5]])  # R(-pi/2) M
    assert m.rate == pytest.approx(np.max(np.abs(np.linalg.eigvals(w))), rel=1e-12) and not m.stable
    assert not monodromy(A, 3).periodic


# --- closed forms --------------------------------------------------------------------------------

def test_scalar_constant_loop_closed_forms():
    a, N = 0.8, 50
    c = certify_schedule(np.full((N, 1, 1), a))
    ly = c.lyapunov
    assert ly.c1 == pytest.approx(1 / (1 - a * a), rel=1e-12) and ly.c2 == pytest.approx(1 / (1 - a * a), rel=1e-12)
    assert ly.constant == pytest.approx(1.0) and ly.rate == pytest.approx(a, rel=1e-12)  # exact for n = 1
    t = c.transition
    assert t.window == 1 and t.contraction == pytest.approx(a) and t.peak == pytest.approx(a)
    assert t.final_growth == pytest.approx(N * np.log(a), rel=1e-12)
    assert c.slow.holds and c.slow.delta == pytest.approx(0.0, abs=1e-12)


def test_scalar_unstable_loop_is_not_certified():
    c = certify_schedule(np.full((400, 1, 1), 1.01))
    assert not c.certified and not c.transition.contracts and c.frozen_unstable_steps == 400


def test_lyapunov_recursion_residual_and_extremes(rng):
    A = 0.4 * rng.standard_normal((60, 3, 3))
    P = lyapunov_sequence(A)
    for k in range(60):
        np.testing.assert_allclose(P[k], A[k].T @ P[k + 1] @ A[k] + np.eye(3), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P[60], terminal_weight(A[-1], 1.0))
    ly = lyapunov_certificate(A)
    eig = np.linalg.eigvalsh(P)
    assert ly.c2 == pytest.approx(eig.max(), rel=1e-10) and ly.c1 == pytest.approx(max(eig.min(), 1.0), rel=1e-10)


@pytest.mark.parametrize("seed", range(6))
def test_window_contraction_and_bounds_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    N, n = 70, 2
    A = rng.standard_normal((N, n, n)) * rng.uniform(0.3, 0.8)
    pairs = transitions(A)
    t = transition_growth(A, max_window=32)
    worst = max(v for (j, k), v in pairs.items() if k - j == t.window)
    assert t.contraction == pytest.approx(worst, rel=1e-10)
    for L, theta in t.contractions.items():
        assert theta == pytest.approx(max(v for (j, k), v in pairs.items() if k - j == L), rel=1e-10)
    ly = lyapunov_certificate(A, max_window=32)
    for (j, k), v in pairs.items():
        assert v <= ly.bound(k - j) * (1 + 1e-10)
        if t.contracts:
            assert v <= t.constant * t.rate ** (k - j) * (1 + 1e-10)
    if ly.certified:  # the proof implies the exact contraction
        assert t.contracts


def test_slow_variation_holds_for_a_slowly_turning_loop_and_its_bound_holds():
    A = rotating(0.002, 300, M=((0.5, 0.5), (0.0, 0.6)))
    sv = slow_variation(A)
    assert sv.frozen_stable and sv.holds and sv.variation == pytest.approx(np.linalg.norm(A[1] - A[0], 2), rel=1e-9)
    c = certify_schedule(A)
    assert c.certified
    for (j, k), v in transitions(A[:80]).items():
        assert v <= sv.constant * sv.rate ** (k - j) * (1 + 1e-10)


# --- input at the door ---------------------------------------------------------------------------

def test_bad_shapes_and_values_are_named():
    Ae, Be, K1 = np.zeros((5, 2, 2)), np.zeros((5, 2, 1)), np.zeros((5, 1, 2))
    with pytest.raises(InputError, match=r"K1: expected shape \(5, 1, 2\)"):
        closed_loop_schedule(Ae, Be, np.zeros((4, 1, 2)))
    with pytest.raises(InputError, match=r"Be: expected shape \(5, 2, m\)"):
        closed_loop_schedule(Ae, np.zeros((5, 3, 1)), K1)
    bad = K1.copy()
    bad[2, 0, 1] = np.nan
    with pytest.raises(InputError, match="K1: expected finite numbers"):
        closed_loop_schedule(Ae, Be, bad)
    with pytest.raises(InputError, match=r"A_cl: expected shape \(N, n, n\)"):
        certify_schedule(np.zeros((3, 2, 1)))
    with pytest.raises(InputError, match="period: expected at most"):
        monodromy(np.zeros((3, 2, 2)), 4)
    with pytest.raises(InputError, match=r"U: expected shape \(1, 1\)"):
        certify_gains(Ae, Be, np.zeros((5, 1, 3)), U=np.eye(2))


# --- the LMI cross-check: A' P(k+1) A - P(k) <= -Q per step, cvxpy with Clarabel ------------------

def lmi_least_c2(A, P_N, cap=None):
    """``min t`` s.t. ``A(k)' P(k+1) A(k) - P(k) <= -I``, ``P(N) >= P_N``, ``P(k) <= t I`` (and ``t <= cap``),
    by cvxpy with Clarabel."""
    cp = pytest.importorskip("cvxpy")
    N, n = A.shape[:2]
    P = [cp.Variable((n, n), symmetric=True) for _ in range(N + 1)]
    t = cp.Variable()
    cons = [P[N] >> P_N]
    for k in range(N):
        M = A[k].T @ P[k + 1] @ A[k] - P[k] + np.eye(n)
        cons.append(0.5 * (M + M.T) << 0)
        cons.append(P[k] << t * np.eye(n))
    cons.append(P[N] << t * np.eye(n))
    if cap is not None:
        cons.append(t <= cap)
    prob = cp.Problem(cp.Minimize(t), cons)
    prob.solve(solver="CLARABEL")
    return prob.status, t.value


@pytest.mark.parametrize("steps", [50, 500])
def test_lmi_least_bound_equals_the_recursion(steps):
    """The recursion's P is the least solution of the per-step LMIs: the LMI optimum is its c2."""
    A = rotating(0.01, steps, M=((0.6, 0.8), (0.0, 0.7)))
    A[steps // 3] = [[1.3, 0.0], [0.2, 0.4]]  # a frozen-unstable step inside
    ly = lyapunov_certificate(A)
    status, t = lmi_least_c2(A, terminal_weight(A[-1], 1.0))
    assert status == "optimal"
    assert t == pytest.approx(ly.c2, rel=1e-5)  # Clarabel's default tolerances are 1e-8 relative gaps


def test_lmi_cannot_bound_the_growing_counter_example():
    Ae, Be, K1 = counter_example_environment(steps=60)
    A = closed_loop_schedule(Ae, Be, K1)
    ly = lyapunov_certificate(A)
    assert not ly.certified and ly.c2 > 1e20  # the loop grows by 1.866 per step: 1.866^60 ~ 1e16
    # no Lyapunov certificate with P(k) <= 1e6 I exists (with the bound of the recursion it does)
    assert lmi_least_c2(A, terminal_weight(A[-1], 1.0), cap=1e6)[0] == "infeasible"
    A_short = A[:8]  # over 8 steps the growth is modest and the LMI optimum is again the recursion's c2
    status, t = lmi_least_c2(A_short, terminal_weight(A_short[-1], 1.0))
    assert status == "optimal" and t == pytest.approx(lyapunov_certificate(A_short).c2, rel=1e-5)


# --- occ certify ----------------------------------------------------------------------------------

def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows))
    return str(path)


def test_occ_certify_exit_codes(tmp_path, capsys):
    from toolkit.cli import main

    Ae, Be, K1 = counter_example_environment(steps=120)
    env_cols = ["Ae_1_1", "Ae_1_2", "Ae_2_1", "Ae_2_2", "Be_1_1", "Be_1_2", "Be_2_1", "Be_2_2"]
    k_cols = ["K1_1_1", "K1_1_2", "K1_2_1", "K1_2_2"]
    env = _write(tmp_path / "env.csv", env_cols, [Ae[k].ravel().tolist() + Be[k].ravel().tolist() for k in range(120)])
    grow = _write(tmp_path / "grow.csv", k_cols, [K1[k].ravel().tolist() for k in range(120)])
    assert main(["certify", "--env-file", env, "--gains", grow, "--period", "4", "--out", str(tmp_path / "o")]) == 1
    out = capsys.readouterr().out
    assert "NOT certified" in out and "0 unstable steps" in out and "spectral radius 12.12" in out
    import json

    data = json.loads((tmp_path / "o" / "certificate.json").read_text())
    assert data["certified"] is False and data["frozen_unstable_steps"] == 0 and data["monodromy"]["periodic"]
    # the converse: a contracting environment, one step's gain makes the frozen loop unstable
    cenv = _write(tmp_path / "cenv.csv", env_cols, [[0.5, 0.0, 0.0, 0.6, 1.0, 0.0, 0.0, 1.0]] * 100)
    rows = [[0.0, 0.0, 0.0, 0.0]] * 100
    rows[40] = [-1.0, 0.0, -0.3, 0.1]
    assert main(["certify", "--env-file", cenv, "--gains", _write(tmp_path / "c.csv", k_cols, rows)]) == 0
    assert "certified" in capsys.readouterr().out
    # bad input: the wrong length, a missing column, a U that does not match K2
    short = _write(tmp_path / "short.csv", k_cols, [K1[k].ravel().tolist() for k in range(119)])
    assert main(["certify", "--env-file", env, "--gains", short]) == 2
    assert "expected one row per step of the environment (120 rows), got 119" in capsys.readouterr().err
    missing = _write(tmp_path / "missing.csv", k_cols[:3], [K1[k].ravel().tolist()[:3] for k in range(120)])
    assert main(["certify", "--env-file", env, "--gains", missing]) == 2
    assert "missing ['K1_2_2']" in capsys.readouterr().err
    assert main(["certify", "--env-file", env, "--gains", grow, "--U", "[[1, 0], [0, 1]]"]) == 2
    assert "K2 columns" in capsys.readouterr().err


def test_occ_certify_reads_a_trace(tmp_path, capsys):
    """A ``trace.csv`` of ``occ simulate`` is both an environment file and a gains file."""
    from toolkit.cli import main

    out = tmp_path / "run"
    assert main(["simulate", "--method", "lqr", "--out", str(out), "--no-progress"]) == 0
    trace = str(out / "trace.csv")
    assert main(["certify", "--env-file", trace, "--gains", trace, "--U", "0.99"]) == 0
    text = capsys.readouterr().out
    assert "500 steps, n = 1: certified" in text
    import json

    summary = json.loads((out / "summary.json").read_text())  # the same certificate in summary.json
    cert = summary["certificate"]
    assert cert["certified"] is True and cert["agrees"] is True and cert["reference_spectral_radius"] == 0.99
    assert cert["frozen_unstable_steps"] == summary["unstable_steps"] == 0
    assert set(cert["worst_window"]) == {"start", "length", "contraction"} and 0 < cert["rate"] < 1


def test_verify_and_sweep_rows_carry_the_certificate(tmp_path, capsys):
    from toolkit.cli import main
    from toolkit.study.sweep import read_metrics

    assert main(["verify", "--case", "paper_S1-1_R1-0.2", "--seeds", "2"]) == 0
    out = capsys.readouterr().out
    assert "certified (agree)" in out and "| 2/2 (2), rate <= " in out
    cfg = tmp_path / "sweep.toml"
    cfg.write_text('scenario = "paper"\nmethod = "critic"\nsteps = 300\nseeds = [0, 1]\n[grid]\nnoise = [0.1, 0.3]\n')
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "s"), "--no-progress", "--workers", "1",
                 "--no-figures"]) == 0
    rows = read_metrics(tmp_path / "s" / "metrics.csv")
    assert len(rows) == 4
    for r in rows:
        assert r["certified"] == "True" and r["certificate_agrees"] == "True" and 0 < r["certificate_rate"] < 1
        assert r["frozen_unstable_steps_all"] == 0


# --- the per-step Lyapunov bound: a transient the single-rate bound cannot reach -----------------

def transient_schedule(steps=500, start=130, length=60, base=0.97, up=1.03):
    """``a(k) = base`` but ``up`` for ``length`` steps from ``start``: a learning transient (the paper's
    method, seed 10, on ``paper``: 60 frozen-unstable steps from step 133, radius up to 1.05) that
    grows the state by ``up^length`` before the loop contracts again."""
    a = np.full(steps, base)
    a[start:start + length] = up
    return a[:, None, None]


def test_transient_the_single_rate_bound_misses_is_certified_and_agrees():
    A = transient_schedule()
    c = certify_schedule(A)
    ly = c.lyapunov
    # the single-rate bound sqrt(c2/c1) (1 - q/c2)^(T/2) is still above 1 at the window: c2 = 1141 needs
    # thousands of steps, the run has 500 and the window is 128
    assert ly.uniform_constant * ly.uniform_rate ** ly.max_window > 1.0
    assert c.transition.contracts and c.certified and c.agrees
    assert ly.window == c.transition.window and ly.contraction == pytest.approx(c.transition.contraction, rel=1e-9)
    # n = 1: the per-step bound is exact, so the stated constant is the largest |Phi(k, j)| rate^-(k-j)
    pairs = transitions(A)
    worst = max(v / ly.rate ** (k - j) for (j, k), v in pairs.items())
    assert ly.constant == pytest.approx(max(worst, 1.0), rel=1e-9)
    for (j, k), v in pairs.items():
        assert v <= ly.bound(k - j) * (1 + 1e-10)


def test_per_step_bound_dominates_every_transition(rng):
    """``B(j, k) = sqrt(lambda_max(P(j)) / lambda_min(P(k)) prod (1 - q / lambda_max(P(i))))`` from the
    recursion's own P, against every brute-force ``|Phi(k, j)|`` of a random 3 x 3 schedule and a
    non-normal 2 x 2 transient."""
    from toolkit.truth.lyapunov import step_bounds

    for A in (0.45 * rng.standard_normal((80, 3, 3)),
              np.array([[[x, 0.1], [0.0, 0.9 * x]] for x in transient_schedule(120, 30, 20, 0.94)[:, 0, 0]])):
        for q in (1.0, 0.3):
            eig = np.linalg.eigvalsh(lyapunov_sequence(A, q))
            a, d, S = step_bounds(eig[:, 0], eig[:, -1], q)
            for (j, k), v in transitions(A).items():
                assert v <= np.exp(a[j] - d[k] + S[k] - S[j]) * (1 + 1e-10)
            ly = lyapunov_certificate(A, q=q)
            if ly.certified:
                assert ly.rate < 1.0 and transition_growth(A).contracts
            # the stated bound falls below 1 no later than the single-rate bound sqrt(c2/c1) (1 - q/c2)^(T/2)
            single = np.floor(np.log(ly.c2 / ly.c1) / -np.log1p(-q / ly.c2)) + 1
            assert ly.decay_steps <= single


def test_non_normal_transient_the_bound_reaches_later_than_the_exact_windows():
    """For n > 1 the per-step bound takes each step's worst direction, so it can need a longer window than
    the exact products: a stated disagreement, never a wrong certificate."""
    A = np.array([[[x, 0.1], [0.0, 0.9 * x]] for x in transient_schedule(base=0.95)[:, 0, 0]])
    c = certify_schedule(A)
    assert c.transition.contracts and not c.certified and not c.agrees
    assert certify_schedule(A, max_window=256).certified

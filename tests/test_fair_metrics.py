"""The metrics of the fair reproduction, recomputed from ``trace.csv`` alone by independent code:
``cost`` and ``cost_opt`` (44) (a noise-free LQR loop in plain Python from the trace's ``K_opt``),
the all-steps K2 error, the K1 error against the frozen DARE (python-control's ``dare``) and against
the forward recursion (7) (written here again). Tolerance 1e-6 relative (the issue's), in practice
the values agree to about 1e-12."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from toolkit.cli import main


def _read(path):
    rows = list(csv.DictReader(open(path)))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _pct(v, q):
    return float(np.percentile(v, q, method="inverted_cdf"))


@pytest.mark.parametrize("method", ["paper", "lstdq"])
def test_metrics_agree_with_a_recomputation_from_the_trace(tmp_path, method):
    import control

    out = tmp_path / method
    assert main(["simulate", "--scenario", "paper", "--method", method, "--steps", "200", "--out", str(out),
                 "--no-progress"]) == 0
    t = _read(out / "trace.csv")
    s = json.loads((out / "summary.json").read_text())
    st = s["settings"]
    S1, R1, U, G = (float(np.ravel(st[key])[0]) for key in ("S1", "R1", "U", "G"))
    N, w = len(t["k"]), s["warmup"]
    # cost (44) of the run, and of the noise-free time-varying LQR from the same x(0) and p(0)
    cost = np.sum(S1 * (t["x"] - t["xd"]) ** 2 + R1 * t["f"] ** 2)
    x, p, c_opt = t["x"][0], t["p"][0], 0.0
    for k in range(N):
        f = -t["K1_opt"][k] * x - t["K2_opt"][k] * p  # (50) without exploration
        c_opt += S1 * (x - G * p) ** 2 + R1 * f * f
        x, p = t["Ae"][k] * x + t["Be"][k] * f, U * p  # (1), (46)
    assert s["cost"] == pytest.approx(cost, rel=1e-6)
    assert s["cost_opt"] == pytest.approx(c_opt, rel=1e-6)
    assert s["cost_ratio"] == pytest.approx(cost / c_opt, rel=1e-6)
    # K2 over every step after the warm-up
    e2 = np.abs(t["K2"] - t["K2_opt"]) / np.abs(t["K2_opt"])
    assert s["K2_relerr_median"] == pytest.approx(_pct(e2[w:], 50), rel=1e-6)
    assert s["K2_relerr_p95"] == pytest.approx(_pct(e2[w:], 95), rel=1e-6)
    # K1 against the frozen DARE of each step (python-control) on the augmented system (47)-(49)
    Sa = np.array([[S1, -S1 * G], [-S1 * G, S1 * G * G]])
    K1z = np.empty(N)
    for k in range(N):
        A = np.array([[t["Ae"][k], 0.0], [0.0, U]])
        B = np.array([[t["Be"][k]], [0.0]])
        _, _, K = control.dare(A, B, Sa, np.array([[R1]]))
        K1z[k] = K[0, 0]
    ez = np.abs(t["K1"] - K1z) / np.abs(K1z)
    assert s["K1_relerr_median_frozen"] == pytest.approx(_pct(ez[w:], 50), rel=1e-6)
    # K1 against the forward recursion (7) from P(0) = 0, gain (8) with P(k+1)
    P = np.zeros((2, 2))
    K1f = np.empty(N)
    for k in range(N):
        A = np.array([[t["Ae"][k], 0.0], [0.0, U]])
        B = np.array([[t["Be"][k]], [0.0]])
        P = A.T @ P @ A + Sa - A.T @ P @ B @ np.linalg.solve(np.array([[R1]]) + B.T @ P @ B, B.T @ P @ A)  # (7)
        K1f[k] = np.linalg.solve(np.array([[R1]]) + B.T @ P @ B, B.T @ P @ A)[0, 0]  # (8)
    ef = np.abs(t["K1"] - K1f) / np.abs(K1f)
    assert s["K1_relerr_median_forward"] == pytest.approx(_pct(ef[w:], 50), rel=1e-6)


def test_lqr_without_noise_costs_exactly_the_optimum(tmp_path):
    out = tmp_path / "lqr"
    assert main(["simulate", "--scenario", "paper", "--method", "lqr", "--noise", "0", "--out", str(out),
                 "--no-progress"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["cost_ratio"] == pytest.approx(1.0, abs=1e-12)
    assert s["K1_relerr_median"] == 0.0
    assert s["K1_relerr_median_forward"] > 0.0  # the forward recursion (7) is not the optimum (9)


def test_the_exploration_figure_ends_at_the_run_cost_ratio(tmp_path):
    """``episodic_exploration_cost.png`` (issue 11): its cost ratio so far, summed from the trace with
    the figure's own stage cost, ends at the run's ``cost_ratio``; its sigma(k) is the applied noise
    (the drift critic's schedule, not the run's floor sigma)."""
    from toolkit.engine.noise import exploration_noise
    from toolkit.model.scenarios import build_scenario
    from toolkit.study import figures
    from toolkit.study.run import run

    sc = build_scenario("paper")
    opt = run(sc, "lqr", seeds=(0,), noise=0.0)
    res = run(sc, "drift", seeds=(0,))
    ratio = figures.stage_costs(res.trace, sc.weights.S1, sc.weights.R1).sum() / \
        figures.stage_costs(opt.trace, sc.weights.S1, sc.weights.R1).sum()
    assert ratio == pytest.approx(res.metrics[0]["cost_ratio"], rel=1e-9)
    drawn = exploration_noise([0], sc.steps, 1, res.noise_sigma)[0, :, 0]
    start = res.params["explore_start_steps"]
    np.testing.assert_allclose(res.trace.e[:start, 0, 0], res.params["explore_start"] * drawn[:start], rtol=1e-12)
    path = figures.exploration_and_cost({"drift": res}, opt, sc.weights, sc.spec.sample_time, tmp_path / "f.png")
    assert path.stat().st_size > 10_000


def test_fronts_and_dominance_count_what_they_should():
    from toolkit.study.reproduce import front_dominance
    from toolkit.study.tune import nondominated

    pts = [(1, 5), (2, 3), (3, 4), (4, 1), (2, 3), (np.inf, 0.5), (5e3, 0.1)]
    np.testing.assert_array_equal(nondominated(pts), [[1, 5], [2, 3], [2, 3], [4, 1]])
    recs = {"s": {"lstdq": {"K1": [(1, 5), (2, 3), (4, 1)], "K1_p95": [(1, 1)]},
                  "drift": {"K1": [(1, 4), (3, 0.5)], "K1_p95": [(1, 1)]}}}
    dom = front_dominance(recs)
    assert dom == {"s:K1": {"dominated": 2, "front": 3}, "s:K1_p95": {"dominated": 0, "front": 1}}

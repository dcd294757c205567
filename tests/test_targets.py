"""Rung 4: the issue's targets on the paper's scenarios, for a few seeds (the README table has 20).

Tolerances are the issue's: K1 median error <= 1 %, 95th percentile <= 5 %, frozen-time
suboptimality 95th percentile <= 0.5 %, no unstable step (episodic, warm-up 500); settle step
<= 50 for the median seed (paper).
"""

import numpy as np
import pytest

from toolkit.study.run import run
from toolkit.truth.riccati import frozen_dare_control


@pytest.fixture(scope="module")
def episodic_critic(episodic_scenario):
    return run(episodic_scenario, "critic", seeds=(0, 1, 2))


def test_lqr_gains_are_the_ground_truth(paper_scenario):
    res = run(paper_scenario, "lqr")
    np.testing.assert_array_equal(res.trace.K[:, 0], res.truth.K_opt)
    m = res.metrics[0]
    assert m["K1_relerr_p95"] == 0.0 and m["unstable_steps"] == 0
    assert m["cost"] == m["cost_lqr"]
    # the backward gains are within 0.2 % of python-control's frozen-time DARE along the paper profile
    steps = np.arange(0, 500, 50)
    dare = frozen_dare_control(paper_scenario.problem.A[steps], paper_scenario.problem.B[steps],
                               paper_scenario.problem.S, paper_scenario.problem.R)
    rel = np.abs(res.truth.K_opt[steps] - dare.K) / np.abs(dare.K)
    assert rel.max() < 2e-3


@pytest.mark.parametrize("b", [0, 1, 2])
def test_critic_on_episodic_reaches_the_targets(episodic_critic, b):
    m = episodic_critic.metrics[b]
    assert m["K1_relerr_median"] <= 0.01
    assert m["K1_relerr_p95"] <= 0.05
    assert m["frozen_subopt_p95"] <= 0.005
    assert m["unstable_steps"] == 0
    assert episodic_critic.diagnostics[b]["watchdog_step"] is None


def test_critic_on_paper_settles_within_50_steps(paper_scenario):
    res = run(paper_scenario, "critic", seeds=range(5))
    settle = sorted(m["settle_step"] if m["settle_step"] is not None else 10**9 for m in res.metrics)
    assert settle[2] <= 50


def test_time_invariant_gains_destabilise_near_step_9425(episodic_scenario):
    """Section IV-B: the initial environment's gains, kept, lose optimality; near k = 9425
    (Ae = 0.6, Be = -1.0) |Ae - Be K1| > 1 and the closed loop is unstable."""
    res = run(episodic_scenario, "time-invariant")
    m = res.metrics[0]
    assert 9000 < m["first_unstable_step"] < 9425
    assert m["unstable_steps"] > 100
    assert m["cost"] > 1e3 * m["cost_lqr"]


def test_the_paper_critic_is_reported_as_it_is(paper_scenario):
    """The faithful method runs to the end with its own defaults (no watchdog trip, finite metrics), and
    what it reaches is reported next to the improved critic's, on the same seeds."""
    paper = run(paper_scenario, "paper", seeds=(0, 1), traces=False)
    critic = run(paper_scenario, "critic", seeds=(0, 1), traces=False)
    for m, d in zip(paper.metrics, paper.diagnostics):
        assert d["watchdog_step"] is None
        assert np.isfinite(m["K1_relerr_median"]) and np.isfinite(m["cost"])
    assert paper.across_seeds()["K1_relerr_median"] > critic.across_seeds()["K1_relerr_median"]


def test_indirect_baseline_runs_and_learns(paper_scenario):
    res = run(paper_scenario, "indirect", seeds=(0,))
    assert res.metrics[0]["K1_relerr_median"] < 0.05

"""Rung 3: the backward Riccati closed loop equals the finite-horizon QP solved by CasADi."""

import numpy as np
import pytest

from toolkit.truth.qp_check import riccati_rollout, solve_tracking_qp
from toolkit.model.scenarios import build_scenario
from toolkit.truth.ground_truth import ground_truth


def _rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("steps,solver", [(500, "ipopt"), (500, "osqp"), (5000, "ipopt")])
def test_riccati_equals_qp(steps, solver):
    sc = build_scenario("paper", steps=steps)
    gt = ground_truth(sc.problem)
    eta0 = np.array([0.4, 0.4])
    ric = riccati_rollout(sc.problem, gt.backward, eta0)
    assert ric.cost == pytest.approx(float(eta0 @ gt.backward.P[0] @ eta0), rel=1e-12)
    qp = solve_tracking_qp(sc.problem, eta0, gt.backward.P[-1], solver=solver)
    # the tolerance: relative difference <= 1e-8 in cost and trajectory
    assert abs(qp.cost - ric.cost) / ric.cost <= 1e-8
    assert _rel(qp.eta, ric.eta) <= 1e-8
    assert _rel(qp.f, ric.f) <= 1e-8


def test_riccati_equals_qp_where_the_environment_changes_fastest():
    """Steps 9000-9900 of (53): Ae falls to 0.6 and Be to -1.0."""
    from toolkit.model.environment import paper_profile
    from toolkit.model.augmented import augment
    sc = build_scenario("paper")
    env = paper_profile(900, start=9000)
    pb = augment(env, sc.ref, sc.weights)
    gt = ground_truth(pb)
    eta0 = np.array([0.4, 0.4])
    ric = riccati_rollout(pb, gt.backward, eta0)
    qp = solve_tracking_qp(pb, eta0, gt.backward.P[-1])
    assert abs(qp.cost - ric.cost) / ric.cost <= 1e-8
    assert _rel(qp.f, ric.f) <= 1e-8

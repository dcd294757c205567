"""Issue 13, the plant the critic sees: the force ramp, the outer-step plant against the simulated loop,
its LQR against python-control and against the ideal loop's, the torque budget, the loop's poles."""

import math

import numpy as np
import pytest

from toolkit.critics.base import Method
from toolkit.robot import RobotOptions, load_robot
from toolkit.robot.budget import acceleration_budget
from toolkit.robot.contact import force_ramp, spring_damper
from toolkit.robot.loop import simulate_robot
from toolkit.robot.plant import OuterPlant, loop_lqr, outer_plant, outer_plant_profile, seen_environment
from toolkit.model.scenarios import build_scenario


class _FixedGain(Method):
    """A fixed gain, nothing learned: the loop driven by the exploration noise alone."""

    name = "fixed"

    def __init__(self, K):
        self.K, self.batch = np.asarray(K, dtype=float).reshape(1, 1, -1), 1

    def gain(self, k):
        return self.K


def test_force_ramp_closed_forms():
    h = force_ramp(100, 1e-3, 0.02)
    assert np.all(np.diff(h) >= 0) and h[-1] == 1.0 and h[19:].min() == 1.0  # done at t = 20 ms
    np.testing.assert_allclose(h[9], 0.5 * (1 - math.cos(math.pi * 0.010 / 0.02)), rtol=1e-15)  # t_9 = 10 ms
    np.testing.assert_array_equal(force_ramp(100, 1e-3, 0.0), np.ones(100))  # 0: the held f* of the ideal loop


def test_outer_plant_of_the_ideal_limit_is_the_environment():
    # a fast admittance and no ramp: the loop's plant is (Ae, Be) up to the 1 kHz Euler discretisation
    sc = build_scenario("paper", steps=5)
    sd = spring_damper(sc.env, 0.1)
    pl = outer_plant(sd.damping[0], sd.stiffness[0], 2e-3, 400.0, 40.0, 1e-3, 100)
    Ae, Be = sc.env.Ae[0, 0, 0], sc.env.Be[0, 0, 0]
    assert abs(pl.a - Ae) < 1e-4 and abs(pl.b_star + pl.b_prev - Be) < 1e-3 * abs(Be)
    assert abs(pl.d_star + pl.d_prev - 1.0) < 1e-3          # a held force is measured as itself
    assert abs(pl.memory) < 2e-4 * abs(Be)                   # nothing left for the critic's model to miss
    # a 30 ms ramp leaves 0.27 % of Be as memory of f*(k-1): what biases the critic (README)
    pr = outer_plant(sd.damping[0], sd.stiffness[0], 2e-3, 400.0, 40.0, 1e-3, 100, ramp_s=0.03)
    assert 1e-3 < pr.memory / abs(Be) < 5e-3 and pr.residual < 1e-3


@pytest.mark.parametrize("ramp", [0.0, 0.03])
def test_outer_plant_predicts_the_simulated_arm(ramp):
    # the Pinocchio loop (planar2, computed torque, linear admittance) driven by f* steps from a fixed gain:
    # s(k+1) and the mean force from the plant of step k against the simulation
    sc = build_scenario("paper", steps=30)
    rng = np.random.default_rng(13)
    e = 0.1 * rng.standard_normal((30, 1, 1))
    K = np.array([-1.5, 1.2])
    opts = RobotOptions(accel_limit=math.inf, force_ramp_s=ramp)
    trace, rt = simulate_robot(sc, _FixedGain(K), load_robot("planar2"), opts, e)
    s, f = trace.x[:, 0, 0], trace.f[:, 0, 0]
    eta = np.column_stack([s, trace.p[:, 0]])
    fstar = e[:, 0, 0] - eta @ K
    sd = spring_damper(sc.env, 0.1)
    plants = outer_plant_profile(sd, 2e-3, 400.0, 40.0, 1e-3, 100, ramp)
    for k in range(1, 29):
        pl = plants[k]
        s_pred = pl.a * s[k] + pl.b_star * fstar[k] + pl.b_prev * fstar[k - 1]
        f_pred = pl.c_s * s[k] + pl.d_star * fstar[k] + pl.d_prev * fstar[k - 1]
        # tolerance: the slaving residual of the fast states (< 1e-3 per unit) and the arm's 1e-6 m tracking error
        assert abs(s_pred - s[k + 1]) < 2e-5 + 1e-3 * abs(fstar[k] - fstar[k - 1]), k
        assert abs(f_pred - f[k]) < 2e-4 + 1e-3 * abs(fstar[k] - fstar[k - 1]), k


def test_loop_lqr_against_python_control_and_the_ideal_loop(paper_scenario):
    import control

    sc = paper_scenario
    U, G, S1, R1 = sc.ref.U, sc.ref.G, 1.0, 0.2
    sd = spring_damper(sc.env, 0.1)
    pl = outer_plant(sd.damping[0], sd.stiffness[0], 2e-3, 400.0, 40.0, 1e-3, 100, ramp_s=0.03)
    res = loop_lqr(pl, U, G, S1, R1)
    # python-control's dlqr with the cross weight N, built independently
    A = np.array([[pl.a, pl.b_prev, 0], [0, 0, 0], [0, 0, U[0, 0]]])
    B = np.array([[pl.b_star], [1.0], [0.0]])
    C = np.array([[pl.c_s, pl.d_prev, 0.0]])
    E = np.array([[1.0, 0.0, -G[0, 0]]])
    Q = S1 * E.T @ E + R1 * C.T @ C
    Kc, _, _ = control.dlqr(A, B, Q, R1 * pl.d_star ** 2, R1 * pl.d_star * C.T)
    np.testing.assert_allclose([res.K_s, res.K_f, res.K_p[0]], np.asarray(Kc).ravel(), rtol=1e-8)
    # the ideal inner loop (a = Ae, b_* = Be, no memory, f̄ = f*): the toolkit's frozen DARE of (Ae, Be)
    ideal = OuterPlant(a=sc.env.Ae[0, 0, 0], b_star=sc.env.Be[0, 0, 0], b_prev=0.0, c_s=0.0, d_star=1.0, d_prev=0.0,
                       full_Phi=np.eye(4), full_G_prev=np.zeros(4), full_G_star=np.zeros(4), residual=0.0)
    r0 = loop_lqr(ideal, U, G, S1, R1)
    from toolkit.truth.riccati import frozen_dare
    K_ref = frozen_dare(sc.problem.A[:1], sc.problem.B[:1], sc.problem.S, sc.problem.R).K[0, 0]
    np.testing.assert_allclose([r0.K_s, r0.K_p[0]], K_ref, rtol=1e-9)
    assert r0.K_f == pytest.approx(0.0, abs=1e-12)


def test_seen_environment_is_one_row_per_step(paper_scenario):
    sd = spring_damper(paper_scenario.env, 0.1)
    plants = outer_plant_profile(sd, 2e-3, 400.0, 40.0, 1e-3, 100, steps=range(0, 500, 100))
    env = seen_environment(plants)
    assert env.Ae.shape == (5, 1, 1)
    np.testing.assert_allclose(env.Ae[:, 0, 0], paper_scenario.env.Ae[::100, 0, 0], rtol=1e-4)


def test_torque_budget_of_the_defaults():
    arm = load_robot("planar2")
    b = acceleration_budget(arm, 30.0)
    a = RobotOptions().for_robot(arm).accel_limit
    assert b.peak(a) < 30.0 and a < b.a_max  # the default keeps a reserve
    # the budget is linear in the acceleration: at a_max the binding joint meets the budget exactly
    assert b.peak(b.a_max) == pytest.approx(30.0, rel=1e-12)


def test_batched_profile_equals_the_single_step_composition(paper_scenario):
    sd = spring_damper(paper_scenario.env, 0.1)
    batch = outer_plant_profile(sd, 2e-3, 400.0, 40.0, 1e-3, 100, 0.03, steps=[0, 250, 499])
    for pl, k in zip(batch, [0, 250, 499]):
        one = outer_plant(sd.damping[k], sd.stiffness[k], 2e-3, 400.0, 40.0, 1e-3, 100, 0.03)
        for name in ("a", "b_star", "b_prev", "c_s", "d_star", "d_prev", "residual"):
            assert getattr(pl, name) == pytest.approx(getattr(one, name), rel=1e-9, abs=1e-15), name

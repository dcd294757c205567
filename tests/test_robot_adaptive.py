"""Issue 13, the adaptive inner loop: Pinocchio's regressor against RNEA, the pseudo-inertia against
Pinocchio's, the projection keeps the parameters physical, and the loop beats computed torque on the
same wrong model."""


import numpy as np
import pinocchio as pin
import pytest

from toolkit.robot import RobotOptions, load_robot
from toolkit.robot.adaptive import (EPS_PSEUDO, AdaptiveComputedTorque, dynamic_parameters, project_physical,
                                    pseudo_inertia, pseudo_inertia_map)


@pytest.mark.parametrize("name", ["planar2", "panda"])
def test_regressor_times_true_parameters_is_rnea(name):
    arm = load_robot(name)
    theta = dynamic_parameters(arm.model)
    data = arm.model.createData()
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(-1, 1, arm.nv)
        v, a = rng.standard_normal(arm.nv), rng.standard_normal(arm.nv)
        Y = pin.computeJointTorqueRegressor(arm.model, data, q, v, a)
        np.testing.assert_allclose(Y @ theta, pin.rnea(arm.model, arm.model.createData(), q, v, a), atol=1e-10)


def test_pseudo_inertia_matches_pinocchio():
    rng = np.random.default_rng(2)
    for _ in range(5):
        pi = pin.Inertia.Random().toDynamicParameters()
        np.testing.assert_allclose(pseudo_inertia(pi), pin.PseudoInertia.FromDynamicParameters(pi).toMatrix(), atol=1e-12)
    L = pseudo_inertia_map(0.3)
    pi = rng.standard_normal(10)
    D = np.diag([1 / 0.3] * 3 + [1.0])
    np.testing.assert_allclose(L @ pi, (D @ pseudo_inertia(pi) @ D).ravel(), atol=1e-12)


def _principal_moments_ok(pi) -> bool:
    """Masses positive; the rotational inertia about the centre of mass obeys the triangle inequalities."""
    inertia = pin.Inertia.FromDynamicParameters(pi)
    I = np.linalg.eigvalsh(inertia.inertia)
    return inertia.mass > 0 and I.min() >= -1e-12 and all(I[i] + I[j] >= I[k] - 1e-12
                                                          for i, j, k in ((0, 1, 2), (0, 2, 1), (1, 2, 0)))


def test_projection_keeps_parameters_physical():
    arm = load_robot("planar2")
    theta = dynamic_parameters(arm.model)
    # a physical estimate is left as it is
    t = theta.copy()
    assert project_physical(t, 0.3, EPS_PSEUDO) == 0 and np.array_equal(t, theta)
    # a negative mass and an inertia that breaks the triangle inequality (Izz > Ixx + Iyy) are pulled back
    bad = theta.copy()
    bad[0] = -0.5                  # m1 < 0
    bad[10 + 9] = 1.0              # Izz2 far beyond Ixx2 + Iyy2
    assert not _principal_moments_ok(bad[:10]) and not _principal_moments_ok(bad[10:])
    assert project_physical(bad, 0.3, EPS_PSEUDO) == 2
    for b in range(2):
        pi = bad[10 * b:10 * b + 10]
        D = np.diag([1 / 0.3] * 3 + [1.0])
        # at the boundary eps, up to the round trip pi -> J -> pi (1e-12 of the matrix norm)
        assert np.linalg.eigvalsh(D @ pseudo_inertia(pi) @ D).min() >= EPS_PSEUDO - 1e-12
        assert _principal_moments_ok(pi)
    again = bad.copy()
    project_physical(again, 0.3, EPS_PSEUDO)
    np.testing.assert_allclose(again, bad, atol=1e-12)  # idempotent


def test_gains_reproduce_computed_torque_error_dynamics():
    arm = load_robot("planar2")
    ad = AdaptiveComputedTorque(arm, arm, 400.0, 40.0, 1.0)
    assert ad.lam * ad.k_sigma == pytest.approx(400.0) and ad.lam + ad.k_sigma == pytest.approx(40.0)
    from toolkit.errors import InputError
    with pytest.raises(InputError, match="adaptation_gain"):
        AdaptiveComputedTorque(arm, arm, 400.0, 40.0, 0.0)
    with pytest.raises(InputError, match="kd"):
        AdaptiveComputedTorque(arm, arm, 400.0, 20.0, 1.0)  # complex roots: no (Λ, kσ)


@pytest.fixture(scope="module")
def mismatch_runs():
    # the case: the controller's model 30 % heavy; computed torque on it against the adaptive loop
    from toolkit.study.run import run
    from toolkit.model.scenarios import build_scenario
    sc = build_scenario("paper")
    arm = load_robot("planar2")
    ct = run(sc, "critic", seeds=(0,), robot=arm, robot_options=RobotOptions(mass_scale=1.3))
    ad = run(sc, "critic", seeds=(0,), robot=arm, robot_options=RobotOptions(mass_scale=1.3, inner_loop="adaptive"))
    return ct, ad


def test_adaptive_tracks_better_than_computed_torque_on_the_wrong_model(mismatch_runs):
    ct, ad = mismatch_runs
    assert ad.robot.tracking_rms_m < 0.1 * ct.robot.tracking_rms_m  # 7.6e-5 m against 7.1e-3 m
    assert ad.robot.tracking_rms_m < 1e-4
    assert ad.robot.base_param_error_final < 0.5 * ad.robot.base_param_error_initial  # 30 % -> 8 %
    assert ad.robot.param_error_initial == pytest.approx(0.3)
    assert ad.robot.lyapunov_margin_min > 0  # K_D - Ṁ/2 stayed positive definite: V decreased
    assert ad.metrics[0]["K1_relerr_median"] < 0.01  # the target for the adaptive loop


def test_run_time_joint_limit_names_step_and_joint():
    from toolkit.robot.kinematics import JointLimitError
    from toolkit.study.run import run
    from toolkit.model.scenarios import build_scenario
    arm = load_robot("planar2")
    arm.lower_limit[1] = -2.0  # q2 starts at -1.79 rad and folds toward -2.4 as x(k) decays
    with pytest.raises(JointLimitError, match=r"joint limit at step \d+ \(inner step \d+\): joint joint2"):
        run(build_scenario("paper", steps=200), "lqr", seeds=(0,), robot=arm, robot_options=RobotOptions())

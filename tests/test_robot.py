"""The robot of issue 3: Pinocchio against the symbolic CasADi model, kinematics, contact, the loop."""

import math

import numpy as np
import pytest

from toolkit.errors import DivergenceError, InputError
from toolkit.robot.contact import admittance_stability, loop_matrix, spring_damper
from toolkit.robot.kinematics import WorkspaceError, inverse_kinematics
from toolkit.robot.catalog import load_robot
from toolkit.robot.kinematics import planar_ik
from toolkit.robot.symbolic import planar_arm_symbolic


@pytest.fixture(scope="module")
def arm():
    return load_robot("planar2")


@pytest.fixture(scope="module")
def sym():
    return planar_arm_symbolic()


def test_paper_initial_configuration_is_at_0_4_0(arm):
    # §IV: q(0) = (π/3, -2π/3) gives x(0) = (0.4, 0)
    x = arm.fk(np.array([math.pi / 3, -2 * math.pi / 3]))
    np.testing.assert_allclose(x, [0.4, 0.0], atol=1e-15)
    np.testing.assert_allclose(planar_ik(np.array([0.4, 0.0]), 0.4, 0.4, elbow=-1), [math.pi / 3, -2 * math.pi / 3],
                               atol=1e-15)


def test_pinocchio_equals_textbook_model(arm, sym):
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, dq, tau, F = rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2), rng.uniform(-10, 10, 2), rng.uniform(-5, 5, 2)
        np.testing.assert_allclose(arm.mass_matrix(q), np.array(sym.M(q)), atol=1e-10)
        np.testing.assert_allclose(arm.coriolis(q, dq), np.array(sym.C(q, dq)), atol=1e-10)
        np.testing.assert_allclose(arm.gravity(q), np.array(sym.g(q)).ravel(), atol=1e-10)
        np.testing.assert_allclose(arm.fk(q), np.array(sym.fk(q)).ravel(), atol=1e-12)
        np.testing.assert_allclose(arm.jacobian(q), np.array(sym.jacobian(q)), atol=1e-12)
        ddq = arm.forward_dynamics(q, dq, tau, F)
        np.testing.assert_allclose(ddq, np.array(sym.forward_dynamics(q, dq, tau, F)).ravel(), atol=1e-10)
        # RNEA inverts ABA, external force included
        np.testing.assert_allclose(arm.inverse_dynamics(q, dq, ddq, F), tau, atol=1e-10)


def test_drift_equals_symbolic_jdot_qdot(arm, sym):
    import casadi as ca
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    jdot_qdot = ca.Function("jd", [q, dq], [ca.jacobian(sym.jacobian(q) @ dq, q) @ dq])
    rng = np.random.default_rng(4)
    for _ in range(10):
        qv, dqv = rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2)
        np.testing.assert_allclose(arm.drift(qv, dqv), np.array(jdot_qdot(qv, dqv)).ravel(), atol=1e-10)


def test_horizontal_plane_has_no_gravity_torque():
    arm = load_robot("planar2", gravity="horizontal")
    np.testing.assert_allclose(arm.gravity(np.array([0.3, -1.0])), 0.0, atol=1e-14)


def test_com_distance_is_a_parameter(sym):
    from toolkit.robot.symbolic import ArmParameters
    arm = load_robot("planar2", com_distance=0.15)
    s = planar_arm_symbolic(ArmParameters(lc1=0.15, lc2=0.15))
    q = np.array([0.4, -1.2])
    np.testing.assert_allclose(arm.mass_matrix(q), np.array(s.M(q)), atol=1e-10)


def test_mass_scaling_scales_the_mass_matrix(arm):
    q = np.array([0.4, -1.2])
    np.testing.assert_allclose(arm.scaled(1.2).mass_matrix(q), 1.2 * arm.mass_matrix(q), rtol=1e-12)


def test_ik_round_trip_and_workspace_errors(arm):
    q = np.array([0.7, -1.4])
    np.testing.assert_allclose(inverse_kinematics(arm, arm.fk(q), q), q, atol=1e-12)
    with pytest.raises(WorkspaceError, match="out of reach"):
        inverse_kinematics(arm, np.array([0.9, 0.0]), q, step=7)
    with pytest.raises(WorkspaceError, match="folded singularity"):
        inverse_kinematics(arm, np.array([0.005, 0.0]), q, step=7)
    with pytest.raises(WorkspaceError, match="at step 7"):
        inverse_kinematics(arm, np.array([0.9, 0.0]), q, step=7)


def test_double_pendulum_loads_through_the_same_interface():
    robot = load_robot("double_pendulum")
    q = np.array([0.3, 0.5])
    target = robot.fk(q)
    np.testing.assert_allclose(robot.fk(inverse_kinematics(robot, target, q + 0.1)), target, atol=1e-10)
    # the Jacobian is the derivative of fk
    eps = 1e-7
    J = np.column_stack([(robot.fk(q + eps * np.eye(2)[i]) - robot.fk(q - eps * np.eye(2)[i])) / (2 * eps)
                         for i in range(2)])
    np.testing.assert_allclose(robot.jacobian(q), J, atol=1e-7)


@pytest.mark.parametrize("kwargs, match", [
    (dict(robot="robots/none.urdf", ee_frame="ee"), "does not exist"),
    (dict(robot="planar2", ee_frame="hand"), "no frame 'hand'"),
    (dict(robot="tests/conftest.py"), "expected one of"),
    (dict(robot="planar2", gravity="sideways"), "gravity"),
])
def test_bad_robot_arguments(kwargs, match):
    with pytest.raises(InputError, match=match):
        load_robot(**kwargs)


def test_broken_urdf_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(InputError, match="could not load the URDF"):
        load_robot(str(bad), ee_frame="a")


def test_spring_damper_reproduces_the_environment_exactly(paper_scenario):
    # zero-order hold of c ṡ + k s = -f over T gives (Ae, Be) of (53)
    env, T = paper_scenario.env, paper_scenario.spec.sample_time
    sd = spring_damper(env, T)
    a, b = -sd.stiffness / sd.damping, -1.0 / sd.damping
    np.testing.assert_allclose(np.exp(a * T), env.Ae[:, 0, 0], rtol=1e-13)
    np.testing.assert_allclose(b * np.expm1(a * T) / a, env.Be[:, 0, 0], rtol=1e-12)
    # for (53): k = 0.4 N/m... of the Euler form; the exact hold differs slightly, but c follows the sine
    assert np.all(sd.damping > 0) and np.all(sd.stiffness > 0)


def test_admittance_loop_stability_boundary():
    from toolkit.model.scenarios import build_scenario
    sc = build_scenario("episodic")
    sd = spring_damper(sc.env, sc.spec.sample_time)
    from toolkit.robot import RobotOptions
    o = RobotOptions()  # the defaults (issue 13 keeps m_v = 2 g, kp 400, kd 40 at 1 kHz): stable over the whole profile
    ok = admittance_stability(sd, o.admittance_mass, o.kp, o.kd, 1.0 / o.inner_rate_hz)
    assert ok.stable and ok.spectral_radius.max() < 1  # the slowest pole is the spring's, exp(-k dt / c)
    too_light = admittance_stability(sd, 0.0005, 400.0, 40.0, 1e-3)
    assert not too_light.stable
    # the most damped environment (sin = 1: steps 3142 and 15708) is the hardest for a light virtual mass
    assert sd.damping[too_light.worst_step] > 0.999 * sd.damping.max()
    assert np.max(np.abs(too_light.poles_worst)) > 1
    # python-control's poles are the eigenvalues of the loop matrix
    A = loop_matrix(sd.damping[too_light.worst_step], sd.stiffness[too_light.worst_step], 0.0005, 400.0, 40.0, 1e-3)
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(A))), np.sort(np.abs(too_light.poles_worst)), rtol=1e-9)


# --- the loop closed (issue 3 targets; each run is 50 s simulated at 1 kHz, about 2 s) ---------------

@pytest.fixture(scope="module")
def exact_robot_run():
    from toolkit.robot import RobotOptions
    from toolkit.study.run import run
    from toolkit.model.scenarios import build_scenario
    sc = build_scenario("paper")
    robot_res = run(sc, "critic", seeds=(0,), robot=load_robot("planar2"), robot_options=RobotOptions())
    ideal_res = run(sc, "critic", seeds=(0,))
    return sc, robot_res, ideal_res


def test_exact_model_tracks_below_0_1_mm(exact_robot_run):
    _, res, _ = exact_robot_run
    assert res.robot.tracking_rms_m < 1e-4  # the target
    assert np.all(np.isfinite(res.robot.q)) and res.robot.torque_peak_Nm > 0


def test_default_torques_are_plausible_and_the_critic_still_learns(exact_robot_run):
    # issue 13: with the default options (the admittance's acceleration limit of 20 m/s²) the peak torque
    # stays within 30 N m (18.2 measured; 156 N m before), and the K1 error against the LQR of (Ae, Be) within
    # occ verify's K1 median gate, 1 %: the default critic (drift since issue 11) measures 0.50 % with the arm and
    # 0.457 % with the ideal inner loop on seed 0, its least accurate of seeds 0-4 (lstdq: 0.33 % and 0.22 %)
    _, res, ideal = exact_robot_run
    assert res.robot.torque_peak_Nm <= 30.0
    assert res.metrics[0]["K1_relerr_median"] <= 0.01
    assert res.metrics[0]["K1_relerr_median"] <= 1.25 * ideal.metrics[0]["K1_relerr_median"]  # the arm adds little
    assert res.robot.tracking_rms_m <= 1e-4


def test_robot_gains_match_the_ideal_inner_loop_within_1_percent(exact_robot_run):
    sc, res, ideal = exact_robot_run
    w = sc.spec.warmup
    K, K_ideal = res.trace.K[w:, 0, 0, 0], ideal.trace.K[w:, 0, 0, 0]
    assert np.median(np.abs(K - K_ideal) / np.abs(K_ideal)) < 0.01  # median after warm-up, the metric
    assert res.metrics[0]["settle_step"] is not None and res.metrics[0]["settle_step"] <= 50


def test_the_critic_learns_only_from_measurements(exact_robot_run):
    # the learned x(k) is the encoder/FK reading, not the environment model's state: with the arm in the
    # loop it differs from the ideal run's x by the (small) inner-loop error, and is not identical
    _, res, ideal = exact_robot_run
    assert not np.array_equal(res.trace.x, ideal.trace.x)
    np.testing.assert_allclose(res.trace.x[:, 0, 0], res.robot.x_ee[:, 0] - 0.0, atol=1e-9)


def test_too_light_admittance_fails_with_a_clear_error():
    from toolkit.robot import RobotOptions
    from toolkit.study.run import run
    from toolkit.model.scenarios import build_scenario
    sc = build_scenario("paper", steps=40)
    # without the acceleration limit: the linear loop is unstable (poles outside the unit circle) and diverges;
    # with it the saturation bounds the oscillation (the admittance chatters instead), so the poles are the check
    with pytest.raises((DivergenceError, WorkspaceError), match="step"):
        run(sc, "critic", seeds=(0,), robot=load_robot("planar2"),
            robot_options=RobotOptions(admittance_mass=2e-4, accel_limit=math.inf))


def test_paper_offset_runs_into_the_base_singularity():
    # with the environment's origin at the arm's base (the paper's frame), (46) decays into the folded singularity
    from toolkit.robot import RobotOptions
    from toolkit.study.run import run
    from toolkit.model.scenarios import build_scenario
    sc = build_scenario("paper", steps=300)
    with pytest.raises(WorkspaceError, match="folded singularity"):
        run(sc, "lqr", seeds=(0,), robot=load_robot("planar2"), robot_options=RobotOptions(offset=(0.0, 0.0)))

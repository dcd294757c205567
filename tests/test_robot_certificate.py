"""The robot's loop linearised at the inner step (arm + inner loop + admittance + contact) and its
certificate over a profile (issue 21)."""

import numpy as np
import pytest

from toolkit.errors import InputError
from toolkit.model.scenarios import build_scenario
from toolkit.robot import RobotOptions, load_robot
from toolkit.robot.contact import admittance_stability, loop_input, loop_matrices, loop_matrix, spring_damper
from toolkit.robot.linearised import certify_robot_loop, lifted_loop
from toolkit.truth.ground_truth import cached_ground_truth


@pytest.fixture(scope="module")
def short_episodic():
    return build_scenario("episodic", steps=600)


def test_lifted_map_is_the_product_of_the_inner_steps(short_episodic):
    """L(k) against the inner steps written out: z+ = A z + b f_ref, the reset f*(k) = -K1 s at the start."""
    sc, opts = short_episodic, RobotOptions(force_ramp_s=0.01)
    K1 = np.linspace(-1.0, 1.5, sc.steps)
    L, A_in, head, tail = lifted_loop(sc, opts, K1, 100)
    dt = sc.spec.sample_time / 100
    b = loop_input(opts.admittance_mass, dt)
    h = np.where((np.arange(100) + 1) * dt < 0.01, 0.5 * (1 - np.cos(np.pi * (np.arange(100) + 1) * dt / 0.01)), 1.0)
    rng = np.random.default_rng(3)
    for k in (0, 17, 599):
        xi = rng.standard_normal(6)
        z, f_prev, f_star = xi[:4].copy(), xi[5], -K1[k] * xi[0]
        for i in range(100):
            z = A_in[k] @ z + b * (f_prev + h[i] * (f_star - f_prev))
        np.testing.assert_allclose(L[k] @ xi, np.r_[z, f_prev, f_star], rtol=1e-10, atol=1e-12)
    assert np.all(head >= 1.0) and np.all(tail > 0.0)


def test_inner_matrices_are_the_contact_loop(short_episodic):
    sc = short_episodic
    opts = RobotOptions()
    _, A_in, _, _ = lifted_loop(sc, opts, np.zeros(sc.steps), 100)
    c = spring_damper(sc.env, sc.spec.sample_time)
    np.testing.assert_array_equal(A_in[5], loop_matrix(c.damping[5], c.stiffness[5], 0.002, 400.0, 40.0, 1e-3))
    frozen = admittance_stability(c, 0.002, 400.0, 40.0, 1e-3)
    cert = certify_robot_loop(sc, load_robot("planar2"), np.zeros(sc.steps))
    assert cert.inner_frozen_max_radius == pytest.approx(frozen.spectral_radius.max(), rel=1e-12)


def _inner_step(state, c, k, m, kp, kd, h):
    """One inner step of loop_matrix's docstring, stepped by hand (f* = 0)."""
    s, sd, xr, vr = state
    ar = (-c * sd - k * s) / m
    vr_new = vr + h * ar
    xr_new = xr + h * vr_new
    sdd = ar + kd * (vr - sd) + kp * (xr - s)  # the old x_r, v_r
    sd_new = sd + h * sdd
    return np.array([s + h * sd_new, sd_new, xr_new, vr_new])


def test_the_loop_matrices_step_the_inner_loop_at_every_step_of_a_profile(short_episodic):
    c = spring_damper(short_episodic.env, short_episodic.spec.sample_time)
    damping, stiffness = np.r_[c.damping, 3.0, 0.0], np.r_[c.stiffness, 0.0, 0.0]  # and a zero spring, a zero damper
    A = loop_matrices(damping, stiffness, 0.002, 400.0, 40.0, 1e-3)
    assert A.shape == (damping.size, 4, 4)
    rng = np.random.default_rng(5)
    for i in range(damping.size):
        x = rng.standard_normal(4)
        np.testing.assert_allclose(A[i] @ x, _inner_step(x, damping[i], stiffness[i], 0.002, 400.0, 40.0, 1e-3),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(A[i], loop_matrix(damping[i], stiffness[i], 0.002, 400.0, 40.0, 1e-3))
    rho = admittance_stability(c, 0.002, 400.0, 40.0, 1e-3).spectral_radius
    np.testing.assert_array_equal(rho, [np.max(np.abs(np.linalg.eigvals(a))) for a in A[:-2]])  # one call, per matrix


def test_planar_arm_loop_certified_and_a_too_light_admittance_is_not(short_episodic):
    sc = short_episodic
    robot = load_robot("planar2")
    K = cached_ground_truth(sc.problem).K_opt
    # the 6-state loop's per-step Lyapunov bound takes each step's worst direction: its 256-step windows
    # (the default window of a 600-step run) are still bounded by 1.12 only, its 512-step ones by 0.14,
    # while the exact products contract over 16 steps; the whole profile is certified with the default
    # window (the slow test)
    short = certify_robot_loop(sc, robot, K)
    assert not short.certified and short.outer.transition.contracts and not short.outer.agrees
    cert = certify_robot_loop(sc, robot, K, max_window=512)
    assert cert.certified and cert.outer.agrees and 0.999 < cert.rate_inner < 1.0
    light = certify_robot_loop(sc, robot, K, RobotOptions(admittance_mass=0.0005))  # dt c / m_v = 2.2-2.8 here
    assert not light.certified and light.inner_frozen_max_radius > 1.0
    with pytest.raises(InputError, match="mass_scale = 1"):
        certify_robot_loop(sc, robot, K, RobotOptions(mass_scale=1.3))
    with pytest.raises(InputError, match=r"K1: expected one gain per step of the scenario, shape \(600,\)"):
        certify_robot_loop(sc, robot, K[:10])


@pytest.mark.slow
@pytest.mark.parametrize("robot_name", ["planar2", "panda"])
def test_the_whole_episodic_profile_is_certified(robot_name):
    """Both arms' exact-model inner loops linearise to the same contact-direction dynamics at their
    default kp, kd, m_v: one certificate, for the optimal gains and for K1 = 0 (the admittance alone)."""
    sc = build_scenario("episodic")
    robot = load_robot(robot_name)
    for K in (cached_ground_truth(sc.problem).K_opt, np.zeros(sc.steps)):
        cert = certify_robot_loop(sc, robot, K)
        assert cert.certified and cert.outer.agrees and cert.outer.frozen_unstable_steps == 0

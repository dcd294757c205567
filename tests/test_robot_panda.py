"""Issue 13, the Panda: the reduced model against the full one with the fingers fixed, the task-space
kernels against Pinocchio and NumPy, the closed loop's targets, bad input and the CLI."""

import json

import numpy as np
import pinocchio as pin
import pytest

from toolkit.errors import InputError
from toolkit.robot import RobotOptions, load_robot
from toolkit.robot.panda import PANDA_READY, _log3, task_acceleration


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def test_reduced_model_is_the_full_model_with_fingers_fixed(panda):
    full = panda.full_model
    assert full.nv == 9 and panda.nv == 7 and panda.model.existFrame("panda_hand_tcp")
    fd, rd = full.createData(), panda.model.createData()
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(panda.model.lowerPositionLimit, panda.model.upperPositionLimit)
        v, a = rng.standard_normal(7), rng.standard_normal(7)
        q9, v9, a9 = np.r_[q, 0.0, 0.0], np.r_[v, 0.0, 0.0], np.r_[a, 0.0, 0.0]  # fingers at 0, at rest
        np.testing.assert_allclose(pin.rnea(panda.model, rd, q, v, a), pin.rnea(full, fd, q9, v9, a9)[:7], atol=1e-10)
        M9 = pin.crba(full, fd, q9)
        M9 = np.triu(M9) + np.triu(M9, 1).T
        np.testing.assert_allclose(panda.mass_matrix(q), M9[:7, :7], atol=1e-10)
        pin.framesForwardKinematics(full, fd, q9)
        np.testing.assert_allclose(panda.tcp(q).translation, fd.oMf[full.getFrameId("panda_hand_tcp")].translation,
                                   atol=1e-12)
    np.testing.assert_array_equal(panda.effort_limit, [87, 87, 87, 87, 12, 12, 12])


def test_task_kernels_against_numpy_and_pinocchio(panda):
    rng = np.random.default_rng(8)
    J = pin.computeFrameJacobian(panda.model, panda.data, np.array(PANDA_READY), panda.fid, pin.LOCAL_WORLD_ALIGNED)
    a_task, a_post = rng.standard_normal(6), rng.standard_normal(7)
    qdd = task_acceleration(J, a_task, a_post)
    np.testing.assert_allclose(J @ qdd, a_task, atol=1e-10)              # the task exactly
    Jp = np.linalg.pinv(J)
    np.testing.assert_allclose(qdd, Jp @ a_task + (np.eye(7) - Jp @ J) @ a_post, atol=1e-10)  # posture in the null space
    for _ in range(5):
        R = pin.exp3(rng.standard_normal(3))
        np.testing.assert_allclose(_log3(R), pin.log3(R), atol=1e-9)


def test_drift_is_the_derivative_of_the_jacobian(panda):
    from toolkit.robot.panda import TaskSpaceArm
    q, v = np.array(PANDA_READY), np.random.default_rng(9).standard_normal(7)
    arm = TaskSpaceArm.__new__(TaskSpaceArm)
    arm.robot, arm.nv, arm._zeros = panda, 7, np.zeros(7)
    arm._kinematics(panda.model, panda.model.createData(), q, v)
    eps = 1e-6
    Jf = lambda qq: pin.computeFrameJacobian(panda.model, panda.model.createData(), qq, panda.fid, pin.LOCAL_WORLD_ALIGNED)
    Jdot_v = (Jf(q + eps * v) - Jf(q - eps * v)) / (2 * eps) @ v
    np.testing.assert_allclose(arm.drift, Jdot_v, atol=1e-6)
    np.testing.assert_allclose(arm.twist, Jf(q) @ v, atol=1e-12)


@pytest.fixture(scope="module")
def panda_run(panda):
    from toolkit.study.run import run
    from toolkit.model.scenarios import build_scenario
    return run(build_scenario("paper"), "critic", seeds=(0,), robot=panda, robot_options=RobotOptions())


def test_panda_meets_the_targets(panda_run):
    rt = panda_run.robot
    assert rt.tracking_rms_m < 1e-4                       # the target (1.9e-6 m measured)
    assert panda_run.metrics[0]["K1_relerr_median"] < 0.01  # the target (0.49 % measured)
    assert rt.torque_peak_ratio < 1.0                     # every joint within its torque limit (0.69 on joint 2)
    assert rt.q.shape == (500, 7) and rt.x_ee.shape == (500, 3)
    # the stiff directions: y and z of the TCP stay at the offset's
    np.testing.assert_allclose(rt.x_ee[:, 1:], np.broadcast_to([0.0, 0.4], (500, 2)), atol=1e-4)


def test_start_configuration_outside_the_limits_names_it(panda):
    q = list(PANDA_READY)
    q[3] = 0.0  # joint 4's upper limit is -0.0698 rad
    with pytest.raises(InputError, match="q_start.*panda_joint4"):
        RobotOptions(q_start=tuple(q)).for_robot(panda).validated(0.1, panda)
    with pytest.raises(InputError, match="inner_loop"):
        RobotOptions(inner_loop="adaptive").for_robot(panda).validated(0.1, panda)


@pytest.mark.parametrize("args, match", [
    (["--robot", "planar2", "--inner-loop", "fuzzy"], "--inner-loop"),
    (["--robot", "panda", "--com-distance", "0.2"], "--com-distance"),
    (["--robot", "planar2", "--inner-loop", "adaptive", "--adaptation-gain", "0"], "--adaptation-gain"),
    (["--robot", "planar2", "--adaptation-gain", "-1"], "--adaptation-gain"),
    (["--robot", "planar2", "--q-start", "0.5", "7.0"], "--q-start"),
    (["--robot", "panda", "--q-start", "0", "-0.785", "0", "0.1", "0", "1.571", "0.785"], "--q-start"),
    (["--robot", "panda", "--env-offset", "0.2", "0"], "--env-offset"),
    (["--robot", "panda", "--inner-loop", "adaptive"], "inner_loop"),
    (["--robot", "planar2", "--accel-limit", "0"], "--accel-limit"),
    (["--robot", "planar2", "--force-ramp", "0.5"], "force_ramp"),
])
def test_robot_bad_input_exits_2_naming_the_argument(tmp_path, capsys, args, match):
    from toolkit.cli import main
    code = main(["simulate", "--steps", "5", "--out", str(tmp_path / "o"), "--no-progress", *args])
    assert code == 2
    assert match in capsys.readouterr().err


def test_panda_cli_outputs(tmp_path):
    from toolkit.cli import main
    out = tmp_path / "p"
    assert main(["simulate", "--robot", "panda", "--steps", "5", "--inner-log", "--out", str(out), "--no-progress"]) == 0
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    for col in ("q7", "tau7", "x_ee", "z_ee"):
        assert col in header
    data = json.loads((out / "summary.json").read_text())
    assert len(data["torque_peak_per_joint_Nm"]) == 7 and data["robot_settings"]["offset"] == [0.2, 0.0, 0.4]
    assert data["inner_loop"] == "computed-torque" and data["param_error_final"] is None
    assert (out / "inner.csv").read_text().splitlines()[0].split(",")[-1] == "tau7"


def test_warmed_kernels_are_the_ones_the_arm_runs():
    """``warm_kernels`` (which ``occ reproduce`` and ``occ compile`` run in their compile pool) compiles each
    kernel for exactly the argument types the arm passes: a run with ``occ reproduce``'s options and one with
    the defaults, in a fresh process after it, add no signature (else the run would compile on its own)."""
    import subprocess
    import sys
    code = (
        "from toolkit.robot import RobotOptions, load_robot\n"
        "from toolkit.robot.panda import KERNELS, warm_kernels\n"
        "from toolkit.study.run import run\n"
        "from toolkit.model.scenarios import build_scenario\n"
        "warm_kernels()\n"
        "before = [list(k.signatures) for k in KERNELS]\n"
        "panda = load_robot('panda')\n"
        "for options in (RobotOptions(inner_log=True).for_robot(panda), RobotOptions()):\n"
        "    run(build_scenario('paper', steps=3), 'critic', seeds=(0,), robot=panda, robot_options=options)\n"
        "after = [list(k.signatures) for k in KERNELS]\n"
        "assert all(len(s) == 1 for s in before), before\n"
        "assert after == before, (before, after)\n"
        "print('same signatures')\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "same signatures" in done.stdout

"""The command line: outputs, repeatability, overrides, and exit code 2 for bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.critics import registry
from toolkit.study.output import SUMMARY_KEYS

REQUIRED_COLUMNS = "k,t,x,p,xd,f,K1,K2,K1_opt,K2_opt,Ae,Be".split(",")


def _run(tmp_path, *args):
    out = tmp_path / "out"
    code = main(["simulate", *args, "--out", str(out), "--no-progress"])
    return code, out


def test_simulate_writes_trace_and_summary(tmp_path):
    code, out = _run(tmp_path, "--scenario", "paper", "--method", "critic", "--S1", "1", "--R1", "0.2", "--seed", "0")
    assert code == 0
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    assert header[:len(REQUIRED_COLUMNS)] == REQUIRED_COLUMNS
    rows = np.loadtxt(out / "trace.csv", delimiter=",", skiprows=1)
    assert rows.shape == (500, len(header))
    assert np.all(np.isfinite(rows))
    data = json.loads((out / "summary.json").read_text())
    for key in SUMMARY_KEYS:
        assert key in data
    assert data["method"] == registry.ALIASES["critic"] and data["scenario"] == "paper" and data["steps"] == 500  # the alias resolved


def test_same_seed_gives_byte_identical_trace(tmp_path):
    a = tmp_path / "a"
    b = tmp_path / "b"
    for d in (a, b):
        assert main(["simulate", "--scenario", "paper", "--method", "paper", "--seed", "3", "--out", str(d),
                     "--no-progress"]) == 0
    assert (a / "trace.csv").read_bytes() == (b / "trace.csv").read_bytes()
    c = tmp_path / "c"
    assert main(["simulate", "--scenario", "paper", "--method", "paper", "--seed", "4", "--out", str(c),
                 "--no-progress"]) == 0
    assert (a / "trace.csv").read_bytes() != (c / "trace.csv").read_bytes()


def test_flag_given_twice_takes_the_last_value(tmp_path):
    code, out = _run(tmp_path, "--steps", "50", "--steps", "80", "--method", "lqr")
    assert code == 0
    assert json.loads((out / "summary.json").read_text())["steps"] == 80


def test_env_file_sets_the_environment_and_the_steps(tmp_path):
    env = tmp_path / "env.csv"
    k = np.arange(120)
    Ae = 0.9 + 0.05 * np.sin(k / 20)
    Be = -0.2 + 0.0 * k
    env.write_text("Ae,Be\n" + "\n".join(f"{a!r},{b!r}" for a, b in zip(Ae.tolist(), Be.tolist())) + "\n")
    code, out = _run(tmp_path, "--scenario", "episodic", "--method", "critic", "--env-file", str(env))
    assert code == 0
    rows = np.loadtxt(out / "trace.csv", delimiter=",", skiprows=1)
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    assert rows.shape[0] == 120
    np.testing.assert_array_equal(rows[:, header.index("Ae")], Ae)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["retrigger"] == 300  # the scenario keeps the rest


def test_python_dash_m_toolkit(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "toolkit", "simulate", "--method", "lqr", "--steps", "20",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stdout


BAD = [
    (["--S1", "[[1, 2], [0, 1]]"], "S1"),
    (["--S1", "-1"], "S1"),
    (["--R1", "0"], "R1"),
    (["--R1", "-0.2"], "R1"),
    (["--forgetting", "1.5"], "forgetting"),
    (["--forgetting", "0"], "forgetting"),
    (["--method", "paper", "--rho0", "0"], "rho0"),
    (["--method", "paper", "--rho0", "-1"], "rho0"),
    (["--steps", "-5"], "steps"),
    (["--S1", "[[1, 0], [0, 1]]"], "S1"),
    (["--method", "nope"], "method"),
    (["--scenario", "nope"], "scenario"),
    (["--U", "0.99", "--G", "0"], "(U, G)"),
    (["--noise", "-1"], "noise"),
    (["--x0", "NaN"], "x0"),
]


@pytest.mark.parametrize("args,name", BAD)
def test_bad_input_exits_2_naming_the_argument(tmp_path, capsys, args, name):
    code, out = _run(tmp_path, *args)
    assert code == 2
    err = capsys.readouterr().err
    assert name in err
    assert "expected" in err or "one of" in err or "choose from" in err
    assert not (out / "trace.csv").exists()


@pytest.mark.parametrize("content,needle", [
    ("Ae,Be\n0.9,-0.1\nnan,-0.1\n", "finite"),
    ("Ae,Be\n0.9,-0.1\n0.9,inf\n", "finite"),
    ("Ae,Be\n0.9,-0.1\n0.9,abc\n", "expected a number"),
    ("Ae,Be\n0.9\n", "expected a number"),
    ("A,B\n0.9,-0.1\n", "expected the columns"),
    ("Ae,Be\n", "at least one row"),
    ("", "expected the columns"),
])
def test_bad_env_file_exits_2(tmp_path, capsys, content, needle):
    env = tmp_path / "env.csv"
    env.write_text(content)
    code, out = _run(tmp_path, "--env-file", str(env))
    assert code == 2
    err = capsys.readouterr().err
    assert "env-file" in err and needle in err


def test_missing_env_file_exits_2(tmp_path, capsys):
    code, _ = _run(tmp_path, "--env-file", str(tmp_path / "missing.csv"))
    assert code == 2
    assert "cannot read" in capsys.readouterr().err


def test_unwritable_output_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(["simulate", "--method", "lqr", "--steps", "10", "--out", str(blocker / "sub"), "--no-progress"])
    assert code == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize("args, match", [
    (["--robot", "planar2", "--inner-rate", "0"], "inner_rate"),
    (["--robot", "planar2", "--inner-rate", "1005"], "multiple of the outer rate"),
    (["--robot", "planar2", "--kp", "-1"], "kp"),
    (["--robot", "planar2", "--kd", "-1"], "kd"),
    (["--robot", "robots/missing.urdf", "--ee-frame", "ee"], "does not exist"),
    (["--robot", "planar2", "--ee-frame", "hand"], "no frame 'hand'"),
    (["--robot", "planar2", "--env-offset", "0.7", "0"], "out of reach"),
    (["--robot", "planar2", "--mass-mismatch", "-1.5"], "mass-mismatch"),
])
def test_robot_bad_input_exits_2(tmp_path, capsys, args, match):
    from toolkit.cli import main
    code = main(["simulate", "--steps", "5", "--out", str(tmp_path / "o"), "--no-progress", *args])
    assert code == 2
    assert match in capsys.readouterr().err


def test_robot_outputs(tmp_path):
    import json
    from toolkit.cli import main
    out = tmp_path / "r"
    assert main(["simulate", "--robot", "planar2", "--steps", "20", "--inner-log", "--out", str(out), "--no-progress"]) == 0
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    for col in ("q1", "q2", "dq1", "dq2", "tau1", "tau2", "x_ee", "y_ee", "K1", "K1_opt"):
        assert col in header
    data = json.loads((out / "summary.json").read_text())
    for key in ("tracking_rms_m", "tracking_max_m", "torque_peak_Nm"):
        assert isinstance(data[key], float)
    inner = (out / "inner.csv").read_text().splitlines()
    assert len(inner) == 1 + 20 * 100 and inner[0].startswith("t,x_ee")


def test_param_noise_is_refused_not_ignored(tmp_path, capsys):
    """The exploration noise is a setting of the run (--noise), never a method parameter."""
    code, out = _run(tmp_path, "--method", "critic", "--param", "noise=0.5", "--steps", "20")
    assert code == 2
    assert "--noise" in capsys.readouterr().err
    assert not (out / "summary.json").exists()


def test_summary_method_params_hold_no_noise(tmp_path):
    code, out = _run(tmp_path, "--method", "critic", "--noise", "0.05", "--steps", "30")
    assert code == 0
    data = json.loads((out / "summary.json").read_text())
    assert data["noise_sigma"] == 0.05 and "noise" not in data["method_params"]


def test_version_and_help_name_the_exit_codes(capsys):
    import toolkit

    assert main(["--version"]) == 0
    assert toolkit.__version__ in capsys.readouterr().out
    for command in ("simulate", "compare", "reproduce", "verify", "sweep", "bench"):
        assert main([command, "--help"]) == 0
        text = capsys.readouterr().out
        assert "exit codes" in text and "2 bad input" in text and "3 a run diverged" in text, command
        assert "issue" not in text.lower(), command  # the help speaks the project's words


def test_choices_are_listed_in_the_help(capsys):
    main(["simulate", "--help"])
    text = capsys.readouterr().out
    assert "{paper,episodic}" in text and "time-invariant" in text


def test_compile_reports_each_method_and_refuses_zero_workers(capsys):
    assert main(["compile", "--method", "lqr", "--method", "time-invariant", "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "compile: lqr ready in" in err and "compile: time-invariant ready in" in err and "(2/2," in err
    assert main(["compile", "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_precompile_adds_the_robot_and_certificate_kernels_as_two_more_jobs():
    """The Panda's inner-loop kernels and the certificate's compile beside the drivers when every method is
    compiled (occ compile, occ reproduce), or when asked; a list of methods alone compiles only those."""
    import io
    from toolkit.study.precompile import CERTIFICATE_KERNELS, ROBOT_KERNELS, precompile
    out = io.StringIO()
    done = precompile(["lqr"], workers=1, stream=out, extras=True)
    assert [c.method for c in done] == ["lqr", ROBOT_KERNELS, CERTIFICATE_KERNELS]
    assert "the Panda's inner loop and the certificate" in out.getvalue() and "(3/3," in out.getvalue()
    assert [c.method for c in precompile(["lqr"], workers=1, stream=False)] == ["lqr"]

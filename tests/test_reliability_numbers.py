"""Issue 24, classes 2 and 8: one strict reader for numbers (no booleans, no strings for floats, no digit
separators) at every door (``--param``, sweep files, case files, ``occ verify --param``, env CSV cells,
numeric flags), bounds relative to the problem's scale, and messages that name the real cause."""

from __future__ import annotations

import json

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.errors import InputError
from toolkit.model.scenarios import build_scenario


def _simulate(tmp_path, *extra, method="lstdq"):
    return main(["simulate", "--method", method, "--steps", "30", "--out", str(tmp_path / "o"), "--no-progress",
                 *extra])


@pytest.mark.parametrize("param", ["reg=true", 'reg="1e-6"', "require_h_pd=1", "reg=null"])
def test_simulate_param_is_read_strictly(tmp_path, capsys, param):
    """Was: ``--param reg=true`` ran with reg = 1.0; ``--param 'reg="1e-6"'`` recorded a string."""
    assert _simulate(tmp_path, "--param", param) == 2
    assert "reg" in capsys.readouterr().err or "require_h_pd" in param


@pytest.mark.parametrize("param", ["reg=true", 'reg="1e-6"'])
def test_verify_param_is_read_strictly(capsys, param):
    assert main(["verify", "--case", "lstdq_paper_S1-1_R1-0.2", "--seeds", "1", "--param", param]) == 2
    assert "reg" in capsys.readouterr().err


def test_verify_param_refuses_a_boolean_before_any_case(tmp_path, capsys):
    case = tmp_path / "c.toml"
    case.write_text('[[case]]\nname = "c"\nmethod = "lstdq"\nseeds = 1\ntolerances = {K1_median = 1.0}\n'
                    'params = {reg = true}\n')
    assert main(["verify", "--case-file", str(case)]) == 2
    assert "reg" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["true", '"1e-6"'])
def test_a_sweep_file_refuses_booleans_and_strings_for_numbers(tmp_path, capsys, value):
    config = tmp_path / "s.toml"
    config.write_text(f'scenario = "paper"\nmethod = "lstdq"\nsteps = 20\nseeds = 1\n[params]\nreg = {value}\n')
    assert main(["sweep", "--config", str(config), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "reg" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("cell", ["0_96", "1_0e-1", "0x1p-1", "true"])
def test_an_env_cell_with_digit_separators_is_refused(tmp_path, capsys, cell):
    """Was: ``0_96`` read as Ae = 96 (Python's float accepts digit separators)."""
    env = tmp_path / "e.csv"
    env.write_text("Ae,Be\n" + f"{cell},-0.1\n" * 5)
    assert main(["simulate", "--env-file", str(env), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "column Ae: expected a number" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--noise", "--forgetting", "--sample-time"])
def test_numeric_flags_refuse_digit_separators(tmp_path, capsys, flag):
    assert _simulate(tmp_path, flag, "1_0") == 2
    assert "expected a number" in capsys.readouterr().err


def test_tune_range_refuses_digit_separators(tmp_path, capsys):
    assert main(["tune", "--method", "lstdq", "--range", "reg=1_0:2", "--trials", "1", "--out", str(tmp_path / "t"),
                 "--no-progress"]) == 2


@pytest.mark.parametrize("weights", [{"S1": 1e-300}, {"S1": 1e-320}])
def test_a_negligible_tracking_weight_is_refused(weights):
    """Was: S1 = 1e-300 or 1e-320 passed the S1 = 0 check and gave inf metrics with status complete."""
    with pytest.raises(InputError, match="S1"):
        build_scenario("paper", steps=20, **weights)


def test_a_negligible_force_weight_is_refused():
    with pytest.raises(InputError, match="R1"):
        build_scenario("paper", steps=20, S1=1.0, R1=1e-300)


def test_only_the_ratio_of_the_weights_matters(tmp_path, capsys):
    """Was: a positive definite R1 = 2e-16 beside S1 = 1e-15 was refused as 'not positive definite'
    (an absolute tolerance): the weights' ratio is 5, as for S1 = 1, R1 = 0.2."""
    scenario = build_scenario("paper", steps=40, S1=1e-15, R1=2e-16)
    np.testing.assert_allclose(scenario.weights.R1, [[2e-16]])
    assert main(["simulate", "--method", "lqr", "--steps", "40", "--S1", "1e-15", "--R1", "2e-16",
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["K1_relerr_median"] == 0.0 and np.isfinite(summary["cost_ratio"])


@pytest.mark.parametrize("Ae,Be,name", [(0.96, -1e-320, "Be"), (0.0, -0.1, "Ae"), (1e-320, -0.1, "Ae")])
def test_an_environment_without_effect_is_refused(tmp_path, capsys, Ae, Be, name):
    """Was: Be = -1e-320 and Ae = 0 passed and gave inf metrics (with Ae = 0 the learned and the optimal K1
    are both exactly 0)."""
    env = tmp_path / "e.csv"
    env.write_text("Ae,Be\n" + f"{Ae!r},{Be!r}\n" * 20)
    assert main(["simulate", "--env-file", str(env), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert capsys.readouterr().err.startswith(f"occ: error: {name}:")


def test_a_huge_noise_is_named_not_blamed_on_the_closed_loop(tmp_path, capsys):
    """Was: ``--noise 1e308`` ended as 'diverged at step 0 (state size 0.4) ... the closed loop is unstable',
    after a NumPy overflow warning."""
    assert _simulate(tmp_path, "--noise", "1e308") == 2
    err = capsys.readouterr().err
    assert err.startswith("occ: error: noise:") and "unstable" not in err and "Warning" not in err
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["status"] == "failed" \
        if (tmp_path / "o").exists() else True


def test_no_numpy_warning_before_a_clean_refusal(tmp_path):
    """A refusal (exit 2) prints its one message, not the NumPy warnings of the checks before it."""
    import subprocess
    import sys

    env = tmp_path / "e.csv"
    env.write_text("Ae,Be\n" + "1e300,-1e300\n" * 5)
    proc = subprocess.run([sys.executable, "-m", "toolkit", "simulate", "--env-file", str(env), "--noise", "1e200",
                           "--out", str(tmp_path / "o"), "--no-progress"], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert "Warning" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


# class 3: one resource check before any allocation sized by input


@pytest.mark.parametrize("args,name", [
    (["simulate", "--steps", "100000000000000"], "steps"),
    (["simulate", "--env-file", "/dev/zero"], "--env-file"),
    (["tune", "--method", "paper", "--seeds", "1000-100000000"], "--seeds"),
])
def test_what_cannot_fit_is_refused_before_allocating(tmp_path, capsys, args, name):
    """Was: 'internal error: MemoryError ... please report it' (and /dev/zero read without bound)."""
    code = main([*args, "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"occ: error: {name}:") and "GiB" in err and "internal error" not in err

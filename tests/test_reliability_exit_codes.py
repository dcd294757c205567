"""Issue 12, class B: exit codes mean what they say: 2 bad input, 3 a diverged run (the message names
the step and the state's size), 1 a failed check or an internal error (a message, no traceback)."""

from __future__ import annotations

import json
import subprocess
import sys

from toolkit.cli import main


def _env(path, Ae, rows=60):
    path.write_text("Ae,Be\n" + f"{Ae},-0.1\n" * rows)
    return path


def test_an_exploding_env_file_is_a_divergence_exit_3(tmp_path, capsys):
    """Was: exit 2 with 'measurement g(k) at step 16: expected finite numbers' (bad input)."""
    env = _env(tmp_path / "e.csv", "1e10")
    code = main(["simulate", "--env-file", str(env), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 3, err
    # one rule in every path (tests/test_one_loop.py): the run stops at the first step whose position is
    # beyond the bound 1e100, the step the ensemble reports for the same run
    from toolkit.model.scenarios import build_scenario
    from toolkit.study.run import run

    step = run(build_scenario("paper", env_file=str(env)), "critic", traces=False).metrics[0]["diverged_step"]
    assert step is not None and 0 < step < 60
    assert f"diverged at step {step} " in err and "max|eta|" in err and "expected finite" not in err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["status"] == "diverged" and summary["diverged_step"] == step
    assert summary["state_size"] > 1e100  # the state's size at that step: past any meaningful number
    assert not (tmp_path / "o" / "trace.csv").exists()


def test_each_learning_method_diverges_with_exit_3(tmp_path, capsys):
    env = _env(tmp_path / "e.csv", "1e10")
    for method in ("paper", "indirect"):
        code = main(["simulate", "--method", method, "--env-file", str(env), "--out", str(tmp_path / method),
                     "--no-progress"])
        assert code == 3, (method, capsys.readouterr().err)


def test_a_bad_value_is_still_exit_2(tmp_path, capsys):
    env = tmp_path / "e.csv"
    env.write_text("Ae,Be\n1e10,nan\n")
    assert main(["simulate", "--env-file", str(env), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "Be" in capsys.readouterr().err


def test_an_internal_error_is_exit_1_with_a_message_not_a_traceback(tmp_path):
    """A bug (here: the run path made to fail) exits 1 with a one-line message naming the error."""
    code = ("import sys, toolkit.study.run as r\n"
            "def boom(*a, **k): raise ZeroDivisionError('planted')\n"
            "r.run = boom\n"
            "from toolkit.cli import main\n"
            f"sys.exit(main(['simulate', '--steps', '5', '--out', {str(tmp_path / 'o')!r}, '--no-progress']))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 1, proc.stderr
    assert "internal error: ZeroDivisionError: planted" in proc.stderr and "Traceback" not in proc.stderr
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["status"] == "failed"


def test_a_failed_check_is_exit_1(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[[case]]\nname = "strict"\nmethod = "time-invariant"\nseeds = 1\ntolerances = {K1_median = 0.0}\n')
    assert main(["verify", "--case-file", str(f)]) == 1

"""occ reproduce and occ verify (issue 4)."""

import json

import pytest

from toolkit.cli import main
from toolkit.study.ownership import MARKER


@pytest.mark.slow  # every case of occ verify, 20 seeds each
def test_verify_passes_for_the_improved_critic(capsys):
    from toolkit.study.verify import CASES

    assert main(["verify"]) == 0  # every case, 20 seeds each
    out = capsys.readouterr().out
    assert f"{len(CASES)} of {len(CASES)} cases within tolerance" in out and len(CASES) == 10  # issue 20 added the family case


def test_verify_fails_for_a_detuned_critic(capsys):
    # exploration at 1 % of the run's noise, aiming at a 1000 % standard error of K1: the data hardly excite
    # the Q-function (K1 median 4.5 % when written, against 0.5 %)
    assert main(["verify", "--case", "paper_S1-1_R1-0.2", "--seeds", "3", "--param", "explore_min=0.01",
                 "--param", "accuracy=10"]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert main(["verify", "--case", "paper_S1-1_R1-0.2", "--seeds", "3", "--method", "paper"]) == 1


def test_verify_case_file(tmp_path, capsys):
    f = tmp_path / "cases.toml"
    f.write_text('[[case]]\nname = "short"\nscenario = "paper"\nR1 = 0.05\nseeds = 2\n')
    assert main(["verify", "--case-file", str(f)]) == 0
    assert "short" in capsys.readouterr().out


def test_verify_on_two_processes_gives_the_rows_of_one():
    """``occ verify`` runs cases on one process per core: the same rows, in the cases' order (wall time aside)."""
    from toolkit.study.verify import Case, verify

    cases = [Case("short-lqr", method="lqr", seeds=2), Case("short-critic", R1=0.05, seeds=3),
             Case("short-episodic", scenario="episodic", method="lqr", seeds=1)]
    drop = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    one, two = verify(cases), verify(cases, workers=2)
    assert [r["case"] for r in two] == ["short-lqr", "short-critic", "short-episodic"]
    assert drop(two) == drop(one)


def test_a_divergence_pickles_whole():
    """A worker process's DivergenceError reaches its parent with its fields (was: unpickling failed)."""
    import pickle

    from toolkit.errors import DivergenceError

    back = pickle.loads(pickle.dumps(DivergenceError(11, "the position is beyond 1e100", state_size=4e109)))
    assert (back.step, back.reason, back.state_size, str(back)) == (
        11, "the position is beyond 1e100", 4e109, "diverged at step 11 (state size max|eta| = 4e+109): the position is beyond 1e100")


@pytest.mark.parametrize("text, match", [
    ('[[case]]\nname = "x"\nlambda = 0.9\n', "unknown fields"),
    ('[[case]]\nscenario = "paper"\n', "'name' is required"),
    ('[[case]]\nname = "x"\n[case.tolerances]\nK3 = 1\n', "unknown tolerances"),
    ('name = "x"\n', "expected one or more"),
    ('[[case\n', "not valid TOML"),
])
def test_bad_case_file_exits_2(tmp_path, capsys, text, match):
    f = tmp_path / "cases.toml"
    f.write_text(text)
    assert main(["verify", "--case-file", str(f)]) == 2
    assert match in capsys.readouterr().err


def test_unknown_case_exits_2(capsys):
    assert main(["verify", "--case", "nope"]) == 2
    assert "unknown cases" in capsys.readouterr().err


def test_reproduce_unwritable_out_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["reproduce", "--out", str(blocker / "sub"), "--no-progress"]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.slow  # the whole of occ reproduce (about half a minute warm)
def test_reproduce_writes_every_figure_and_the_report(tmp_path):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--no-progress"]) == 0
    names = {p.name for p in out.iterdir()}
    for fig in ("fig02_trajectories_S1-1_R1-0.2.png", "fig03_forces_S1-1_R1-0.2.png", "fig04_gains_S1-1_R1-0.2.png",
                "fig05_trajectories_S1-1_R1-0.01.png", "fig10_gains_S1-0.5_R1-0.2.png", "fig11_trajectories_methods.png",
                "fig12_forces_methods.png", "episodic_gains_methods.png", "episodic_errors_methods.png",
                "episodic_trajectories_S1-1_R1-0.2.png", "episodic_gains_S1-1_R1-0.2.png", "robot_joints_torques_tracking.png",
                "robot_arm_in_the_plane.png", "robot_panda_configuration_torques.png", "tuning_pareto.png",
                "episodic_exploration_cost.png",
                "report.md", "report.json"):
        assert fig in names
    assert not [n for n in names if n.startswith(".") and n != MARKER]  # no temporary left behind (the marker
    # of ownership, toolkit.study.ownership, is the result set's own)
    report = json.loads((out / "report.json").read_text())
    assert all(c["passed"] for c in report["checks"] if c.get("gating", True)), \
        [c for c in report["checks"] if not c["passed"]]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".rep.")]

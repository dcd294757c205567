"""The tuning protocol (``occ tune``): deterministic, resumable, every bad input named (exit 2)."""

from __future__ import annotations

import csv
import json

import pytest

from toolkit.cli import main
from toolkit.errors import InputError
from toolkit.study import tune as tune_mod

ARGS = ["tune", "--method", "paper", "--scenario", "paper", "--steps", "120", "--seeds", "1000-1002",
        "--batch", "3", "--no-progress"]


def _trials(folder):
    return list(csv.DictReader(open(folder / "trials.csv")))


def test_same_seed_and_budget_give_the_same_trials_and_best(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([*ARGS, "--trials", "7", "--out", str(a)]) == 0
    assert main([*ARGS, "--trials", "7", "--out", str(b)]) == 0
    assert (a / "trials.csv").read_bytes() == (b / "trials.csv").read_bytes()
    best = [json.loads((d / "best.json").read_text())["best"] for d in (a, b)]
    assert best[0]["number"] == best[1]["number"] and best[0]["params"] == best[1]["params"]
    rows = _trials(a)
    assert len(rows) == 7 and len({r["forgetting"] for r in rows}) == 7  # seven distinct trials


def test_an_interrupted_study_resumes_to_the_uninterrupted_result(tmp_path):
    whole, part = tmp_path / "whole", tmp_path / "part"
    assert main([*ARGS, "--trials", "7", "--out", str(whole)]) == 0
    assert main([*ARGS, "--trials", "4", "--out", str(part)]) == 0  # stopped after 4 (mid-batch)
    # a trial asked but never told (a kill during its evaluation) is evaluated again on resume
    import optuna

    study = optuna.load_study(study_name="paper@paper", storage=f"sqlite:///{part / 'study.db'}")
    config = tune_mod.make_config("paper", "paper", trials=7, seeds=range(1000, 1003), batch=3, steps=120)
    study.sampler = tune_mod._sampler(config, len(study.trials))
    study.ask(tune_mod._distributions(config.space))
    assert main([*ARGS, "--trials", "7", "--out", str(part)]) == 0
    assert (part / "trials.csv").read_bytes() == (whole / "trials.csv").read_bytes()


def test_the_objectives_penalise_instability_fallback_and_divergence():
    good = {"diverged_step": None, "K1_relerr_median": 0.01, "cost_ratio": 2.0, "unstable_steps_after_warmup": 0,
            "K1_relerr_p95": 0.1}
    (k1, cost), _ = tune_mod.objectives([good, good], [{}, {}], 100)
    assert (k1, cost) == (0.01, 2.0)
    bad = {**good, "unstable_steps_after_warmup": 10}
    (k1u, _), info = tune_mod.objectives([good, bad], [{}, {"watchdog_step": 3}], 100)
    assert k1u == pytest.approx(0.01 + tune_mod.UNSTABLE_PENALTY * 10 / 200 + tune_mod.FALLBACK_PENALTY * 0.5)
    (k1d, costd), _ = tune_mod.objectives([good, {**good, "diverged_step": 5}], [{}, {}], 100)
    assert k1d == costd == tune_mod.DIVERGED


@pytest.mark.parametrize("extra, word", [
    (["--method", "nosuch"], "--method"),
    (["--method", "lqr"], "method"),
    (["--trials", "0"], "trials"),
    (["--range", "forgetting=0.9:0.5"], "range forgetting"),
    (["--range", "forgetting=0.5:1.5"], "domain"),
    (["--range", "rho0=0:10:log"], "log"),
    (["--range", "nosuch=1:2"], "nosuch"),
    (["--range", "forgetting"], "--range"),
    (["--seeds", "3-5"], "seeds"),
    (["--seeds", "a-b"], "--seeds"),
    (["--batch", "0"], "batch"),
])
def test_bad_input_exits_2_naming_it(tmp_path, capsys, extra, word):
    # the later of a repeated option wins (argparse), so ``extra`` overrides the defaults before it
    assert main([*ARGS, "--trials", "2", "--out", str(tmp_path / "o"), *extra]) == 2
    assert word in capsys.readouterr().err


def test_an_unwritable_out_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main([*ARGS, "--trials", "2", "--out", str(blocker / "sub")]) == 2
    assert "--out" in capsys.readouterr().err


def test_a_study_with_other_settings_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert main([*ARGS, "--trials", "2", "--out", str(out)]) == 0
    assert main([*ARGS, "--trials", "2", "--seed", "1", "--out", str(out)]) == 2
    assert "other settings" in capsys.readouterr().err


def test_make_config_refuses_evaluation_seeds():
    with pytest.raises(InputError, match="disjoint"):
        tune_mod.make_config("paper", "paper", seeds=range(5))

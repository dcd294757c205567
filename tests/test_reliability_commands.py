"""Issue 24, class 7: every ``occ`` subcommand (and every benchmark of ``occ bench``) runs, cheaply, in a
test: parametrised over the parser's own subcommands, so a new one is covered (its cheap invocation is
added to CHEAP, or this test fails naming it). Was: ``occ bench longrun``, a README command, always failed
with ``AttributeError: 'DriftCritic' object has no attribute 'stats'`` and its record named lstdq while
running drift."""

from __future__ import annotations

import argparse
import json

import pytest

from toolkit.cli import _parser, main
from toolkit.critics import registry

SWEEP = 'scenario = "paper"\nmethod = "lqr"\nsteps = 20\nseeds = 2\n[grid]\nnoise = [0.0, 0.1]\n'


def _subcommands() -> list[str]:
    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(sub.choices)


def _bench_choices() -> list[str]:
    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    which = next(a for a in sub.choices["bench"]._actions if a.dest == "which")
    return list(which.choices)


CHEAP = {  # the cheapest invocation of each subcommand; {out} and {config} are filled in
    "simulate": ["simulate", "--method", "lqr", "--steps", "20", "--out", "{out}", "--no-progress"],
    "compare": ["compare", "--scenario", "paper", "--seeds", "1", "--method", "lqr"],
    "verify": ["verify", "--case", "lstdq_paper_S1-1_R1-0.2", "--seeds", "1"],
    "sweep": ["sweep", "--config", "{config}", "--out", "{out}", "--workers", "1", "--no-progress"],
    "tune": ["tune", "--method", "paper", "--trials", "2", "--batch", "2", "--seeds", "1000", "--steps", "30",
             "--out", "{out}", "--no-progress"],
    "certify": ["certify", "--env-file", "{env}", "--gains", "{gains}"],
    "compile": ["compile", "--method", "lqr", "--workers", "1"],
    "bench": None,  # one case per benchmark: BENCH
}
BENCH = {
    "core": ["bench", "core"],
    "longrun": ["bench", "longrun", "--steps", "40000"],
    "robot": ["bench", "robot"],
    "ensemble": ["bench", "ensemble", "--batch", "2", "--steps", "600"],
    "dimension": ["bench", "dimension", "--steps", "200"],
    "generalise": ["bench", "generalise", "--tasks", "1", "--method", "lqr:noise=0", "--family-option", "steps=200",
                   "--family-option", "warmup=20", "--no-figures", "--no-progress"],
}
SLOW = {"bench core", "bench robot", "bench dimension", "bench longrun"}
ELSEWHERE = {"reproduce": ("test_report.py", "test_reproduce_writes_every_figure_and_the_report")}
"""Subcommands whose cheapest run is a whole study another test runs already (and checks more of)."""

CASES = [c for c in _subcommands() if c != "bench" and c not in ELSEWHERE] + [f"bench {w}" for w in _bench_choices()]


def test_the_subcommands_run_elsewhere_are_run_there():
    from pathlib import Path

    for command, (file, test) in ELSEWHERE.items():
        text = (Path(__file__).parent / file).read_text()
        assert f"def {test}(" in text and f'main(["{command}"' in text, (command, file, test)


def _args(case: str, tmp_path) -> list[str]:
    if case.startswith("bench "):
        which = case.split()[1]
        assert which in BENCH, f"occ bench {which}: add its cheapest invocation to BENCH"
        return BENCH[which]
    assert case in CHEAP, f"occ {case}: add its cheapest invocation to CHEAP"
    config = tmp_path / "sweep.toml"
    config.write_text(SWEEP)
    env, gains = tmp_path / "env.csv", tmp_path / "gains.csv"  # 20 steps of a stable contact, a fixed gain
    env.write_text("Ae,Be\n" + "0.5,-0.1\n" * 20)
    gains.write_text("K1\n" + "0.5\n" * 20)  # Ae - Be K1 = 0.55: certified
    return [a.format(out=tmp_path / "out", config=config, env=env, gains=gains) for a in CHEAP[case]]


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.slow) if c in SLOW else c for c in CASES])
def test_every_subcommand_runs(tmp_path, capsys, case):
    code = main(_args(case, tmp_path))
    out, err = capsys.readouterr()
    assert code in (0, 1) if case == "verify" else code == 0, err  # 1: a check failed, not an error
    assert "internal error" not in err and "Traceback" not in err, err
    if case == "bench longrun":
        record = json.loads(out.strip().splitlines()[-1])
        assert record["method"] == registry.ALIASES["critic"] and record["finite"]  # the method it ran, not lstdq


def test_the_readme_command_list_is_covered():
    """Every subcommand of the README's command list is one the parser has (so the test above runs it)."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    listed = set(re.findall(r"^occ ([a-z]+)", readme, flags=re.MULTILINE))
    assert listed and listed <= set(_subcommands()), listed - set(_subcommands())
    benches = set(re.findall(r"^occ bench ([a-z]+)", readme, flags=re.MULTILINE))
    assert benches <= set(_bench_choices()), benches

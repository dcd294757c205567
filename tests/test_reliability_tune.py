"""Issue 24, class 5: a tuning study whose every interruption resumes to the uninterrupted result.

Was: ``occ tune`` killed while a batch was set up left a trial with 0 or 2 of its 5 parameters, and every
rerun exited 1 with ``internal error: KeyError: 'forgetting_fast'``; interrupted between two trials of a
batch, the rerun gave other parameters for the later trials than an uninterrupted study (the old test
covered the first ten random trials only, where this cannot show). Here the study is interrupted before
every write to its storage in turn (the points a SIGKILL or Ctrl-C can fall between), through random and
TPE trials alike, and each rerun must give the uninterrupted trials. Trials are scored by a cheap stand-in
for a run, so the test is about the protocol only."""

from __future__ import annotations

import csv

import optuna.storages
import pytest

from toolkit.cli import main
from toolkit.study import tune as tune_mod

ARGS = ["tune", "--method", "critic", "--scenario", "paper", "--steps", "20", "--seeds", "1000",
        "--trials", "12", "--batch", "4", "--no-progress"]  # trials 0-9 random, 10-11 by TPE


def _stand_in(config, params):
    """A deterministic score of the parameters (the protocol, not a run, is under test)."""
    values = sorted(params.values())
    return (sum(abs(v - 0.5) for v in values), 1.0 + values[0]), {"K1_relerr_median": values[-1]}


def _rows(folder):
    return [(r["number"], r["K1"], r["cost_ratio"], tuple(sorted((k, v) for k, v in r.items() if k not in
             ("number", "K1", "cost_ratio")))) for r in csv.DictReader(open(folder / "trials.csv"))]


class _Stop:
    """Raise KeyboardInterrupt before the storage write number ``at`` (None: never; count them)."""

    def __init__(self, at):
        self.at, self.count = at, 0

    def __call__(self, original):
        def wrapper(*args, **kwargs):
            if self.at is not None and self.count >= self.at:
                raise KeyboardInterrupt("planted")
            self.count += 1
            return original(*args, **kwargs)
        return wrapper


WRITES = [name for name in dir(optuna.storages.RDBStorage)
          if name.startswith(("_create_new_trial", "set_trial_", "set_study_", "create_new_study"))]


def _patch(monkeypatch, stop):
    for name in WRITES:
        monkeypatch.setattr(optuna.storages.RDBStorage, name, stop(getattr(optuna.storages.RDBStorage, name)))


@pytest.mark.slow
def test_every_interruption_resumes_to_the_uninterrupted_study(tmp_path, monkeypatch, capsys):
    from toolkit.study import figures

    monkeypatch.setattr(tune_mod, "evaluate", _stand_in)
    monkeypatch.setattr(figures, "tuning_pareto", lambda *a, **k: None)  # the figure is not under test
    whole = tmp_path / "whole"
    counter = _Stop(None)
    with monkeypatch.context() as m:
        _patch(m, counter)
        assert main([*ARGS, "--out", str(whole)]) == 0
    expected = _rows(whole)
    assert len(expected) == 12 and counter.count >= 12
    for at in range(counter.count):
        part = tmp_path / f"part{at}"
        with monkeypatch.context() as m:
            _patch(m, _Stop(at))
            assert main([*ARGS, "--out", str(part)]) == 130  # interrupted before write number ``at``
        code = main([*ARGS, "--out", str(part)])
        assert code == 0, (at, capsys.readouterr().err)
        assert _rows(part) == expected, f"interrupted before write {at}"

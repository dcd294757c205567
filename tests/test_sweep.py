"""occ sweep: the table equals occ simulate, resumes without redoing cells, and a Dask LocalCluster gives the same table."""

import csv
import json

import pytest

from toolkit.cli import main
from toolkit.study.sweep import read_metrics, run_sweep
from toolkit.study.sweep_config import load_config

EXAMPLE = """
scenario = "episodic"
method = "drift"
steps = {steps}
seeds = {seeds}
[grid]
forgetting = [0.95, 0.98]
noise = [0.1, 0.3]
"""


def _write(tmp_path, text, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_table_equals_occ_simulate(tmp_path, capsys):
    """The issue's example file (shorter): one row per cell and seed, the grid's columns, seed, and
    the summary.json metrics under the same names with the same values (compared exactly)."""
    cfg = _write(tmp_path, EXAMPLE.format(steps=700, seeds="[0, 1, 2, 3]"))
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "out"), "--no-progress", "--workers", "1"]) == 0
    rows = read_metrics(tmp_path / "out" / "metrics.csv")
    assert len(rows) == 16
    header = next(csv.reader(open(tmp_path / "out" / "metrics.csv")))
    assert header[:5] == ["cell", "forgetting", "noise", "method", "seed"]
    assert {r["seed"] for r in rows} == {0, 1, 2, 3}
    row = next(r for r in rows if r["forgetting"] == 0.98 and r["noise"] == 0.3 and r["seed"] == 2)
    assert main(["simulate", "--scenario", "episodic", "--steps", "700", "--seed", "2", "--method", "drift", "--forgetting", "0.98",
                 "--noise", "0.3", "--out", str(tmp_path / "sim"), "--no-progress"]) == 0
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    for key in ("K1_relerr_median", "K1_relerr_p95", "K2_relerr_median_excited", "K2_relerr_p95_excited",
                "settle_step", "frozen_subopt_median", "frozen_subopt_p95", "unstable_steps", "cost", "cost_lqr"):
        assert row[key] == summary[key], key
    figures = sorted(p.name for p in (tmp_path / "out" / "figures").iterdir())
    assert figures == ["heatmap_forgetting_noise.png", "vs_forgetting.png", "vs_noise.png"]
    assert "16 rows" in capsys.readouterr().out


def test_an_interrupted_sweep_resumes_without_redoing_finished_cells(tmp_path):
    cfg = load_config(_write(tmp_path, EXAMPLE.format(steps=300, seeds=5)))
    out = tmp_path / "out"
    first = run_sweep(cfg, out, workers=1, show_progress=False, figures=False)
    assert first["chunks_run"] == 4 and first["rows_reused"] == 0
    table = (out / "metrics.csv").read_text()
    chunk = next((out / "cells").glob("*/*.json"))  # as if the sweep had stopped before this chunk
    chunk.unlink()
    second = run_sweep(cfg, out, workers=1, show_progress=False, figures=False)
    assert second["chunks_run"] == 1 and second["rows_reused"] == 15
    assert (out / "metrics.csv").read_text() == table
    more = load_config(_write(tmp_path, EXAMPLE.format(steps=300, seeds=7)))  # two more seeds per cell
    third = run_sweep(more, out, workers=1, show_progress=False, figures=False)
    assert third["chunks_run"] == 4 and third["rows_reused"] == 20 and third["rows"] == 28


@pytest.mark.slow  # spawns two worker processes
def test_local_processes_give_the_table_of_one_process(tmp_path):
    cfg = load_config(_write(tmp_path, EXAMPLE.format(steps=300, seeds=3)))
    run_sweep(cfg, tmp_path / "one", workers=1, show_progress=False, figures=False)
    info = run_sweep(cfg, tmp_path / "two", workers=2, show_progress=False, figures=False)
    assert info["where"] == "2 local processes"
    assert (tmp_path / "one" / "metrics.csv").read_text() == (tmp_path / "two" / "metrics.csv").read_text()


@pytest.mark.slow  # starts a Dask LocalCluster of two processes
def test_a_dask_local_cluster_gives_the_table_of_the_local_run(tmp_path):
    """2 parameters x 20 seeds through a LocalCluster on loopback (2 worker processes)."""
    distributed = pytest.importorskip("distributed")
    cfg = load_config(_write(tmp_path, EXAMPLE.format(steps=400, seeds=20)))
    run_sweep(cfg, tmp_path / "local", workers=1, show_progress=False, figures=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        info = run_sweep(cfg, tmp_path / "dask", scheduler=cluster.scheduler_address, show_progress=False,
                         figures=False)
    assert info["where"].startswith("dask tcp://127.0.0.1")
    local = (tmp_path / "local" / "metrics.csv").read_text()
    assert local.count("\n") == 1 + 4 * 20
    assert (tmp_path / "dask" / "metrics.csv").read_text() == local


@pytest.mark.parametrize("text,needle", [
    ("seeds = [0\n", "not a valid TOML file"),
    ("seeds = [0]\nbogus = 1\n", "unknown keys ['bogus']"),
    ("seeds = [0]\nmethod = 'drift'\n[grid]\nforgeting = [0.9]\n", "unknown parameters ['forgeting']"),
    ("seeds = [0]\nmethod = 'drift'\n[grid]\nforgetting = [0.9, 1.5]\n", "forgetting: expected a number in (0.0, 1.0], got 1.5"),
    ("seeds = [0]\n[grid]\nnoise = [-1]\n", "noise: expected a number >= 0"),
    ("seeds = [0]\n[grid]\nR1 = [0.2, -1]\n", "R1"),
    ("seeds = [0]\n[grid]\nenv = ['missing.csv']\n", "missing.csv"),
    ("seeds = [0]\nmethod = 'lqr'\n[grid]\nforgetting = [0.9]\n", "unknown parameters ['forgetting']"),
    ("seeds = [0]\n[grid]\nmethod = ['drift', 'lqr']\nforgetting = [0.9]\n", "method 'lqr' has no parameters"),
    ("seeds = [1, 1]\n", "each seed once"),
    ("seeds = [0]\nsteps = 0\n", "steps: expected an integer >= 1"),
    ("seeds = [0]\nmethod = 'drift'\n[grid]\nforgetting = []\n", "non-empty list"),
])
def test_bad_sweep_files_exit_2_before_any_work(tmp_path, capsys, text, needle):
    cfg = _write(tmp_path, text)
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_exits_2(tmp_path, capsys):
    pytest.importorskip("distributed")
    cfg = _write(tmp_path, EXAMPLE.format(steps=100, seeds=1))
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9",
                 "--scheduler-timeout", "1", "--no-progress"]) == 2
    assert "cannot reach a Dask scheduler at 'tcp://127.0.0.1:9'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_bad_workers_exit_2(tmp_path, capsys):
    cfg = _write(tmp_path, EXAMPLE.format(steps=100, seeds=1))
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    assert "--workers: expected an integer >= 1" in capsys.readouterr().err


def test_a_failing_chunk_names_its_cell(tmp_path):
    """A chunk that fails in a worker process (here: a scenario the worker cannot build) stops the
    sweep with an error naming the cell and its seeds."""
    from toolkit.study.sweep import ChunkError, _on_processes, plan

    cfg = load_config(_write(tmp_path, EXAMPLE.format(steps=100, seeds=2)))
    chunks = plan(cfg, tmp_path / "out")[:2]
    chunks[1] = dict(chunks[1], scenario="bogus")
    with pytest.raises(ChunkError, match=r"cell \{'forgetting': 0.95, 'noise': 0.3\} \(seeds 0..1\) failed: InputError"):
        list(_on_processes(chunks, 2, 1))

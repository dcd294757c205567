"""Issue 12, class C: a result set is one unit, never stale. ``occ simulate`` and ``occ reproduce``
write into a temporary folder beside ``--out`` and swap it in whole; a running, failed, diverged or
interrupted run leaves a status file, never an older set looking current; files get the umask.

Fault injection: SIGKILL at seeded random moments of ``occ simulate``; after each kill the folder
holds a complete set of the new run, a set marked as running (the kill), or nothing; a rerun gives
files identical to an uninterrupted run, except the wall-time field ``wall_s`` of summary.json.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toolkit.cli import main
from toolkit.critics import registry
from toolkit.study.ownership import MARKER, write_marker  # the toolkit's ownership marker, in every folder it writes

PY = [sys.executable, "-m", "toolkit"]
WALL_TIME_FIELDS = ("wall_s",)  # differ between any two runs; everything else must be identical


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _without_wall_time(data: dict) -> dict:
    return {k: v for k, v in data.items() if k not in WALL_TIME_FIELDS}


def _set_state(out: Path, seed: int, earlier: dict) -> str:
    """What a folder holds after a kill: 'nothing', 'running' (marked incomplete), 'complete' (a whole
    set of this run: the summary's seed and a trace with one row per step), or 'not started': the
    earlier set byte for byte, when the kill came before the run passed its input checks (interpreter
    start, imports, validation) and so before it touched the folder."""
    if not out.exists():
        return "nothing"
    names = sorted(p.name for p in out.iterdir() if p.name != MARKER)
    if {p.name: p.read_bytes() for p in out.iterdir()} == earlier:
        return "not started"
    data = _summary(out)
    if data["status"] == "running":
        assert names == ["summary.json"], names
        return "running"
    assert data["status"] == "complete" and data["seed"] == seed, data
    rows = (out / "trace.csv").read_text().splitlines()
    assert len(rows) == data["steps"] + 1
    return "complete"


def test_a_diverged_rerun_does_not_leave_the_earlier_set(tmp_path, capsys):
    """Was: a rerun into a used --out that diverged (exit 3) left the earlier trace.csv and summary.json."""
    out = tmp_path / "o"
    assert main(["simulate", "--method", "lqr", "--steps", "20", "--out", str(out), "--no-progress"]) == 0
    env = tmp_path / "e.csv"
    env.write_text("Ae,Be\n" + "1e10,-0.1\n" * 60)
    assert main(["simulate", "--env-file", str(env), "--out", str(out), "--no-progress"]) == 3
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == ["summary.json"]
    data = _summary(out)
    # x(k) is about 0.4 * 1e10^k (the critic starts from K = 0): the first position beyond the bound 1e100
    # is that of step 11, where every path stops (tests/test_one_loop.py)
    assert data["status"] == "diverged" and data["diverged_step"] == 11 and data["method"] == registry.ALIASES["critic"]


def test_a_plain_run_after_inner_log_drops_the_old_inner_csv(tmp_path):
    """Was: --robot planar2 --inner-log, then a plain run into the same --out, kept the old inner.csv."""
    out = tmp_path / "o"
    assert main(["simulate", "--robot", "planar2", "--inner-log", "--steps", "10", "--out", str(out),
                 "--no-progress"]) == 0
    assert (out / "inner.csv").exists()
    assert main(["simulate", "--steps", "10", "--out", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == ["summary.json", "trace.csv"]


def test_a_folder_with_other_files_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["simulate", "--steps", "5", "--out", str(out), "--no-progress"]) == 2
    assert "--out" in capsys.readouterr().err and (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == ["notes.txt"]


def test_files_get_the_umask(tmp_path):
    out = tmp_path / "o"
    code = ("import os, sys; os.umask(0o027)\nfrom toolkit.cli import main\n"
            f"sys.exit(main(['simulate', '--method', 'lqr', '--steps', '5', '--out', {str(out)!r}, '--no-progress']))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    assert (out.stat().st_mode & 0o777) == 0o750
    for f in out.iterdir():
        assert (f.stat().st_mode & 0o777) == 0o640, f


def test_an_input_error_before_the_run_leaves_the_earlier_set_untouched(tmp_path):
    out = tmp_path / "o"
    assert main(["simulate", "--method", "lqr", "--steps", "12", "--out", str(out), "--no-progress"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["simulate", "--method", "lqr", "--steps", "-1", "--out", str(out), "--no-progress"]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing started: nothing changed


def test_sigterm_marks_the_set_interrupted_and_removes_the_temporary_folder(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([*PY, "simulate", "--method", "lstdq", "--steps", "300000", "--out", str(out),
                             "--no-progress"], stderr=subprocess.PIPE, text=True)  # seconds of per-step work
    deadline = time.time() + 60
    while not (out / "summary.json").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert _summary(out)["status"] == "interrupted"
    assert not list(tmp_path.glob(".o.*")), list(tmp_path.glob(".o.*"))


@pytest.mark.slow  # five occ simulate processes per seed
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sigkill_of_simulate_at_random_moments(tmp_path, seed):
    """An older complete set of seed 7 is in --out; a run of seed 3 is killed at a random moment."""
    args = ["simulate", "--method", "critic", "--steps", "400", "--no-progress"]
    ref = tmp_path / "ref"
    subprocess.run([*PY, *args, "--seed", "3", "--out", str(ref)], check=True, capture_output=True)
    out = tmp_path / "o"
    subprocess.run([*PY, *args, "--seed", "7", "--out", str(out)], check=True, capture_output=True)
    earlier = {p.name: p.read_bytes() for p in out.iterdir()}
    start = time.perf_counter()
    subprocess.run([*PY, *args, "--seed", "3", "--out", str(tmp_path / "timing")], check=True, capture_output=True)
    duration = time.perf_counter() - start
    delay = random.Random(seed).uniform(0.0, duration)  # seeded: the same kill moments on every run
    proc = subprocess.Popen([*PY, *args, "--seed", "3", "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    state = _set_state(out, 3, earlier)
    assert state in ("nothing", "running", "complete", "not started")
    print(f"kill after {delay:.2f} s of {duration:.2f} s: {state}")
    subprocess.run([*PY, *args, "--seed", "3", "--out", str(out)], check=True, capture_output=True)
    assert (out / "trace.csv").read_bytes() == (ref / "trace.csv").read_bytes()
    assert _without_wall_time(_summary(out)) == _without_wall_time(_summary(ref))
    assert not [p for p in tmp_path.glob(".o.*")], "the rerun removes the killed run's temporary folder"


@pytest.mark.slow  # an occ reproduce process run for seconds, then stopped
def test_sigterm_of_reproduce_leaves_no_temporary_folder_and_no_old_report(tmp_path):
    """One kill of occ reproduce in the suite (it takes a minute whole); more in benchmarks/kill_reproduce.py."""
    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.md").write_text("# an old report\n")
    (out / "fig02_old.png").write_bytes(b"old")
    write_marker(out, "reproduce", ["report.md", "fig02_old.png"])  # an earlier set, proven by its marker
    proc = subprocess.Popen([*PY, "reproduce", "--out", str(out), "--no-progress"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(random.Random(12).uniform(3.0, 8.0))
    assert proc.poll() is None, "reproduce ended before the kill"
    state = json.loads((out / "report.json").read_text())["status"]
    assert state == "running" and sorted(p.name for p in out.iterdir() if p.name != MARKER) == ["report.json"]
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert json.loads((out / "report.json").read_text())["status"] == "interrupted"
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == ["report.json"]
    assert not list(tmp_path.glob(".rep.*")), list(tmp_path.glob(".rep.*"))


@pytest.mark.slow  # a cold compile started, then stopped: about 10 s
def test_sigterm_of_reproduce_while_it_compiles_marks_it_interrupted_and_stops_the_compiles(tmp_path):
    """Was: a signal during the compile ahead (before the run's ``try``) left the status "running" with
    exit 130, and the pool's exit waited for the compiles in its workers to finish."""
    out = tmp_path / "rep"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty-cache")}  # every driver compiles: minutes
    proc = subprocess.Popen([*PY, "reproduce", "--out", str(out), "--no-progress"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 60
    while not (out / "report.json").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)  # the compile's workers are started and busy
    assert proc.poll() is None, "reproduce ended before the kill"
    assert json.loads((out / "report.json").read_text())["status"] == "running"
    stopped = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert time.monotonic() - stopped < 30, "the compiles ran on after the signal"
    assert json.loads((out / "report.json").read_text())["status"] == "interrupted"


def test_a_closed_pipe_ends_quietly():
    """Was: ``occ compare ... | head -1`` ended in 'occ: internal error: BrokenPipeError' (exit 1)."""
    proc = subprocess.Popen([*PY, "compare", "--scenario", "paper", "--seeds", "2", "--method", "lqr"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader goes away before the table is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert "error" not in err and "Traceback" not in err, err

"""Issue 12, classes D and E: a sweep resumes by content, never by path, and its worker processes
end with it. Fault injection: SIGKILL of ``occ sweep`` at seeded random moments; the rerun's
metrics.csv is byte-identical to an uninterrupted run's (metrics.csv holds no wall-time field)."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toolkit.cli import main
from toolkit.study.sweep import read_metrics

PY = [sys.executable, "-m", "toolkit"]
CONFIG = 'scenario = "paper"\nmethod = "critic"\nseeds = 4\nblock = 2\n[grid]\nenv = ["e.csv"]\nnoise = [0.1, 0.2]\n'


def _env_text(Ae: float) -> str:
    return "Ae,Be\n" + f"{Ae},-0.09\n" * 40


def _setup(root: Path, Ae: float = 0.96) -> Path:
    sw = root / "sw"
    sw.mkdir(parents=True, exist_ok=True)
    (sw / "e.csv").write_text(_env_text(Ae))
    (sw / "s.toml").write_text(CONFIG)
    return sw / "s.toml"


def _sweep(capsys, config, out, *extra) -> tuple[int, str, str]:
    code = main(["sweep", "--config", str(config), "--out", str(out), "--workers", "1", "--no-progress",
                 "--no-figures", *extra])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_an_edited_env_file_is_not_reused(tmp_path, capsys):
    """Was: the edited CSV reused the old chunks ('3 reused') and reported the old file's metrics."""
    config = _setup(tmp_path)
    out = tmp_path / "out"
    assert _sweep(capsys, config, out)[0] == 0
    before = read_metrics(out / "metrics.csv")
    (config.parent / "e.csv").write_text(_env_text(0.5))
    code, stdout, err = _sweep(capsys, config, out)
    assert code == 0 and "(0 reused, 4 chunks run" in stdout
    assert "inputs match no cell" in err
    after = read_metrics(out / "metrics.csv")
    assert [r["cost_lqr"] for r in after] != [r["cost_lqr"] for r in before]
    fresh = tmp_path / "fresh"
    assert _sweep(capsys, config, fresh)[0] == 0
    assert (fresh / "metrics.csv").read_bytes() == (out / "metrics.csv").read_bytes()


def test_a_chunk_edited_by_hand_is_rerun_and_said_so(tmp_path, capsys):
    """Was: a chunk with a metric set to 123.0 by hand was copied into metrics.csv."""
    config = _setup(tmp_path)
    out = tmp_path / "out"
    assert _sweep(capsys, config, out)[0] == 0
    good = (out / "metrics.csv").read_bytes()
    chunk = sorted((out / "cells").glob("*/*.json"))[0]
    data = json.loads(chunk.read_text())
    data["rows"][0]["K1_relerr_median"] = 123.0
    chunk.write_text(json.dumps(data))
    code, stdout, err = _sweep(capsys, config, out)
    assert code == 0 and "1 chunks run" in stdout and "checksum" in err and "rerun" in err
    assert (out / "metrics.csv").read_bytes() == good
    assert "123.0" not in (out / "metrics.csv").read_text()


def test_the_same_sweep_through_a_differently_written_path_reuses(tmp_path, capsys, monkeypatch):
    """Was: sw/s.toml and s.toml (from inside sw) gave different cell keys and everything reran."""
    config = _setup(tmp_path)
    out = tmp_path / "out"
    monkeypatch.chdir(tmp_path)
    assert _sweep(capsys, "sw/s.toml", out)[0] == 0
    monkeypatch.chdir(tmp_path / "sw")
    code, stdout, _ = _sweep(capsys, "s.toml", out)
    assert code == 0 and "(8 reused, 0 chunks run" in stdout
    monkeypatch.chdir(tmp_path)
    code, stdout, _ = _sweep(capsys, str(config.resolve()), out)
    assert code == 0 and "(8 reused, 0 chunks run" in stdout


def test_a_chunk_of_another_package_version_is_rerun(tmp_path, capsys):
    config = _setup(tmp_path)
    out = tmp_path / "out"
    assert _sweep(capsys, config, out)[0] == 0
    for chunk in (out / "cells").glob("*/*.json"):
        data = json.loads(chunk.read_text())
        data["inputs"]["version"] = "0.0.1"
        from toolkit.study.sweep import _checksum

        data["checksum"] = _checksum({k: data[k] for k in ("values", "inputs", "rows")})
        chunk.write_text(json.dumps(data))
    code, stdout, err = _sweep(capsys, config, out)
    assert code == 0 and "(0 reused, 4 chunks run" in stdout and "inputs differ" in err


def _children(pid: int) -> set[int]:
    kids = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.add(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow  # a sweep process with two spawned workers
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_the_parent_ends_its_workers(tmp_path):
    """Was: SIGKILL of the sweep's process left its worker processes running."""
    config = _setup(tmp_path)
    config.write_text(config.read_text().replace("seeds = 4", "seeds = 400"))  # 400 chunks: long enough to kill
    proc = subprocess.Popen([*PY, "sweep", "--config", str(config), "--out", str(tmp_path / "out"), "--workers", "2",
                             "--no-progress", "--no-figures"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    workers = set()
    while time.time() < deadline and len(workers) < 2:
        workers = {p for p in _children(proc.pid) if "spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes().decode(
            errors="replace")} if proc.poll() is None else set()
        time.sleep(0.1)
    assert len(workers) == 2, "the sweep did not start its two workers"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    assert not [p for p in workers if _alive(p)], "workers outlived their parent"


@pytest.mark.slow  # sweep processes killed and rerun
@pytest.mark.parametrize("seed", [0, 1])
def test_sigkill_of_sweep_at_random_moments(tmp_path, seed, capsys):
    config = _setup(tmp_path)
    reference = tmp_path / "ref"
    assert _sweep(capsys, config, reference)[0] == 0
    out = tmp_path / "out"
    def command(folder):
        return [*PY, "sweep", "--config", str(config), "--out", str(folder), "--workers", "2", "--no-progress",
                "--no-figures"]

    args = command(out)
    start = time.perf_counter()
    subprocess.run(command(tmp_path / "timing"), check=True, capture_output=True)
    duration = time.perf_counter() - start
    delay = random.Random(seed).uniform(0.0, duration)
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    print(f"kill after {delay:.2f} s of {duration:.2f} s: chunks saved "
          f"{len(list(out.glob('cells/*/*.json'))) if out.exists() else 0}")
    if out.exists() and (out / "sweep.json").exists():
        status = json.loads((out / "sweep.json").read_text())["status"]
        assert status in ("running", "complete")
        assert (out / "metrics.csv").exists() == (status == "complete")  # never a table beside a running sweep
    code, stdout, _ = _sweep(capsys, config, out)
    assert code == 0
    assert (out / "metrics.csv").read_bytes() == (reference / "metrics.csv").read_bytes()
    assert json.loads((out / "sweep.json").read_text())["status"] == "complete"

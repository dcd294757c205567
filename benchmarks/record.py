"""The speed record: the figures a regression would move, measured side by side in one command.

    python benchmarks/record.py                 # every figure (about 10 min on 2 cores)
    python benchmarks/record.py --quick         # no cold compile, the ensemble at batch 100 (about 2 min)
    python benchmarks/record.py --only start    # one group: start | simulate | ensemble | step | verify

Each figure is measured in its own process (``sys.executable -m toolkit ...``), so a process's start, its
imports and its loads from Numba's cache count, as a user meets them. One JSON object per line on stdout,
then a markdown table of the medians; ``benchmarks/README.md`` keeps the table of a run with the machine's
load beside it (a figure measured while other jobs ran is an upper bound).

* ``start``: ``occ --help`` and ``occ --version``, median of 5.
* ``simulate``: the first ``occ simulate --scenario paper --method critic`` as a new user runs it (``auto``:
  interpreted, nothing to compile), the same compiled with an empty Numba cache (``NUMBA_CACHE_DIR`` set to
  an empty folder: the whole compile), and compiled from a warm cache; median of 3 (the cold one once).
* ``ensemble``: ``occ bench ensemble --batch B`` for ``lstdq`` and the default critic at 1 and 2 threads
  (``NUMBA_NUM_THREADS``): seed-steps per second and the process's peak memory.
* ``step``: ``benchmarks/critic_step_cost.py``: microseconds per seed-step of each critic, one thread.
* ``verify``: ``occ verify`` (every case), warm.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
GROUPS = ("start", "simulate", "ensemble", "step", "verify")


def _load() -> float:
    return os.getloadavg()[0]


def _timed(cmd: list[str], env: dict | None = None) -> tuple[float, str]:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"record: {' '.join(cmd)} failed ({done.returncode}): {done.stderr[-2000:]}")
    return wall, done.stdout


def _emit(rows: list, record: dict) -> None:
    record["load_1min"] = round(_load(), 2)
    rows.append(record)
    print(json.dumps(record), flush=True)


def _occ(*args: str) -> list[str]:
    return [sys.executable, "-m", "toolkit", *args]


def start(rows: list, quick: bool) -> None:
    for flag in ("--help", "--version"):
        walls = [_timed(_occ(flag))[0] for _ in range(5)]
        _emit(rows, {"figure": f"occ {flag}", "wall_s": round(statistics.median(walls), 3), "target_s": 0.3})


def simulate(rows: list, quick: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "out")
        base = ["simulate", "--scenario", "paper", "--method", "critic", "--out", out, "--no-progress"]
        walls = [_timed(_occ(*base))[0] for _ in range(3)]
        _emit(rows, {"figure": "occ simulate --scenario paper (auto: interpreted)",
                     "wall_s": round(statistics.median(walls), 2), "target_s": 15.0})
        if not quick:
            wall, _ = _timed(_occ(*base, "--engine", "compiled"), env={"NUMBA_CACHE_DIR": str(Path(tmp) / "cache")})
            _emit(rows, {"figure": "occ simulate --scenario paper --engine compiled, empty cache", "wall_s": round(wall, 1)})
        _timed(_occ(*base, "--engine", "compiled"))  # the package's own cache: compile it once if it is cold
        walls = [_timed(_occ(*base, "--engine", "compiled"))[0] for _ in range(3)]
        _emit(rows, {"figure": "occ simulate --scenario paper --engine compiled, warm cache",
                     "wall_s": round(statistics.median(walls), 2), "target_s": 1.5})


def ensemble(rows: list, quick: bool) -> None:
    batch = "100" if quick else "1000"
    for method in ("lstdq", "critic"):
        for threads in ("1", "2"):
            _, stdout = _timed(_occ("bench", "ensemble", "--batch", batch, "--method", method),
                               env={"NUMBA_NUM_THREADS": threads})
            line = json.loads(stdout.strip().splitlines()[-1])
            _emit(rows, {"figure": f"occ bench ensemble --batch {batch} --method {method}", "threads": int(threads),
                         "seed_steps_per_s": line["seed_steps_per_s"], "peak_rss_mb": line["peak_rss_mb"],
                         "target_seed_steps_per_s": 10_000_000, "target_peak_rss_mb": 1024})


def step(rows: list, quick: bool) -> None:
    _, stdout = _timed([sys.executable, str(HERE / "critic_step_cost.py")])
    for line in stdout.strip().splitlines():
        item = json.loads(line)
        _emit(rows, {"figure": f"us per seed-step, {item['method']} {json.dumps(item['params'])}",
                     "us_per_seed_step": item["us_per_seed_step"], "threads": 1})


def verify(rows: list, quick: bool) -> None:
    _timed(_occ("verify"))  # compile or load what it runs
    wall, _ = _timed(_occ("verify"))
    _emit(rows, {"figure": "occ verify (every case), warm", "wall_s": round(wall, 1), "target_s": 20.0})


def _table(rows: list) -> str:
    lines = ["| figure | threads | value | target | load |", "|---|---|---|---|---|"]
    for r in rows:
        if "wall_s" in r:
            value, target = f"{r['wall_s']} s", f"{r['target_s']} s" if "target_s" in r else ""
        elif "seed_steps_per_s" in r:
            value = f"{r['seed_steps_per_s'] / 1e6:.2f} M seed-steps/s, {r['peak_rss_mb']:.0f} MB"
            target = ">= 10 M, <= 1024 MB"
        else:
            value, target = f"{r['us_per_seed_step']} us", ""
        lines.append(f"| {r['figure']} | {r.get('threads', '')} | {value} | {target} | {r['load_1min']} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="no cold compile; the ensemble at batch 100")
    parser.add_argument("--only", action="append", choices=GROUPS, default=None, help="one group (repeatable)")
    args = parser.parse_args()
    rows: list = []
    for name in args.only or GROUPS:
        globals()[name](rows, args.quick)
    print(_table(rows))


if __name__ == "__main__":
    main()

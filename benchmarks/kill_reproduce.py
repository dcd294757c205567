"""Fault injection for ``occ reproduce`` (issue 12, class C), run by hand (a few minutes):

    python benchmarks/kill_reproduce.py [WORKDIR] [KILLS]

An uninterrupted reference run; then KILLS runs into a second folder, each SIGKILLed at a seeded
random moment of the reference's duration, the folder inspected after each (a complete set, a
report.json saying ``running``, or nothing); then one uninterrupted rerun, compared with the
reference: every figure byte for byte and report.json without its wall-time fields (``wall_s``, top
level and per row). report.md is left out of the comparison: it prints the wall times in its text.
"""

from __future__ import annotations

import json
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

CMD = [sys.executable, "-m", "toolkit", "reproduce", "--no-progress", "--out"]


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k != "wall_s"}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def state(out: Path) -> str:
    if not out.exists():
        return "nothing"
    names = sorted(p.name for p in out.iterdir())
    status = json.loads((out / "report.json").read_text())["status"]
    if status == "complete":
        assert "report.md" in names and any(n.endswith(".png") for n in names), names
        return "complete"
    assert names == ["report.json"], names
    return status


def main(root: Path, kills: int) -> int:
    root.mkdir(parents=True, exist_ok=True)
    ref, out = root / "ref", root / "out"
    shutil.rmtree(ref, ignore_errors=True)
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    subprocess.run([*CMD, str(ref)], check=False, stdout=subprocess.DEVNULL)
    duration = time.perf_counter() - start
    print(f"reference run: {duration:.1f} s, {state(ref)}")
    for seed in range(kills):
        delay = random.Random(seed).uniform(0.0, duration)
        proc = subprocess.Popen([*CMD, str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        leftovers = sorted(p.name for p in root.glob(".out.*"))
        print(f"kill {seed} after {delay:.1f} s: {state(out)}; temporary folders left by the kill: {leftovers}")
    subprocess.run([*CMD, str(out)], check=False, stdout=subprocess.DEVNULL)
    print(f"rerun: {state(out)}; temporary folders after it: {sorted(p.name for p in root.glob('.out.*'))}")
    same_json = _strip(json.loads((ref / "report.json").read_text())) == _strip(json.loads((out / "report.json").read_text()))
    figs = sorted(p.name for p in ref.glob("*.png"))
    differing = [f for f in figs if (ref / f).read_bytes() != (out / f).read_bytes()]
    print(f"report.json equal without wall_s: {same_json}; {len(figs)} figures, differing: {differing}")
    return 0 if same_json and not differing and sorted(p.name for p in out.glob("*.png")) == figs else 1


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/kill_reproduce"),
                  int(sys.argv[2]) if len(sys.argv) > 2 else 3))

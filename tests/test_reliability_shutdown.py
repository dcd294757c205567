"""Issue 24, classes 4 and 9: one shutdown path from the first instruction of ``main`` on (SIGTERM,
SIGHUP and Ctrl-C in the first half second exit 130 with one line, no traceback); local workers of
``occ tune`` die with their parent even by SIGKILL; ``occ --help`` imports nothing heavy."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

LAUNCH = ("import sys\n"
          "from toolkit.cli import main\n"
          "print('ready', flush=True)\n"
          "sys.exit(main(sys.argv[1:]))\n")


def _launch(args, **kw):
    proc = subprocess.Popen([sys.executable, "-c", LAUNCH, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)
    assert proc.stdout.readline().strip() == "ready"
    return proc


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGINT"])
@pytest.mark.parametrize("delay", [0.01, 0.1, 0.25, 0.5])
def test_a_signal_in_the_first_half_second_exits_130_with_a_message(tmp_path, sig, delay):
    """Was: SIGTERM/SIGHUP during the argument parsing (the registry's import, about 0.5 s) exited
    143/129 with no message, and Ctrl-C printed a traceback of 13-58 lines."""
    proc = _launch(["simulate", "--steps", "30", "--out", str(tmp_path / "o"), "--no-progress"])
    time.sleep(delay)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:  # the run was faster than the delay: nothing to interrupt
        pytest.skip("the run finished before the signal")
    assert proc.returncode == 130, (proc.returncode, err)
    assert "occ: interrupted" in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err


def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _descendants(pid: int) -> set[int]:
    todo, seen = [pid], set()
    while todo:
        for c in _children(todo.pop()):
            if c not in seen:
                seen.add(c)
                todo.append(c)
    return seen


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc")
def test_tune_workers_end_with_a_killed_parent(tmp_path):
    """Was: ``occ tune --workers 2 | ...`` killed by SIGKILL left its workers and the resource tracker
    alive under PID 1 for minutes, holding the pipe open so the reader hung."""
    proc = subprocess.Popen([sys.executable, "-m", "toolkit", "tune", "--method", "paper", "--trials", "40",
                             "--batch", "4", "--seeds", "1000-1001", "--steps", "200", "--workers", "2",
                             "--out", str(tmp_path / "t"), "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    kids = set()
    while time.monotonic() < deadline and len(kids) < 3:  # two workers and the resource tracker
        kids = _descendants(proc.pid)
        time.sleep(0.2)
    assert len(kids) >= 3, kids
    time.sleep(1.0)
    kids = _descendants(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    alive = [k for k in kids if _alive(k)]
    for k in alive:  # do not leave them behind when the test fails
        os.kill(k, signal.SIGKILL)
    assert not alive, f"processes left alive after the parent's SIGKILL: {alive}"
    assert proc.stdout.read() is not None  # the pipe reached its end: no process holds it open


def test_help_and_version_import_nothing_heavy():
    """Issue 22 item 3: ``occ --help`` and ``occ --version`` import neither NumPy nor Numba (nor CasADi)."""
    for flag in ("--help", "--version"):
        code = ("import sys, runpy\n"
                f"sys.argv = ['occ', {flag!r}]\n"
                "try:\n"
                "    runpy.run_module('toolkit', run_name='__main__')\n"
                "except SystemExit:\n"
                "    pass\n"
                "heavy = [m for m in ('numpy', 'numba', 'casadi', 'control', 'pinocchio') if m in sys.modules]\n"
                "print('HEAVY', heavy, file=sys.stderr)\n")
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
        assert "HEAVY []" in proc.stderr, (flag, proc.stderr[-500:])


DEFERRED = ("import os, signal, sys, time, weakref\n"
            "from toolkit import shutdown\n"
            "shutdown.install(); shutdown.arm()\n"
            "def spin():\n"
            "    end = time.perf_counter() + 0.2\n"
            "    while time.perf_counter() < end:\n"
            "        pass\n"
            "class Held:\n"
            "    def __del__(self):\n"
            "        os.kill(os.getpid(), signal.SIGTERM)\n"
            "        spin()  # the handler runs here, inside __del__\n"
            "class Value:\n"
            "    pass\n"
            "def fire(_ref):\n"
            "    os.kill(os.getpid(), signal.SIGTERM)\n"
            "    spin()  # inside a weakref callback\n"
            "try:\n"
            "    if sys.argv[1] == 'del':\n"
            "        obj = Held(); del obj\n"
            "    else:\n"
            "        obj = Value(); ref = weakref.ref(obj, fire); del obj\n"
            "    spin(); spin()\n"
            "    print('not raised')\n"
            "except KeyboardInterrupt as exc:\n"
            "    print('raised', exc)\n")


@pytest.mark.parametrize("where", ["del", "weakref"])
def test_a_signal_inside_a_finaliser_is_raised_after_it_not_lost(where):
    """Was: a SIGTERM that arrived in a ``__del__`` (llvmlite's ``ObjectRef.__del__``) or a weakref callback
    raised its KeyboardInterrupt there, Python printed "Exception ignored" and went on: ``occ reproduce``
    ran to its end and exited 0 (2 of 27 SIGTERMs at 2-15 s). The signal is taken again once that code is left."""
    proc = subprocess.run([sys.executable, "-c", DEFERRED, where], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "raised signal SIGTERM", (proc.stdout, proc.stderr[-800:])
    assert "Exception ignored" not in proc.stderr, proc.stderr[-800:]

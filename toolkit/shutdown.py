"""One shutdown path for ``occ`` and every process it starts.

* In the command's process, :func:`install` (the first thing ``occ`` does) makes SIGTERM, SIGHUP and
  Ctrl-C end ``occ`` with one line and exit 130: at once while it parses and imports (nothing is written
  yet), and once :func:`arm`-ed (the command starts) as a :class:`KeyboardInterrupt` whose ``finally``
  blocks remove temporary files and mark the result as interrupted. A second signal while that cleanup
  runs is ignored, so the cleanup finishes.
* In each local worker process (sweeps' chunks, tuning's trials), :func:`worker_start` is the pool's
  initializer: the worker ends when its parent ends, even by SIGKILL (which runs no code in the parent),
  and ignores Ctrl-C (the parent, in the same process group, handles it and stops the pool).

Cheap to import: no NumPy.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

__all__ = ["install", "arm", "restore", "worker_start", "local_cores"]

_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP", "SIGINT") if hasattr(signal, name))
_state = {"stopping": False, "armed": False}


def _terminate(signum, frame):
    if _state["stopping"]:  # the cleanup of the first signal is running: let it finish
        return
    _state["stopping"] = True
    name = signal.Signals(signum).name
    if not _state["armed"]:
        # Nothing is written before the command starts, so there is nothing to clean up: end at once. (A
        # KeyboardInterrupt raised inside the import of a compiled module, NumPy's, leaves that module
        # half-initialised: imported again, it fails with "cannot load module more than once".)
        os.write(2, f"occ: interrupted (signal {name})\n".encode())
        os._exit(130)
    raise KeyboardInterrupt(f"signal {name}")


def install() -> dict:
    """Make SIGTERM, SIGHUP and SIGINT (Ctrl-C) end ``occ`` with exit 130 and one line: at once until
    :func:`arm`, then as a :class:`KeyboardInterrupt` whose ``finally`` blocks clean up. Returns the
    previous handlers (for :func:`restore`). Outside the main thread (a test calling ``main`` from a
    thread) nothing is changed."""
    _state.update(stopping=False, armed=False)
    previous = {}
    for sig in _SIGNALS:
        try:
            previous[sig] = signal.signal(sig, _terminate)
        except ValueError:  # not the main thread
            pass
    return previous


def arm() -> None:
    """From here on (the command's modules are imported, it may start writing) a signal raises
    :class:`KeyboardInterrupt`, so the command removes its temporary files and marks its result."""
    _state["armed"] = True


def restore(previous: dict) -> None:
    for sig, handler in previous.items():
        signal.signal(sig, handler)


def worker_start(parent: int) -> None:
    """In each local worker process: end when the parent ``parent`` ends, even by SIGKILL. On Linux the
    kernel sends SIGKILL when the parent dies (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread
    polls ``os.getppid()`` and exits once the parent is gone. Ctrl-C is the parent's to handle."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # pragma: no cover - the initializer runs in the worker's main thread
        pass
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="occ-parent-watchdog", daemon=True).start()


def local_cores() -> int:
    """The cores this process may run on (its CPU affinity where the platform has one): how many local
    worker processes a pool of ``occ`` starts by default."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)

"""One shutdown path for ``occ`` and every process it starts.

* In the command's process, :func:`install` (the first thing ``occ`` does) makes SIGTERM and SIGHUP end
  the run as Ctrl-C does: a :class:`KeyboardInterrupt` whose ``finally`` blocks remove temporary files
  and mark the result as interrupted; the CLI prints one line and exits 130. A second signal while
  that cleanup runs is ignored, so the cleanup finishes.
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

__all__ = ["install", "restore", "worker_start"]

_SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)
_state = {"stopping": False}


def _terminate(signum, frame):
    if _state["stopping"]:  # the cleanup of the first signal is running: let it finish
        return
    _state["stopping"] = True
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def install() -> dict:
    """Make SIGTERM and SIGHUP raise :class:`KeyboardInterrupt` in the main thread; return the previous
    handlers (for :func:`restore`). Outside the main thread (a test calling ``main`` from a thread) nothing
    is changed."""
    _state["stopping"] = False
    previous = {}
    for sig in _SIGNALS:
        try:
            previous[sig] = signal.signal(sig, _terminate)
        except ValueError:  # not the main thread
            pass
    return previous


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

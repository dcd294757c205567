"""One shutdown path for ``occ`` and every process it starts.

* In the command's process, :func:`install` (the first thing ``occ`` does) makes SIGTERM, SIGHUP and
  Ctrl-C end ``occ`` with one line and exit 130: at once while it parses and imports (nothing is written
  yet), and once :func:`arm`-ed (the command starts) as a :class:`KeyboardInterrupt` whose ``finally``
  blocks remove temporary files and mark the result as interrupted. A second signal while that cleanup
  runs is ignored, so the cleanup finishes. A signal that arrives where an exception is lost or leaves
  a library half-way (a ``__del__``, a weakref callback, an import, llvmlite's or Numba's callbacks from
  C++) is taken again 10 ms later, until it arrives where it can be raised (:func:`_deferred`); so is
  one whose exception Python reported as "ignored" in code it could not recognise (:func:`_unraisable`).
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
_state = {"stopping": False, "armed": False, "signum": None, "hook": None}

RETRY_S = 0.01
"""Seconds after which a signal that arrived in a frame of :func:`_deferred` is sent again."""

_DEFER_FILES = (f"{os.sep}llvmlite{os.sep}", "<frozen importlib", f"{os.sep}weakref.py")
_DEFER_NAMES = ("__del__", "_raw_object_cache_notify", "_raw_object_cache_getbuffer", "_unraisable")


def _deferred(frame) -> bool:
    """Whether the signal arrived in a frame (or a caller of one) where a :class:`KeyboardInterrupt` must
    not be raised. Raised in a ``__del__`` (llvmlite's ``ObjectRef``) or a weakref callback (a
    ``WeakValueDictionary``'s), Python prints "Exception ignored" and goes on: the signal is lost and the
    command runs to its end. A ``__del__`` of an LLVM object stopped half-way may also free it twice.
    Imports are here for the reason :func:`_terminate` gives."""
    while frame is not None:
        code = frame.f_code
        if code.co_name in _DEFER_NAMES or any(part in code.co_filename for part in _DEFER_FILES):
            return True
        frame = frame.f_back
    return False


def _again(signum) -> None:
    """Send ``signum`` to this process again in :data:`RETRY_S` seconds (from a timer thread: sent from
    here, the handler would run in the code that sent it)."""
    _state["stopping"] = False
    retry = threading.Timer(RETRY_S, os.kill, (os.getpid(), signum))
    retry.daemon = True
    retry.start()


def _unraisable(unraisable) -> None:
    """``sys.unraisablehook`` while :func:`install`-ed: the KeyboardInterrupt of a signal, raised in a
    weakref callback or a finaliser :func:`_deferred` does not know and there "ignored" by Python, is taken
    again; any other report goes to the hook that was there before."""
    exc = unraisable.exc_value
    if isinstance(exc, KeyboardInterrupt) and _state["stopping"] and _state["signum"] is not None \
            and str(exc).startswith("signal "):
        _again(_state["signum"])
        return
    (_state["hook"] or sys.__unraisablehook__)(unraisable)


def _terminate(signum, frame):
    if _state["stopping"]:  # the cleanup of the first signal is running: let it finish
        return
    _state.update(stopping=True, signum=signum)
    name = signal.Signals(signum).name
    if not _state["armed"]:
        # Nothing is written before the command starts, so there is nothing to clean up: end at once. (A
        # KeyboardInterrupt raised inside the import of a compiled module, NumPy's, leaves that module
        # half-initialised: imported again, it fails with "cannot load module more than once".)
        os.write(2, f"occ: interrupted (signal {name})\n".encode())
        os._exit(130)
    if _deferred(frame):
        _again(signum)
        return
    raise KeyboardInterrupt(f"signal {name}")


def install() -> dict:
    """Make SIGTERM, SIGHUP and SIGINT (Ctrl-C) end ``occ`` with exit 130 and one line: at once until
    :func:`arm`, then as a :class:`KeyboardInterrupt` whose ``finally`` blocks clean up. Returns the
    previous handlers (for :func:`restore`). Outside the main thread (a test calling ``main`` from a
    thread) nothing is changed."""
    _state.update(stopping=False, armed=False, signum=None)
    previous = {}
    for sig in _SIGNALS:
        try:
            previous[sig] = signal.signal(sig, _terminate)
        except ValueError:  # not the main thread
            pass
    if previous and sys.unraisablehook is not _unraisable:
        _state["hook"] = sys.unraisablehook
        sys.unraisablehook = _unraisable
    return previous


def arm() -> None:
    """From here on (the command's modules are imported, it may start writing) a signal raises
    :class:`KeyboardInterrupt`, so the command removes its temporary files and marks its result."""
    _state["armed"] = True


def restore(previous: dict) -> None:
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    if previous and sys.unraisablehook is _unraisable:
        sys.unraisablehook = _state["hook"] or sys.__unraisablehook__
        _state["hook"] = None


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

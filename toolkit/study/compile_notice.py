"""A line on stderr when a command compiles a driver: what is compiling, and, when it is done, how long it took.

Numba compiles a driver the first time a process runs it for a method, unless its cache holds it: minutes on a
2-core machine, in silence. :func:`compile_notice` listens to Numba's ``numba:compile`` event, which fires
for a compile only (a load from the cache does not trigger it), and prints one line when an outermost compile
has run for :data:`QUIET_S` seconds and one when it ends::

    occ: compiling the drift driver engine.fused.run_range (once: Numba caches it for the next runs) ...
    occ: compiled the drift driver engine.fused.run_range in 212.4 s

``occ compile`` compiles every method ahead, in parallel (:mod:`toolkit.study.precompile`).
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time

__all__ = ["compile_notice", "QUIET_S"]

QUIET_S = 2.0
"""A compile shorter than this many seconds passes without a line (the small kernels: a fraction of a second)."""


def _method_of(args) -> str:
    """The registered method a driver is being compiled for, from its argument types (a critic's state)."""
    from ..engine.protocol import _KERNELS  # lazy: loaded by the time a driver compiles

    for arg in args or ():
        cls = getattr(arg, "instance_class", None)
        if cls in _KERNELS:
            return _KERNELS[cls].name
    return ""


@contextlib.contextmanager
def compile_notice(stream=None, enabled: bool = True):
    """Within the block, print a line on ``stream`` (default stderr) when Numba starts an outermost compile
    and when it ends (nested compiles, the functions a driver calls, are part of it), for a compile that takes
    longer than :data:`QUIET_S`."""
    if not enabled:
        yield
        return
    from numba.core import event  # lazy: Numba (1 s)

    out = sys.stderr if stream is None else stream

    class _Notice(event.Listener):
        depth, started, what, timer, shown = 0, 0.0, "", None, [False]

        def _show(self, what, shown):
            shown[0] = True
            print(f"occ: compiling {what} (once: Numba caches it for the next runs) ...", file=out, flush=True)

        def on_start(self, ev):
            self.depth += 1
            if self.depth == 1:
                self.started = time.perf_counter()
                data = ev.data or {}
                func = getattr(data.get("dispatcher"), "py_func", None)
                name = f"{func.__module__.removeprefix('toolkit.')}.{func.__name__}" if func else "a kernel"
                method = _method_of(data.get("args"))
                self.what = f"the {method} driver {name}" if method else name
                self.shown = [False]
                self.timer = threading.Timer(QUIET_S, self._show, (self.what, self.shown))
                self.timer.daemon = True
                self.timer.start()

        def on_end(self, ev):
            self.depth -= 1
            if self.depth == 0:
                self.timer.cancel()
                if self.shown[0]:
                    print(f"occ: compiled {self.what} in {time.perf_counter() - self.started:.1f} s", file=out,
                          flush=True)

    with event.install_listener("numba:compile", _Notice()):
        yield

"""A progress bar on stderr for work longer than a second (no dependency).

On a terminal it redraws one line; elsewhere (a log file, CI) it prints a plain line every 10 %."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """``Progress(total, label)``; ``advance(n)``; ``close()``. Draws only after ``delay`` seconds."""

    def __init__(self, total: int, label: str = "", stream=None, delay: float = 1.0, enabled: bool = True):
        self.total, self.label = max(int(total), 1), label
        self.stream = stream if stream is not None else sys.stderr
        self.delay, self.enabled = delay, enabled
        self.done = 0
        self.start = time.perf_counter()
        self._last = 0.0
        self._drawn = False
        isatty = getattr(self.stream, "isatty", None)
        self._tty = bool(isatty and isatty())
        self._last_decile = -1

    def advance(self, n: int = 1) -> None:
        self.done = min(self.total, self.done + n)
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self.start >= self.delay and (now - self._last >= 0.2 or self.done == self.total):
            self._last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        frac = self.done / self.total
        width = 30
        bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
        elapsed = now - self.start
        eta = elapsed / frac - elapsed if frac > 0 else float("nan")
        text = f"{self.label} [{bar}] {100 * frac:5.1f}%  {elapsed:5.1f}s elapsed, ~{eta:4.1f}s left"
        if self._tty:
            self.stream.write("\r" + text)
        else:
            decile = int(10 * frac)
            if decile == self._last_decile:
                return
            self._last_decile = decile
            self.stream.write(text + "\n")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self.enabled and self._drawn:
            self._draw(time.perf_counter())
            if self._tty:
                self.stream.write("\n")
            self.stream.flush()

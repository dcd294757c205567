"""The exploration noise (43) ``e(k) ~ N(0, sigma^2)``, drawn here and nowhere else.

Each seed has its own generator (``np.random.default_rng(seed)``), so run b of a batch sees the same
numbers as a run of that seed alone, whichever driver runs it and however the seeds are blocked.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .threads import split

__all__ = ["exploration_noise", "NoiseStream"]


def exploration_noise(seeds, steps: int, m: int, sigma: float, threads: int | None = None,
                      out: np.ndarray | None = None) -> np.ndarray:
    """(43) for every seed: shape (B, steps, m), seed-major (the fused ensemble's layout; the per-step
    path takes its transpose). The seeds are drawn on ``threads`` threads (default: the ensemble's,
    :func:`toolkit.engine.threads.threads_now`; NumPy's generators release the GIL), each seed's numbers
    by its own generator, so the result does not depend on the threads. ``out``: an array of at least
    B rows of shape (steps, m) to draw into (its first B rows are returned), so that blocks of seeds drawn
    one after the other reuse one buffer (new memory is paged in on first touch, and that does not scale
    over the threads)."""
    seeds = list(seeds)
    if out is None:
        out = np.empty((len(seeds), steps, m))
    else:
        if out.ndim != 3 or out.shape[0] < len(seeds) or out.shape[1:] != (steps, m) or out.dtype != np.float64 \
                or not out.flags.c_contiguous:
            raise InputError(f"out: expected a C-contiguous float64 array of at least {len(seeds)} rows of shape "
                             f"({steps}, {m}), got {out.dtype} {out.shape}")
        out = out[:len(seeds)]

    def draw(rows):
        for b in range(*rows):
            np.random.default_rng(seeds[b]).standard_normal(out=out[b])  # (43), in place: no temporary
            out[b] *= sigma

    split(draw, len(seeds), (), threads)
    return out


class NoiseStream:
    """(43) for a long run, drawn chunk by chunk from one generator per seed: the concatenated chunks
    equal :func:`exploration_noise` over the whole run."""

    def __init__(self, seeds, sigma: float):
        self.generators = [np.random.default_rng(s) for s in seeds]
        self.sigma = sigma

    def next(self, steps: int, m: int) -> np.ndarray:
        """The next ``steps`` steps, shape (steps, B, m) (the per-step path's layout)."""
        return np.stack([self.sigma * g.standard_normal((steps, m)) for g in self.generators], axis=1)  # (43)

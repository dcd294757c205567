"""The exploration noise (43) ``e(k) ~ N(0, sigma^2)``, drawn here and nowhere else.

Each seed has its own generator (``np.random.default_rng(seed)``), so run b of a batch sees the same
numbers as a run of that seed alone, whichever driver runs it and however the seeds are blocked.
"""

from __future__ import annotations

import numpy as np

__all__ = ["exploration_noise", "NoiseStream"]


def exploration_noise(seeds, steps: int, m: int, sigma: float) -> np.ndarray:
    """(43) for every seed: shape (B, steps, m), seed-major (the fused ensemble's layout; the per-step
    path takes its transpose)."""
    out = np.empty((len(seeds), steps, m))
    for b, seed in enumerate(seeds):
        out[b] = sigma * np.random.default_rng(seed).standard_normal((steps, m))  # (43)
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

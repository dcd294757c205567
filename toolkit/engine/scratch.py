"""The scratch a tile of the lanes' driver (:func:`toolkit.engine.soa.run_tiles`) keeps its scores in until
their summary, and the pool that keeps it from one block of runs to the next."""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np

from .lanes import TILE
from .score_lanes import TRANSPOSE_STEPS

__all__ = ["TileScratch", "tile_scratch", "ScratchPool"]


class TileScratch(NamedTuple):
    """The scores a tile keeps until its summary, for N steps: ``scores`` (5, TRANSPOSE_STEPS, TILE) the
    last steps' as :func:`toolkit.engine.score_lanes.score_lanes` writes them, ``lane_scores`` (5, TILE, N) a
    lane's steps in a row (:func:`toolkit.engine.score_lanes.lane_rows`), ``selection`` (3N,) the order
    statistics' buffer. Every element is written before it is read, so a scratch serves any number of
    tiles, one after the other."""

    scores: np.ndarray
    lane_scores: np.ndarray
    selection: np.ndarray


def tile_scratch(steps: int) -> TileScratch:
    """A :class:`TileScratch` of ``steps`` steps (``5 * TILE * 8`` bytes a step: 67 MB for ``episodic``'s
    26 000)."""
    return TileScratch(np.empty((5, TRANSPOSE_STEPS if steps else 0, TILE)), np.empty((5, TILE, steps)),
                       np.empty(3 * steps))


class ScratchPool:
    """The tiles' scratch (:class:`TileScratch`), kept from one call of
    :func:`toolkit.engine.soa.run_block_lanes` to the next: a caller that runs its seeds in several blocks
    (:func:`toolkit.study.run.run`) gives every call the same pool. A scratch is taken by a chunk of tiles and
    given back when the chunk ends, so the pool holds one per thread at most, and its memory is freed with
    the pool.

    Why: allocated for each chunk, the scratch of ``episodic`` (67 MB) is new memory every time, and the
    operating system maps and zeroes each of its pages on first touch, under a lock the threads share.
    That took about a quarter of the lanes' driver's time on two threads (``benchmarks/ensemble_split.py
    --batch 128 --threads 2``, docs/topics/ensemble-kernel.md)."""

    def __init__(self) -> None:
        self._free: list[TileScratch] = []
        self._lock = threading.Lock()

    def take(self, steps: int) -> TileScratch:
        """A scratch of ``steps`` steps: a free one of that size, or a new one."""
        with self._lock:
            for i, s in enumerate(self._free):
                if s.lane_scores.shape[2] == steps:
                    return self._free.pop(i)
        return tile_scratch(steps)

    def give(self, scratch: TileScratch) -> None:
        """``scratch`` back into the pool, for the next chunk."""
        with self._lock:
            self._free.append(scratch)

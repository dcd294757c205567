"""The ensemble's runs split across threads: a compiled kernel over a range (of runs, or of tiles of runs),
compiled without the GIL, called from Python threads on chunks of the range.

Why not Numba's ``prange``: a ``parallel=True`` driver is compiled again around everything it calls. Its
loop body is outlined into a gufunc whose module links the method's whole loop and critic, and LLVM
optimises and generates that code again, then once more in the driver that links the gufunc. That was
a third of each method's cold compile (``benchmarks/compile_cost.py``). With the threads in Python,
the kernel that runs a range is the only compiled code of the ensemble, and the traced path runs the
same one.

The chunks are taken in order from a shared counter (four per thread: a run that diverges early ends
its chunk early and its thread takes the next), and every run is computed by one thread, alone, in
the order of its own steps: the numbers do not depend on the threads (tests/test_one_loop.py).
"""

from __future__ import annotations

import threading

__all__ = ["CHUNKS_PER_THREAD", "split", "threads_now"]

CHUNKS_PER_THREAD = 4
"""Chunks of the range per thread (a call costs tens of microseconds; four balance the runs' lengths)."""


def threads_now() -> int:
    """The threads an ensemble uses: Numba's setting (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``;
    the cores by default), which ``occ bench --threads`` and :func:`toolkit.study.run.run` set."""
    import numba  # lazy: only a threaded ensemble asks

    return int(numba.get_num_threads())


def split(kernel, count: int, args: tuple, threads: int | None = None, most: int | None = None) -> None:
    """``kernel((i0, i1), *args)`` on chunks ``i0 .. i1 - 1`` covering ``0 .. count - 1``, on ``threads``
    threads (default :func:`threads_now`), each chunk at most ``most`` long (default: no limit; a caller
    whose chunk needs memory per index sets it). One thread runs the chunks in the calling thread. The first
    exception a chunk raises is raised here once every thread has stopped."""
    threads = threads_now() if threads is None else threads
    threads = max(1, min(int(threads), int(count)))
    most = max(1, int(count)) if most is None else max(1, int(most))
    if threads == 1:
        for i0 in range(0, int(count), most):
            kernel((i0, min(i0 + most, int(count))), *args)
        return
    size = min(most, -(-int(count) // (threads * CHUNKS_PER_THREAD)))
    starts = iter(range(0, int(count), size))
    lock = threading.Lock()
    errors: list[BaseException] = []

    def work() -> None:
        while True:
            with lock:
                if errors:
                    return
                i0 = next(starts, None)
            if i0 is None:
                return
            try:
                kernel((i0, min(i0 + size, int(count))), *args)
            except BaseException as exc:  # raised in the caller's thread below
                with lock:
                    errors.append(exc)
                return

    # daemon threads: an interrupt of the caller (Ctrl-C) does not wait for the chunks that are running
    pool = [threading.Thread(target=work, name=f"occ-ensemble-{i}", daemon=True) for i in range(threads - 1)]
    for t in pool:
        t.start()
    work()
    for t in pool:
        t.join()
    if errors:
        raise errors[0]

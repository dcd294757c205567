"""The ensemble's threads (toolkit.engine.threads.split): every run once, in chunks, on Python threads around
the kernels compiled without the GIL; the numbers do not depend on how many threads there are."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from toolkit.engine import fused, soa
from toolkit.engine.lanes import TILE
from toolkit.engine.threads import CHUNKS_PER_THREAD, split
from toolkit.jit import interpreted


@pytest.mark.parametrize("most", [None, 1, 3])
@pytest.mark.parametrize("count", [0, 1, 2, 7, 100])
@pytest.mark.parametrize("threads", [1, 2, 3, 8])
def test_split_covers_every_index_once_in_chunks(count, threads, most):
    seen, lock, callers = [], threading.Lock(), set()

    def kernel(bounds, out):
        i0, i1 = bounds
        assert 0 <= i0 < i1 <= count
        with lock:
            out.append((i0, i1))
            callers.add(threading.current_thread().name)

    split(kernel, count, (seen,), threads, most=most)
    covered = sorted(i for i0, i1 in seen for i in range(i0, i1))
    assert covered == list(range(count))
    assert all(i1 - i0 <= (most or count) for i0, i1 in seen)
    used = max(1, min(threads, count))
    assert len(callers) <= used
    if most is None and count:
        assert len(seen) <= used * CHUNKS_PER_THREAD
    if used == 1:
        assert callers <= {threading.current_thread().name}
        assert len(seen) == -(-count // (most or max(count, 1)))


def test_split_raises_the_error_of_a_chunk_after_the_threads_stop():
    running = []

    def kernel(bounds):
        running.append(bounds)
        if bounds[0] == 0:
            raise ValueError("chunk 0 failed")

    with pytest.raises(ValueError, match="chunk 0 failed"):
        split(kernel, 40, (), 4)
    assert not [t for t in threading.enumerate() if t.name.startswith("occ-ensemble-")]


def _ensemble(name, threads, B=3 * TILE + 5):  # four tiles: the lanes' driver splits them too
    from toolkit.critics import registry
    from toolkit.model.scenarios import build_scenario
    from toolkit.study.run import engine_inputs
    from toolkit.truth.ground_truth import cached_ground_truth

    sc = build_scenario("paper", steps=120)
    truth = cached_ground_truth(sc.problem)
    inputs, (tr, scoring) = engine_inputs(sc, truth)
    runner = registry.make(name, sc, truth, B, {})
    noise = np.random.default_rng(3).normal(0.0, registry.spec(name).default_noise, (B, sc.steps, sc.problem.m))
    c = fused.contiguous_fields
    x0 = np.ascontiguousarray(np.broadcast_to(inputs.x0[0], (B, inputs.x0.shape[1])))
    outputs = fused.new_outputs(B)
    lanes = soa.has_lanes(runner.state, runner.settings)
    driver = soa.run_block_lanes if lanes else fused.run_block
    driver(runner.state, runner.settings, c(inputs._replace(x0=x0)), fused.Block(fused.contiguous(noise), 1e100, 0),
           c(tr), c(scoring), fused.contiguous(truth.K_opt), outputs, threads=threads)
    return outputs, runner.state, lanes


@pytest.mark.parametrize("name", ["paper", "drift", "lstdq"])
def test_the_ensemble_gives_the_same_numbers_on_one_thread_and_on_three(name):
    one, state1, lanes = _ensemble(name, 1)
    three, state3, _ = _ensemble(name, 3)
    assert lanes == (name != "paper" and not interpreted())  # compiled, both drivers: the per-run loop and the tiles
    for a, b in zip(one, three):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(state1.K, state3.K)
    assert np.all(one.diverged == -1) and np.all(np.isfinite(one.cost))


def test_a_scored_block_in_chunks_of_one_run_gives_the_numbers_of_one_chunk(monkeypatch):
    """The score's pass reads each chunk's gains (fused.GAINS_BYTES a chunk): chunks of one run give the
    summaries of one chunk of all, bit for bit, and every run is scored."""
    whole, _, _ = _ensemble("paper", 1)  # a method without a tile step: the per-run driver
    monkeypatch.setattr(fused, "GAINS_BYTES", 1)
    single, _, _ = _ensemble("paper", 2)
    for name in whole.summary.dtype.names:
        assert np.array_equal(whole.summary[name], single.summary[name], equal_nan=True), name
    assert np.isfinite(whole.summary["K1_relerr_median"]).all()

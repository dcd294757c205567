"""The order statistics of the per-step scores (toolkit/engine/order_statistics.py): the bracketed
selection returns the values NumPy's sort puts at those ranks, and where it falls back (NaN) the values
of the full selection it replaced."""

import numpy as np
import pytest

from toolkit.engine.order_statistics import DIRECT, _bracketed, select, two_ranks


def _full_selection(values, mask, r_low, r_high):
    """The selection the summary used before the brackets: Hoare's on all the scored values."""
    v = values[mask].copy()
    low = select(v, 0, v.shape[0] - 1, r_low)
    return low, (select(v, r_low + 1, v.shape[0] - 1, r_high) if r_high > r_low else low)


def _cases(rng, count):
    for trial in range(count):
        N = int(rng.choice([7, 600, DIRECT + 3, 5000, 26000]))
        v = np.abs(rng.standard_normal(N)) * 10.0 ** rng.uniform(-6, 3)
        kind = trial % 6
        if kind == 1:
            v = np.round(v, 1)  # long runs of equal values
        elif kind == 2:
            v[rng.random(N) < 0.3] = np.inf  # unstable steps score inf
        elif kind == 3:
            v = np.sort(v)  # a run that settles: errors in order
        elif kind == 4:
            v = np.full(N, 0.25)
        elif kind == 5:
            v = v - np.median(v)  # negative values and zeros
        mask = rng.random(N) < rng.uniform(0.2, 1.0)
        n = int(mask.sum())
        if n == 0:
            continue
        r_low = int(rng.integers(0, n))
        yield v, mask, r_low, int(rng.integers(r_low, n))


def test_two_ranks_are_numpys_order_statistics():
    rng = np.random.default_rng(7)
    checked = 0
    for v, mask, r_low, r_high in _cases(rng, 600):
        ordered = np.sort(v[mask])
        for scratch in (np.empty(v.shape[0]), np.empty(3 * v.shape[0])):  # the brackets' own buffer, or the caller's
            low, high = two_ranks(v, mask, r_low, r_high, scratch)
            assert (low, high) == (ordered[r_low], ordered[r_high]), (v.shape[0], r_low, r_high, scratch.shape)
        checked += 1
    assert checked > 500


def test_with_a_nan_the_full_selection_decides():
    rng = np.random.default_rng(8)
    for v, mask, r_low, r_high in _cases(rng, 120):
        v[rng.random(v.shape[0]) < 0.01] = np.nan
        got = two_ranks(v, mask, r_low, r_high, np.empty(v.shape[0]))
        want = _full_selection(v, mask, r_low, r_high)
        assert np.array_equal(np.array(got), np.array(want), equal_nan=True)


@pytest.mark.parametrize("order", ["random", "sorted", "reversed"])
def test_the_brackets_hold_the_ranks_of_a_long_run(order):
    # the fast path is the one taken on a run's scores: not a fallback every time
    v = np.abs(np.random.default_rng(9).standard_normal(26000)) * 0.01
    v = {"random": v, "sorted": np.sort(v), "reversed": np.sort(v)[::-1].copy()}[order]
    buf = np.empty(2 * v.shape[0])
    ok, low = _bracketed(v, v.shape[0], 12999, buf)
    ok2, high = _bracketed(v, v.shape[0], 24699, buf)
    ordered = np.sort(v)
    assert ok and ok2 and (low, high) == (ordered[12999], ordered[24699])


def test_no_values_give_nan():
    assert np.isnan(two_ranks(np.ones(5), np.zeros(5, bool), -1, -1, np.empty(5))).all()

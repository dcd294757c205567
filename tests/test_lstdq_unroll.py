"""The unrolled LSTD-Q tile step (toolkit.critics.lstdq_lanes_l2m1) is its generator's output, reads its
fields where the tile's workspace puts them, its square root is the IEEE one and its select the conditional
expression. That it gives the
per-run step's numbers, bitwise, is tests/test_soa.py's (paper and episodic run through it)."""

import numpy as np
import pytest
from numba import njit

from toolkit.critics import lstdq_unroll
from toolkit.critics.lstdq_lanes import lanes_workspace
from toolkit.engine.lanes import TILE
from toolkit.engine.simd import _where_python, sqrt, where


def test_the_unrolled_step_is_the_generators_output():
    """Edited by hand, or left behind after a change of the generator or of the layout: regenerate with
    ``python -m toolkit.critics.lstdq_unroll``."""
    assert lstdq_unroll.TARGET.read_text() == lstdq_unroll.source()


@pytest.mark.parametrize("l, m", [(2, 1), (4, 2)])
def test_every_field_of_the_workspace_is_its_view_of_the_buffer(l, m):
    w = lanes_workspace(l, m)
    offsets = lstdq_unroll.field_offsets(l, m)
    assert w.u.size == offsets["size"] * TILE
    base = w.u.__array_interface__["data"][0]
    for name in ("K", "K0", "theta", "mom", "cmom", "gmom", "limit", "rejected", "clipped", "h_not_pd_steps",
                 "first_step", "first_reason", "fell_back"):
        view = getattr(w, name)
        assert np.shares_memory(view, w.u), name
        assert view.__array_interface__["data"][0] - base == offsets[name] * TILE * 8, name
        assert view.shape[-1] == TILE and view.size == lstdq_unroll.field_rows(l, m)[
            lstdq_unroll.LANE_FIELDS.index(name)] * TILE, name


@njit
def _sqrt_all(x, out):
    for i in range(x.shape[0]):
        out[i] = sqrt(x[i])


def test_the_vectorised_square_root_is_numpys_bitwise():
    rng = np.random.default_rng(5)
    x = np.concatenate([[0.0, -0.0, -1.0, np.inf, -np.inf, np.nan, 5e-324, 2.0, 1e308],
                        rng.lognormal(0.0, 30.0, 1000)])
    out = np.empty_like(x)
    _sqrt_all(x, out)
    with np.errstate(invalid="ignore"):
        want = np.sqrt(x)
    assert np.array_equal(out.view(np.int64)[~np.isnan(want)], want.view(np.int64)[~np.isnan(want)])
    assert np.isnan(out[np.isnan(want)]).all()
    assert sqrt(4.0) == 2.0  # the Python function (the kernels interpreted)


@njit
def _selects(c, a, b, ia, ib, out, iout):
    for i in range(c.shape[0]):
        out[i] = where(c[i], a[i], b[i])
        iout[i] = where(c[i] & (a[i] > 0.0), ia[i], ib[i])
        out[i] += where(c[i], ia[i], 0.5)  # an integer and a float: their common type, the float


def test_the_select_is_the_conditional_expression():
    rng = np.random.default_rng(6)
    c = rng.random(200) < 0.5
    a, b = rng.standard_normal(200), rng.standard_normal(200)
    a[:4], b[:4] = [np.nan, np.inf, -0.0, -np.inf], [0.0, np.nan, 0.0, 1.0]
    ia, ib = rng.integers(-5, 5, 200), rng.integers(-5, 5, 200)
    out, iout = np.empty(200), np.empty(200, dtype=np.int64)
    _selects(c, a, b, ia, ib, out, iout)
    want = np.array([(x if ci else y) + (float(i) if ci else 0.5) for ci, x, y, i in zip(c, a, b, ia)])
    assert np.array_equal(out, want, equal_nan=True)
    assert np.array_equal(iout, [i if (ci and x > 0.0) else j for ci, x, i, j in zip(c, a, ia, ib)])
    assert iout.dtype == np.int64
    assert _where_python(True, 1.0, 2.0) == 1.0 and _where_python(False, 1, 2) == 2  # the kernels interpreted

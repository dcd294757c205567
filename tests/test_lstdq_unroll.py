"""The unrolled LSTD-Q tile step (toolkit.critics.lstdq_lanes_l2m1) is its generator's output, reads its
fields where the tile's workspace puts them, and its square root is the IEEE one. That it gives the
per-run step's numbers, bitwise, is tests/test_soa.py's (paper and episodic run through it)."""

import numpy as np
import pytest
from numba import njit

from toolkit.critics import lstdq_unroll
from toolkit.critics.lstdq_lanes import lanes_workspace
from toolkit.engine.lanes import TILE
from toolkit.engine.simd import sqrt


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

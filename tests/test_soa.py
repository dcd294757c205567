"""The lanes' ensemble driver (structure of arrays, toolkit.engine.soa) gives the numbers of the per-run
driver (toolkit.engine.fused.run_block), bitwise: each lane runs the per-run arithmetic in its order,
and every branch of the LSTD-Q step (the watchdog, the guard's rejections, the gain-step limit, a run
that stops) fires alike in both.

Bitwise, not to a tolerance: the lanes' solve, Cholesky test, score and step do the per-run functions'
operations in their order (a row swap or an early return becomes a select), so no operation's order
changed and nothing needs 1e-10.
"""

import numpy as np
import pytest

from toolkit.critics import registry
from toolkit.engine import fused, scratch, soa
from toolkit.engine.lanes import TILE, is_pd_lanes, solve_lanes
from toolkit.engine.linalg import is_pd_shifted, solve_small
from toolkit.engine.noise import exploration_noise
from toolkit.errors import InputError
from toolkit.model.scenarios import build_scenario
from toolkit.model.tasks import TaskFamily, draw_tasks
from toolkit.study.run import engine_inputs, run
from toolkit.truth.ground_truth import cached_ground_truth


def _coupled_axes():
    """The first n = 2 task of family seed 0: two coupled axes, the lanes' general loops."""
    return next(t for t in draw_tasks(TaskFamily(), 0, 40) if t.n == 2)


def _both(scenario, steps, seeds, params=None, bound=1e100, method="lstdq"):
    """The block run by both drivers from the same state: ``(state, outputs)`` of each (``scenario`` a name
    or a built :class:`toolkit.model.scenarios.Scenario`)."""
    sc = build_scenario(scenario, steps=steps) if isinstance(scenario, str) else scenario
    truth = cached_ground_truth(sc.problem)
    inputs, (tr, scoring) = engine_inputs(sc, truth)
    B = len(seeds)
    noise = exploration_noise(seeds, steps, sc.problem.m, registry.spec(method).default_noise)
    inputs = inputs._replace(x0=np.ascontiguousarray(np.broadcast_to(inputs.x0[0], (B, inputs.x0.shape[1]))))
    out = []
    for driver in (fused.run_block, soa.run_block_lanes):
        runner = registry.make(method, sc, truth, B, params or {})
        outputs = fused.new_outputs(B)
        driver(runner.state, runner.settings, inputs, fused.Block(noise, float(bound), 0), tr, scoring, tr.K_opt, outputs)
        out.append((runner.state, outputs))
    return out


def _assert_bitwise(both):
    (sa, oa), (sb, ob) = both
    for name in oa.summary.dtype.names:
        assert np.array_equal(oa.summary[name], ob.summary[name], equal_nan=True), name
    for name in ("cost", "cost_ref", "diverged"):
        assert np.array_equal(getattr(oa, name), getattr(ob, name), equal_nan=True), name
    for name in sa._fields:
        a, b = getattr(sa, name), getattr(sb, name)
        if a.dtype.names:
            for field in a.dtype.names:
                assert np.array_equal(a[field], b[field]), f"guard.{field}"
        else:
            assert np.array_equal(a, b, equal_nan=True), name




@pytest.mark.slow
@pytest.mark.parametrize("scenario, steps, seeds", [("paper", 500, range(70)), ("episodic", 600, range(40, 59))])
def test_the_lanes_give_the_numbers_of_the_per_run_driver(scenario, steps, seeds):
    """70 and 19 seeds: batches that are not a multiple of the tile (64), so the last tile has spare lanes."""
    both = _both(scenario, steps, list(seeds))
    _assert_bitwise(both)
    guard = both[1][0].guard
    assert (guard["rejected"] > 0).any() and (guard["clipped"] > 0).any() and (guard["h_not_pd_steps"] > 0).any()
    assert np.isfinite(both[1][1].summary["K1_relerr_median"]).all()


@pytest.mark.slow
def test_the_general_lanes_give_the_numbers_of_the_per_run_driver_on_two_coupled_axes():
    """n = 2: the lanes' general path (every step a loop per equation), not the one unrolled for n = 1
    (toolkit.engine.loop_lanes_n1, toolkit.critics.lstdq_lanes_l2m1); 17 seeds, a spare lane."""
    task = _coupled_axes()
    sc = task.scenario()
    both = _both(sc, sc.problem.steps, list(range(17)))
    assert both[0][0].K.shape[2] == 4  # l = n + q = 4: the general path
    _assert_bitwise(both)
    assert (both[1][0].guard["rejected"] > 0).any()


@pytest.mark.slow
@pytest.mark.parametrize("case, params, bound, fired", [
    # by default a run has about 10 rejections (H not positive definite); over the limit, most steps are
    ("gain-limit", {"gain_limit": 3.0}, 1e100, lambda s, o: (s.guard["rejected"] > 250).any()),
    ("watchdog", {"watchdog": 0.9}, 1e100, lambda s, o: (s.guard["fell_back"] >= 0).all()),
    ("watchdog-late", {"watchdog": 1.02}, 1e100, lambda s, o: ((s.guard["fell_back"] > 0).any()
                                                             and (s.guard["fell_back"] < 0).any())),
    ("diverged", {}, 0.41, lambda s, o: (o.diverged >= 0).any() and (o.diverged < 0).any()),
])
def test_every_branch_fires_alike_in_the_lanes(case, params, bound, fired):
    """The guard's gain limit, the watchdog (at once in every lane; at step 2 in one lane of a tile, never
    in the others), and a run that stops beside runs that go on (the bound 0.41 on |x|, x(0) = 0.4:
    seed 8 passes it at step 3)."""
    both = _both("paper", 500, list(range(20)), params, bound)
    assert fired(*both[1]), case  # the branch does fire
    _assert_bitwise(both)


@pytest.mark.slow
def test_run_takes_the_lanes_and_can_be_told_not_to():
    sc = build_scenario("paper", steps=300)
    seeds = range(TILE // 8)  # lstdq's min_batch at l = 2, m = 1: a smaller block runs in the per-run driver
    assert soa.has_lanes(registry.make("lstdq", sc, None, 1, {}).state, batch=len(seeds))
    fast = run(sc, "lstdq", seeds=seeds, traces=False)
    per_run = run(sc, "lstdq", seeds=seeds, traces=False, lanes=False)
    assert fast.metrics == per_run.metrics and fast.diagnostics == per_run.diagnostics


def test_blocks_that_share_the_tiles_scratch_and_the_noise_buffer_give_the_numbers_of_one_block():
    """run() gives its blocks one scratch pool and one noise buffer: three blocks of 8 seeds in the lanes (the
    scratch and the noise of one block written over the last's, the last block in a part of the buffer) give
    what one block of 24 gives."""
    sc = build_scenario("paper", steps=300)
    seeds = range(3 * (TILE // 8))
    assert soa.has_lanes(registry.make("lstdq", sc, None, 1, {}).state, batch=TILE // 8)
    one = run(sc, "lstdq", seeds=seeds, traces=False)
    blocks = run(sc, "lstdq", seeds=seeds, traces=False, block=TILE // 8)
    uneven = run(sc, "lstdq", seeds=seeds, traces=False, block=2 * (TILE // 8))  # 16 then 8 seeds
    assert one.metrics == blocks.metrics == uneven.metrics and one.diagnostics == blocks.diagnostics


def test_the_scratch_pool_gives_back_what_it_was_given_for_the_same_steps():
    pool = scratch.ScratchPool()
    first = pool.take(300)
    assert first.lane_scores.shape == (5, TILE, 300) and first.selection.shape == (900,)
    pool.give(first)
    assert pool.take(300) is first  # reused, not a new allocation
    pool.give(first)
    other = pool.take(200)  # another length: a new scratch, the first kept for its length
    assert other is not first and other.lane_scores.shape[2] == 200 and pool.take(300) is first
    assert pool.take(300) is not first  # taken already: a second chunk at once gets its own


def test_the_noise_is_drawn_into_a_buffer_as_into_a_new_array():
    buffer = np.full((5, 40, 1), np.nan)
    drawn = exploration_noise([4, 9, 2], 40, 1, 0.3, out=buffer)
    assert np.shares_memory(drawn, buffer) and drawn.shape == (3, 40, 1)
    assert np.array_equal(drawn, exploration_noise([4, 9, 2], 40, 1, 0.3))
    for bad in (np.empty((2, 40, 1)), np.empty((5, 41, 1)), np.empty((5, 40, 1), dtype=np.float32),
                np.empty((5, 40, 2))[:, :, :1]):
        with pytest.raises(InputError, match="out: expected"):
            exploration_noise([4, 9, 2], 40, 1, 0.3, out=bad)


@pytest.mark.slow
@pytest.mark.parametrize("scenario, steps, seeds, params", [("paper", 500, range(70), {}),
                                                           ("episodic", 3000, range(20), {"cd_ratio": 12.0})])
def test_the_drift_critics_lanes_give_the_numbers_of_the_per_run_driver(scenario, steps, seeds, params):
    """The default critic: its exploration schedule (the lanes' noise scaled by each lane's factor), its fast
    estimator, its sweeps that stop lane by lane, K2 held; on ``episodic`` the re-triggers of (46) (steps not
    learned from, the window aged over them) and, with the detector's ratio lowered from 133 to 12 (by
    default it signals no change on these 3 000 steps), changes at steps that differ from lane to lane
    (2 to 5 of them per lane)."""
    both = _both(scenario, steps, list(seeds), params, method="drift")
    _assert_bitwise(both)
    track = both[1][0].track
    assert (track["explore"] != 1.0).any()
    if scenario == "episodic":
        assert (track["changes"] > 0).all() and np.unique(track["changes"]).size > 1, track["changes"]


@pytest.mark.slow
def test_the_drift_critics_general_lanes_give_the_numbers_of_the_per_run_driver_on_two_coupled_axes():
    """n = 2 (l = 4, a 30-unknown system): the general loops and ``solve_lanes``, not Section IV's sizes."""
    task = _coupled_axes()
    sc = task.scenario()
    both = _both(sc, sc.problem.steps, list(range(5)), method="drift")
    assert both[0][0].K.shape[2] == 4
    _assert_bitwise(both)


@pytest.mark.slow
def test_the_drift_critics_lanes_keep_its_guard_and_watchdog():
    """The watchdog at 1.0 trips in one lane of the tile (at step 0) and in no other; the gain limit 3
    rejects updates in the others."""
    both = _both("paper", 500, list(range(20)), {"watchdog": 1.0, "gain_limit": 3.0}, method="drift")
    _assert_bitwise(both)
    guard = both[1][0].guard
    assert (guard["fell_back"] >= 0).sum() == 1 and (guard["rejected"] > 0).sum() == 19


def test_only_methods_with_a_tile_step_take_the_lanes():
    sc = build_scenario("paper", steps=10)
    assert soa.has_lanes(registry.make("lstdq", sc, None, 1, {}).state)
    assert soa.has_lanes(registry.make("lstdq", sc, None, 1, {}).state, batch=TILE // 8)  # the unrolled step
    assert not soa.has_lanes(registry.make("lstdq", sc, None, 1, {}).state, batch=TILE // 8 - 1)
    wide = _coupled_axes().scenario()  # the general loops
    assert not soa.has_lanes(registry.make("lstdq", wide, None, 1, {}).state, batch=TILE // 2 - 1)
    assert soa.has_lanes(registry.make("lstdq", wide, None, 1, {}).state, batch=TILE // 2)
    assert soa.has_lanes(registry.make("drift", sc, None, 1, {}).state, batch=TILE // 2)
    assert not soa.has_lanes(registry.make("drift", sc, None, 1, {}).state, batch=TILE // 2 - 1)  # a small block
    assert not soa.has_lanes(registry.make("paper", sc, None, 1, {}).state)  # no tile step


def _lanes(mats):
    """(count, ...) -> (..., TILE), the spare lanes repeating the last."""
    a = np.stack([mats[min(t, len(mats) - 1)] for t in range(TILE)], axis=-1)
    return np.ascontiguousarray(a)


def test_the_lanes_solve_is_the_per_run_solve_lane_by_lane():
    """Pivoting, no pivoting, a zero pivot and a NaN: each lane's result and flag are those of
    :func:`toolkit.engine.linalg.solve`, bitwise."""
    rng = np.random.default_rng(5)
    p, r = 6, 2
    cases = [rng.standard_normal((p, p + r)) for _ in range(12)]
    cases[1][:, :p] += 10 * np.eye(p)  # diagonally dominant: no swap
    cases[2][:, 3] = 0.0  # singular
    cases[3][0, 0] = np.nan
    cases[4][:, :p] = np.eye(p)[::-1]  # every column swaps
    M = _lanes(cases)
    X = np.zeros((p, r, TILE))
    ok = np.zeros(TILE, np.int64)
    solve_lanes(M, p, r, X, ok, np.zeros(TILE, np.int64), np.zeros(TILE))
    for t, case in enumerate(cases):
        Xt = np.zeros((p, r))
        good = solve_small(case[:, :p].copy(), case[:, p:].copy(), Xt)
        assert bool(ok[t]) == good, t
        if good:
            assert np.array_equal(X[:, :, t], Xt), t
    assert not ok[2] and not ok[3] and ok[4]


def test_the_lanes_cholesky_test_is_the_per_run_test():
    rng = np.random.default_rng(6)
    mats = []
    for t in range(TILE):
        a = rng.standard_normal((3, 3))
        mats.append(a @ a.T + (0.5 if t % 2 else -2.0) * np.eye(3))
    ok = np.zeros(TILE, np.int64)
    is_pd_lanes(_lanes(mats), 3, np.zeros((3, 3, TILE)), ok, np.zeros(TILE))
    expected = [is_pd_shifted(m, 0.0) for m in mats]
    assert ok.astype(bool).tolist() == expected and any(expected) and not all(expected)

"""The ensemble engine: a batch gives the numbers of single runs; the score kernel against NumPy and python-control."""

import numpy as np
import pytest

from toolkit.engine import score
from toolkit.model.scenarios import build_scenario
from toolkit.study.metrics import METRIC_KEYS, StepScores, relative_error, score_truth, summarise_scores
from toolkit.study.run import run
from toolkit.truth.ground_truth import cached_ground_truth
from toolkit.truth.stability import gain_cost, gain_cost_control


def run_ensemble(scenario, method, seeds, **kw):
    return run(scenario, method, seeds=seeds, traces=False, **kw)


def _assert_same_metrics(ens: dict, single: dict, rtol: float = 1e-12):
    for key in METRIC_KEYS:
        if key == "diverged_step":
            assert ens[key] is None
            continue
        a, b = ens[key], single[key]
        if a is None or b is None or isinstance(b, int):
            assert a == b, key
        else:
            assert a == pytest.approx(b, rel=rtol, abs=0.0), key


@pytest.mark.parametrize("method", ["critic", "paper", "lqr", "time-invariant", "indirect"])
def test_a_batch_of_one_equals_the_single_run(method):
    """One implementation of each equation: the fused ensemble kernel and the step-by-step path call
    the same per-run functions, so seed s alone, seed s in a batch and ``run`` agree (to 1e-12)."""
    sc = build_scenario("episodic", steps=2000)
    single = run(sc, method, seeds=(3,))
    alone = run_ensemble(sc, method, seeds=[3])
    batch = run_ensemble(sc, method, seeds=[7, 3, 11], block=2)  # seed 3 in the second block's first place
    _assert_same_metrics(alone.metrics[0], single.metrics[0])
    _assert_same_metrics(batch.metrics[1], single.metrics[0])
    assert alone.diagnostics[0] == single.diagnostics[0] == batch.diagnostics[1]
    assert alone.noise_sigma == single.noise_sigma and alone.params == single.params


def test_every_seed_of_an_ensemble_equals_its_own_run(paper_scenario):
    ens = run_ensemble(paper_scenario, "drift", seeds=range(6), params={"forgetting": 0.95}, noise=0.2, block=4)
    ref = run(paper_scenario, "drift", seeds=range(6), params={"forgetting": 0.95}, noise=0.2)
    for a, b in zip(ens.metrics, ref.metrics):
        _assert_same_metrics(a, b)
    summary = ens.across_seeds()
    assert summary["diverged_seeds"] == 0
    assert summary["K1_relerr_median"] == pytest.approx(np.median([m["K1_relerr_median"] for m in ref.metrics]))


def test_methods_without_a_fused_kernel_run_step_by_step(monkeypatch):
    """A method written in Python (no compiled kernel) runs through the per-step path with the same scores:
    the time-invariant gain as a plain :class:`toolkit.critics.base.Method` against the compiled schedule."""
    from toolkit.critics import registry
    from toolkit.critics.base import Method

    class FixedGain(Method):
        name = "fixed-python"

        def __init__(self, K, batch):
            self.K, self.batch = K, batch

        def gain(self, k):
            return self.K

    base = registry.spec("time-invariant")
    def build(sc, truth, batch, params):
        return FixedGain(base.build(sc, truth, batch, params).gain(0), batch)

    spec = registry.MethodSpec("fixed-python", "the time-invariant gain, in Python", build, {}, 0.0, False)
    monkeypatch.setitem(registry.METHODS, "fixed-python", spec)
    sc = build_scenario("paper", steps=120)
    ens = run_ensemble(sc, "fixed-python", seeds=[0, 1])
    ref = run_ensemble(sc, "time-invariant", seeds=[0, 1])
    for a, b in zip(ens.metrics, ref.metrics):
        _assert_same_metrics(a, b)


def test_a_diverging_seed_says_where_and_the_others_go_on(paper_scenario):
    """With a bound the state crosses, each seed stops at its own first crossing (read off the trace
    of the single run) and its metrics are None; seeds that never cross are scored as usual."""
    bound = 0.41
    ref = run(paper_scenario, "critic", seeds=range(4), noise=0.3)
    ens = run_ensemble(paper_scenario, "critic", seeds=range(4), noise=0.3, divergence_bound=bound)
    crossed = 0
    for b, m in enumerate(ens.metrics):
        over = np.flatnonzero(np.abs(ref.trace.x[:, b, 0]) > bound)
        if over.size:
            crossed += 1
            assert m["diverged_step"] == int(over[0])
            assert m["K1_relerr_median"] is None
        else:
            _assert_same_metrics(m, ref.metrics[b])
    assert crossed >= 1
    assert ens.across_seeds()["diverged_seeds"] == crossed


def test_score_kernel_equals_numpy_and_python_control(rng, episodic_scenario):
    """The block-triangular Lyapunov solution of the score against the full Kronecker solve
    (``stability.gain_cost``, eigenvalue test of stability) and python-control's ``dlyap``, on random
    gains around the optimum, stable and unstable."""
    pb = episodic_scenario.problem
    truth = cached_ground_truth(pb)
    tr = score_truth(pb, truth)
    steps = rng.integers(0, pb.A.shape[0], 200)
    K = truth.K_opt[steps] * (1 + rng.standard_normal((200, 1, 1)) * np.array([3.0, 0.5])) + rng.standard_normal((200, 1, 2))
    c = np.ascontiguousarray
    sub_truth = tr._replace(K_opt=c(tr.K_opt[steps]), Ae=c(tr.Ae[steps]), Be=c(tr.Be[steps]),
                            frozen_cost=c(tr.frozen_cost[steps]), K_frozen=c(tr.K_frozen[steps]),
                            K_forward=c(tr.K_forward[steps]))
    e1, e2, sub, ez, ef = score.score_gains(c(K), sub_truth)
    rel = lambda A, B: np.linalg.norm(A - B, axis=(1, 2)) / np.linalg.norm(B, axis=(1, 2))  # noqa: E731
    n = pb.n
    np.testing.assert_allclose(e1, rel(K[:, :, :n], truth.K_opt[steps][:, :, :n]), rtol=1e-12)
    np.testing.assert_allclose(ez, rel(K[:, :, :n], truth.frozen.K[steps][:, :, :n]), rtol=1e-12)
    np.testing.assert_allclose(ef, rel(K[:, :, :n], truth.forward.K[steps][:, :, :n]), rtol=1e-12)
    J = gain_cost(pb.A[steps], pb.B[steps], pb.S, pb.R, K)
    J_kernel = (sub + 1.0) * truth.frozen_cost[steps]
    stable = np.isfinite(J)
    assert 20 < stable.sum() < 190  # both kinds are exercised
    np.testing.assert_array_equal(np.isfinite(J_kernel), stable)
    np.testing.assert_allclose(J_kernel[stable], J[stable], rtol=1e-9)
    for i in np.flatnonzero(stable)[:5]:
        assert J_kernel[i] == pytest.approx(gain_cost_control(pb.A[steps[i]], pb.B[steps[i]], pb.S, pb.R, K[i]), rel=1e-8)
    np.testing.assert_allclose(e1, relative_error(K[:, :, :1], truth.K_opt[steps][:, :, :1]), rtol=1e-14)
    np.testing.assert_allclose(e2, relative_error(K[:, :, 1:], truth.K_opt[steps][:, :, 1:]), rtol=1e-14)


def test_summaries_use_numpy_inverted_cdf_quantiles(rng):
    e = rng.random((40, 301)) ** 3
    e[5, 100:] = np.inf
    after = np.arange(301) >= 17
    excited = rng.random(301) > 0.3
    rows = summarise_scores([StepScores(v, v ** 2, v, v ** 3, v ** 4) for v in e], after, excited)
    for b in (0, 5, 39):
        assert rows[b]["K1_relerr_median"] == np.percentile(e[b, after], 50, method="inverted_cdf")
        assert rows[b]["K2_relerr_median"] == np.percentile(e[b, after] ** 2, 50, method="inverted_cdf")
        assert rows[b]["K2_relerr_p95"] == np.percentile(e[b, after] ** 2, 95, method="inverted_cdf")
        assert rows[b]["K1_relerr_median_frozen"] == np.percentile(e[b, after] ** 3, 50, method="inverted_cdf")
        assert rows[b]["K1_relerr_median_forward"] == np.percentile(e[b, after] ** 4, 50, method="inverted_cdf")
        assert rows[b]["K1_relerr_p95"] == np.percentile(e[b, after], 95, method="inverted_cdf")
        assert rows[b]["K2_relerr_p95_excited"] == np.percentile(e[b, after & excited] ** 2, 95, method="inverted_cdf")
    assert rows[5]["unstable_steps"] == 201 and rows[5]["first_unstable_step"] == 100

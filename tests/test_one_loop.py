"""One loop of Algorithm 2: the ensemble (``traces=False``) and the traced run (``traces=True``) run the
same compiled step, so every branch of a critic's step (the covariance reset (42), the watchdog, a
rejected update of the Lemma 2 guard, the change detector, the exploration schedule) fires alike in
both, and seed s of a block gives the numbers of s run alone.

On 63b1d74 the ensemble never reset (42): Numba's parallel loop dropped the critic's writes to
``info_bound``, an array reached through the state's named tuple (numba issues 5872, 7135, 10338), so
the reset's test never saw the bound grow; the first case below failed there (0 resets in the ensemble,
11-23 step by step).
"""

import pytest

from toolkit.model.scenarios import build_scenario
from toolkit.study.metrics import METRIC_KEYS
from toolkit.study.run import run

pytestmark = pytest.mark.slow  # compiles the fused driver and the traced loop of four critics (minutes cold)

SEEDS = (0, 1, 2)

BRANCHES = {
    # name: (method, scenario, its options, the method's parameters, the diagnostic that shows the branch fired)
    "paper-reset-42": ("paper", "paper", dict(R1=0.01), {"rho1": 10.0}, lambda d: d["covariance_resets"] > 0),
    "paper-watchdog": ("paper", "paper", {}, {"watchdog": 0.9}, lambda d: d["watchdog_step"] is not None),
    "paper-rejected-update": ("paper", "paper", {}, {"rho1": 10.0, "gain_limit": 3.0},
                              lambda d: d["rejected_updates"] > 0),
    "paper-schedule": ("paper", "paper", dict(R1=0.01), {"rho1": 10.0, "explore_start": 3.0, "explore_start_steps": 20,
                                                          "explore_info": 2.0, "explore_change": 2.0,
                                                          "explore_change_steps": 10},
                       lambda d: d["covariance_resets"] > 0),
    "lstdq-rejected-update": ("lstdq", "paper", {}, {"gain_limit": 3.0}, lambda d: d["rejected_updates"] > 0),
    "drift-change-detected": ("drift", "episodic", dict(steps=3000), {"cd_ratio": 5.0},
                              lambda d: d["changes_detected"] > 0),
    "drift-watchdog": ("drift", "paper", {}, {"watchdog": 0.9}, lambda d: d["watchdog_step"] is not None),
    "indirect-rejected-update": ("indirect", "paper", {}, {"gain_limit": 1.0}, lambda d: d["rejected_updates"] > 0),
}


def _assert_same(a: dict, b: dict, rtol: float = 1e-12):
    for key in (*METRIC_KEYS, "cost", "cost_lqr"):
        x, y = a[key], b[key]
        if x is None or y is None or isinstance(y, int):
            assert x == y, key
        else:
            assert x == pytest.approx(y, rel=rtol, abs=0.0), key


@pytest.mark.parametrize("branch", sorted(BRANCHES))
def test_every_branch_fires_alike_in_both_paths(branch):
    method, scenario, options, params, fired = BRANCHES[branch]
    sc = build_scenario(scenario, **options)
    block = run(sc, method, seeds=SEEDS, params=params, traces=False, block=len(SEEDS))
    traced = run(sc, method, seeds=SEEDS, params=params, traces=True)
    assert any(fired(d) for d in block.diagnostics), block.diagnostics  # the branch does fire
    for i, seed in enumerate(SEEDS):
        alone = run(sc, method, seeds=(seed,), params=params, traces=False)
        assert block.diagnostics[i] == alone.diagnostics[0] == traced.diagnostics[i], seed
        _assert_same(block.metrics[i], alone.metrics[0])
        _assert_same(block.metrics[i], traced.metrics[i])

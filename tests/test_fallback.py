"""The guard's fallback (:func:`toolkit.critics.guard.fallback`): a closed loop whose measured state grows
geometrically returns to the last gain measured not to grow, and never to a gain not measured so (K0
included); a noise-driven contracting loop seldom trips it. The option is off by default for ``lstdq``
and ``paper`` (their numbers as calibrated) and on for ``self-tuning``."""

from typing import NamedTuple

import numpy as np
import pytest
from numba import njit

from toolkit.critics.guard import fallback, fallback_settings, holding, new_guard, safe_gains
from toolkit.critics.lstdq import LSTDQCritic
from toolkit.critics.paper import PaperCritic
from toolkit.critics.self_tuning import SelfTuningCritic


class _Settings(NamedTuple):
    fallback: bool
    growth: float
    grow_steps: int
    fallback_hold: int
    fallback_mean: float


def _settings(on=True, memory=10.0):
    return _Settings(**fallback_settings(on, 4.0, 5, memory))


@njit
def _drive(norms, gains, K, Ksafe, se, guard):
    """Feed |eta(k+1)| = norms[k] under the gain gains[k] (scalar, m = l = 1), the gain the learner proposes
    unless the fallback holds its safe gain; returns each step's code and the gain applied after it."""
    codes = np.zeros(norms.shape[0], np.int64)
    applied = np.zeros(norms.shape[0])
    eta_next = np.zeros((1, 1))
    for k in range(norms.shape[0]):
        if not holding(guard, 0):
            K[0, 0, 0] = gains[k]
        eta_next[0, 0] = norms[k]
        codes[k] = fallback(0, k, eta_next, 0, K, Ksafe, se, guard)
        applied[k] = K[0, 0, 0]
    return codes, applied


@njit
def _loop(a, noise, gains, K, Ksafe, se, guard):
    """The scalar closed loop ``x(k+1) = (a - K) x(k) + noise[k]`` under the gain the learner proposes
    (gains[k]) unless the fallback holds its safe gain; returns the gains applied and |x|."""
    x = 1.0
    applied = np.zeros(gains.shape[0])
    size = np.zeros(gains.shape[0])
    eta_next = np.zeros((1, 1))
    for k in range(gains.shape[0]):
        if not holding(guard, 0):
            K[0, 0, 0] = gains[k]
        applied[k] = K[0, 0, 0]  # the gain of step k
        x = (a - K[0, 0, 0]) * x + noise[k]
        eta_next[0, 0] = x
        fallback(0, k, eta_next, 0, K, Ksafe, se, guard)
        size[k] = abs(x)
    return applied, size


def _run(norms, gains, se=None):
    K0 = np.zeros((1, 1, 1))
    guard = new_guard(1)
    codes, applied = _drive(np.asarray(norms, float), np.asarray(gains, float), K0.copy(), safe_gains(K0),
                            se or _settings(), guard)
    return codes, applied, guard[0]


def test_geometric_growth_returns_to_the_gain_measured_not_to_grow():
    """100 steps of a state at its level under the gain 1, then a state growing x1.3 per step under the
    gain 2: a trip within grow_steps + 2 steps of the rise, and the gain applied after it is 1."""
    norms = np.concatenate([np.ones(100), 1.3 ** np.arange(1, 40)])
    gains = np.where(np.arange(norms.size) < 100, 1.0, 2.0)
    codes, applied, rec = _run(norms, gains)
    assert rec["certified"] > 0
    first = int(np.argmax(codes == 1))
    assert codes[first] == 1 and 100 < first <= 100 + 5 + 2
    assert applied[first] == 1.0  # the state here ignores the gain: the trips after it are test_a_trip_while...


def test_a_learner_that_keeps_proposing_a_destabilising_gain_seldom_applies_it():
    """x(k+1) = (1.5 - K) x + noise: the learner proposes K = 1 (0.5: contracts) for 200 steps, then
    K = 0 (1.5: unstable) for good. Without the fallback the loop diverges; with it the gain returns to
    1 after each rise and is held for longer after each failed retry, so the unstable gain is applied in
    under 100 of the 1800 steps and the state stays near its noise level."""
    gains = np.where(np.arange(2000) < 200, 1.0, 0.0)
    noise = 0.01 * np.random.default_rng(2).standard_normal(2000)
    K0 = np.zeros((1, 1, 1))
    for on in (False, True):
        guard = new_guard(1)
        applied, size = _loop(1.5, noise, gains, K0.copy(), safe_gains(K0), _settings(on), guard)
        unstable = int((applied[200:] == 0.0).sum())
        if on:
            assert unstable <= 100 and size.max() < 10.0, (unstable, size.max())  # measured 85: about 8 per retry
            assert guard[0]["trips"] >= 2 and guard[0]["unsafe_trips"] == 0
        else:
            assert unstable == 1800 and not np.isfinite(size[-1]) or size[-1] > 1e100


def test_a_loop_growing_from_the_start_keeps_its_gain_never_K0():
    """No gain was ever measured not to grow: the trip keeps the gain (code 2) rather than return to K0,
    which is not known to contract."""
    norms = 1.2 ** np.arange(60)
    codes, applied, rec = _run(norms, np.full(60, 3.0))
    assert (codes == 2).any() and not (codes == 1).any()
    assert (applied == 3.0).all()
    assert rec["certified"] == 0 and rec["unsafe_trips"] == (codes == 2).sum()


def test_a_trip_while_the_safe_gain_is_held_withdraws_it():
    """The environment changes under the safe gain: the state grows while it is held; the safe gain is
    withdrawn (the next trip keeps the gain instead of returning to it)."""
    norms = np.concatenate([0.9 ** np.arange(50), 0.9 ** 49 * 1.5 ** np.arange(1, 80)])
    codes, _, rec = _run(norms, np.where(np.arange(norms.size) < 50, 1.0, 2.0))
    trips = np.flatnonzero(codes > 0)
    assert codes[trips[0]] == 1 and (codes[trips[1:]] == 2).all() and len(trips) >= 2
    assert rec["safe"] == 0


def test_a_noise_driven_contracting_loop_seldom_trips():
    rng = np.random.default_rng(0)
    x, norms = 0.0, []
    for _ in range(20000):
        x = 0.9 * x + rng.standard_normal()
        norms.append(abs(x) + 1e-3)
    codes, _, rec = _run(norms, np.ones(len(norms)))
    assert (codes > 0).sum() <= 2e-3 * len(norms)
    assert rec["certified"] > 1000  # "not growing" holds about every other window


def test_off_by_default_for_lstdq_and_paper_on_for_self_tuning():
    assert not LSTDQCritic(2, 1).settings.fallback and not PaperCritic(2, 1).settings.fallback
    assert SelfTuningCritic(2, 1, 1).settings.fallback
    codes, applied, rec = _run(1.3 ** np.arange(40), np.full(40, 2.0), _settings(on=False))
    assert not codes.any() and (applied == 2.0).all() and rec["trips"] == 0


@pytest.mark.parametrize("value", [0.5, "yes"])
def test_the_option_is_checked(value):
    from toolkit.errors import InputError

    with pytest.raises(InputError, match="fallback"):
        LSTDQCritic(2, 1, fallback=value)


@pytest.mark.slow  # a 6000-step family task, its ground truth and lstdq's fused driver (cold: minutes)
def test_lstdq_with_the_fallback_leaves_a_destabilising_gain_on_a_family_task():
    """family1-task75 (a tuning family seed; two coupled axes, a step of the damping x0.69): lstdq keeps a
    destabilising gain it accepted at about step 1250 for 60 steps, until its watchdog (cost ratio 2417);
    with the fallback one trip returns it to a contracting gain: 23 unstable steps, cost ratio 3.58."""
    from toolkit.model.tasks import TaskFamily, draw_tasks
    from toolkit.study.checks import case_statistics
    from toolkit.study.run import run

    task = draw_tasks(TaskFamily(), 1, 76)[75]
    stats, diagnostics = {}, {}
    for on in (False, True):
        res = run(task.scenario(), "lstdq", seeds=[task.noise_seed], params={"fallback": on}, traces=False)
        stats[on], diagnostics[on] = case_statistics(res), res.diagnostics[0]
    assert stats[False]["unstable_all"] > 50 and stats[False]["cost_ratio"] > 1e3
    assert diagnostics[False]["watchdog_step"] is not None
    assert stats[True]["unstable_all"] < 30 and stats[True]["cost_ratio"] < 5.0  # measured 23 and 3.58
    assert diagnostics[True]["fallback_trips"] >= 1 and diagnostics[True]["watchdog_step"] is None

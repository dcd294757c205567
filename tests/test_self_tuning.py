"""The self-tuning critic: only S1/R1 matters (a scaled problem gives the same gains), its fallback
(the guard's, tests/test_fallback.py) fires on a destabilising gain and returns to the last contracting
one, its change test's false-alarm rate on a stationary residual is the rate it was set to, and its
memory is in samples, whatever the regressor's size."""

from dataclasses import replace

import numpy as np
import pytest
from numba import njit

from toolkit.critics import registry
from toolkit.critics.self_tuning import TRACK, SelfTuningCritic
from toolkit.critics.self_tuning_checks import average_run_length, cusum_step, cusum_threshold
from toolkit.errors import InputError
from toolkit.model.tasks import TaskFamily, draw_tasks
from toolkit.study.checks import case_statistics
from toolkit.study.run import run


@njit
def _cusum_alarms(rn2, track, se):
    alarms = 0
    for v in rn2:
        if cusum_step(track[0], v, se):
            alarms += 1
    return alarms


def _track():
    track = np.zeros(1, dtype=TRACK)
    track["first_change"] = -1
    return track


def test_cusum_threshold_meets_its_run_length():
    for rate in (1e-2, 1e-4, 1e-6):
        h = cusum_threshold(rate, 1.0)
        assert average_run_length(h, 1.0) == pytest.approx(1.0 / rate, rel=1e-9)


@pytest.mark.parametrize("rate", [1e-2, 1e-3])
def test_change_test_false_alarm_rate_on_a_stationary_residual(rate):
    """Log-normal w res^2 (the test's own model) with no change: the alarms per sample are within a factor
    two of the chosen rate (Siegmund's approximation of ARL0 and a scale estimated online, not known)."""
    se = SelfTuningCritic(2, 1, 1, false_alarm=rate).settings
    count = 400_000
    rn2 = np.exp(np.random.default_rng(7).standard_normal(count) * 1.7 - 3.0)
    alarms = _cusum_alarms(rn2, _track(), se)
    expected = rate * count
    assert 0.5 * expected <= alarms <= 2.0 * expected, (alarms, expected)


def test_change_test_fires_on_a_jump_of_the_residual():
    se = SelfTuningCritic(2, 1, 1, false_alarm=1e-4).settings
    rng = np.random.default_rng(3)
    before = np.exp(rng.standard_normal(2000))
    after = 100.0 * np.exp(rng.standard_normal(20))
    track = _track()
    assert _cusum_alarms(before, track, se) <= 1
    assert _cusum_alarms(after, track, se) >= 1


def _task():
    return draw_tasks(TaskFamily(steps=1500, warmup=300), 3, 1)[0]  # a tuning family seed


def test_only_s1_over_r1_matters():
    """S, R and the prior H0 times 16 (exact in binary): the same gains, errors and cost ratio, since
    theta scales and every decision is a ratio. With the default prior H0 = I, which does not scale
    with the weights (its pull is the Tikhonov term and the first 2p samples), S and R times 10 move
    the K1 error a little: this task has two coupled axes (p = 21), and with the memory of 21 samples
    the K1 median moved by 2.3e-3 of itself, the K1 p95 by 3e-9, the cost ratio by 1e-6 (at a memory
    of 6 samples: 5e-5) with ``reg_drift`` 5.912e-4. With 1e-6 (section 12 of the study) the prior
    weighs more against the drift model's less regularised theta1: the K1 median moved by 1.03e-2 of
    itself, so the bound is 2e-2 (the exact invariance, H0 scaled too, holds to 1e-9)."""
    task = _task()
    sc = task.scenario()
    d = sc.problem.l + sc.problem.m
    base = case_statistics(run(sc, "self-tuning", seeds=[task.noise_seed], traces=False))
    for factor, params, rel in ((16.0, {"H0": 16.0 * np.eye(d)}, 1e-9), (10.0, {}, 2e-2)):
        scaled = replace(task, S1=factor * task.S1, R1=factor * task.R1).scenario()
        b = case_statistics(run(scaled, "self-tuning", seeds=[task.noise_seed], params=params, traces=False))
        for key in ("K1_median", "K1_p95", "cost_ratio"):
            assert b[key] == pytest.approx(base[key], rel=rel, abs=1e-12), (factor, key)


def test_fallback_returns_to_the_contracting_gain():
    """A frozen scalar loop whose critic is handed a destabilising gain: the measured state grows
    geometrically, the critic trips and applies its contracting gain again (no watchdog trip)."""
    critic = SelfTuningCritic(2, 1, 1, watchdog=1e9)
    A = np.array([[0.95, 0.0], [0.0, 0.99]])
    B = np.array([[0.5], [0.0]])
    S = np.array([[1.0, -1.0], [-1.0, 1.0]])
    R = np.array([[0.2]])
    bad = np.array([[-1.0, 0.0]])  # A - B K = 1.45 on x: unstable
    rng = np.random.default_rng(1)
    eta = np.array([1.0, 0.5])
    tripped_at = None
    for k in range(400):
        if k == 200:
            critic.state.K[0] = bad
        f = -critic.gain(k)[0] @ eta + 0.01 * rng.standard_normal(1)
        nxt = A @ eta + B @ f
        g = eta @ S @ eta + f @ R @ f
        critic.observe(k, eta[None], f[None], np.array([g]), nxt[None], True)
        if tripped_at is None and critic.diagnostics()[0]["fallback_trips"] > 0:
            tripped_at = k
        eta = nxt
    assert tripped_at is not None and 200 < tripped_at < 230
    assert abs(eta[0]) < 1e3  # the state came back: the loop contracts again
    assert critic.diagnostics()[0]["watchdog_step"] is None


def test_settings_are_checked():
    with pytest.raises(InputError, match="memory"):
        SelfTuningCritic(2, 1, 1, memory=1.8)  # fewer than 2 samples
    with pytest.raises(InputError, match="false_alarm"):
        SelfTuningCritic(2, 1, 1, false_alarm=0.0)
    assert "self-tuning" in registry.names("critic")


def test_memory_is_in_samples():
    """One axis (l = 2, m = 1: p = 6) and two coupled axes (l = 4, m = 2: p = 21): the same memory of 6
    samples (docs/studies/self-tuning.md, section 17); the frozen model's p and the drift model's 2p
    unknowns still decide when the first gain comes and when theta1 is estimated."""
    for l, m, n, p in ((2, 1, 1, 6), (4, 2, 2, 21)):
        se = SelfTuningCritic(l, m, n).settings
        assert se.forgetting == pytest.approx(1.0 - 1.0 / 6.0) and se.fallback_hold == 6
        assert SelfTuningCritic(l, m, n, memory=25.0).settings.forgetting == pytest.approx(0.96)
        assert (se.first_improve, se.drift_from) == (p, 2 * p)  # the frozen model until 2p samples
        assert SelfTuningCritic(l, m, n, frozen_start=False).settings.first_improve == 2 * p


def _first_gain_step(critic, steps=40):
    """The sample at which a scalar loop's critic first moves its gain off K0 (l = 2, n = 1, m = 1)."""
    A = np.array([[0.95, 0.0], [0.0, 0.99]])
    B = np.array([[-0.1], [0.0]])
    S = np.array([[1.0, -1.0], [-1.0, 1.0]])
    R = np.array([[0.2]])
    rng = np.random.default_rng(3)
    eta = np.array([0.4, 0.4])
    K0 = critic.gain(0)[0].copy()
    for k in range(steps):
        f = -critic.gain(k)[0] @ eta + 0.02 * rng.standard_normal(1)
        nxt = A @ eta + B @ f
        critic.observe(k, eta[None], f[None], np.array([eta @ S @ eta + f @ R @ f]), nxt[None], True)
        if not np.array_equal(critic.gain(k + 1)[0], K0):
            return k + 1
        eta = nxt
    return None


def test_the_first_gain_comes_after_p_samples():
    """p = 6 unknowns of the frozen Q-function: the first gain step after 6 samples (theta1 held at 0
    until the drift model's 2p = 12 unknowns have samples), not after 12 as with ``frozen_start=False``.
    A learner that starts from K0 pays every step it waits (docs/studies/self-tuning.md, section 11). Here
    the estimate of exactly 6 samples fails Lemma 2 and is refused (at step 5, the sixth sample); the
    seventh gives the first gain."""
    frozen = SelfTuningCritic(2, 1, 1)
    assert _first_gain_step(frozen) == 7 and frozen.diagnostics()[0]["first_rejection_step"] == 5
    assert _first_gain_step(SelfTuningCritic(2, 1, 1, frozen_start=False)) >= 12  # no gain before 2p samples


def test_discounted_evaluation_recovers_a_loop_no_known_gain_contracts():
    """family12-task30 (tuning family): the damping falls to 0.30 of itself at step 3326 and the learnt
    gain over-drives the new contact (a - b K1 = -2.1). Every gain known to contract was measured before
    the change, so the fallback has none; the Q-function of the present gain does not exist (its loop
    grows), the estimated H is indefinite and every gain step is refused. Without the discount the loop
    grows until the watchdog applies K0 (53 unstable steps at section 11 of the study, 17 at section 13);
    evaluating the gain discounted by the measured growth finds a gain that contracts again (33 and 10
    unstable steps), and no watchdog trips."""
    task = draw_tasks(TaskFamily(), 12, 31)[30]
    sc = task.scenario()
    plain = run(sc, "self-tuning", seeds=[task.noise_seed], params={"discount": False}, traces=False)
    assert plain.diagnostics[0]["watchdog_step"] is not None
    annealed = run(sc, "self-tuning", seeds=[task.noise_seed], traces=False)
    d = annealed.diagnostics[0]
    assert d["watchdog_step"] is None and d["discounted_steps"] > 0
    assert case_statistics(annealed)["K1_p95"] <= 0.05 < case_statistics(plain)["K1_p95"]


def test_lemma2_where_h_is_determined_by_hand():
    """Closed forms (l = 2, n = 1, m = 1; z = [x, p, f]): H with a negative p-p entry is indefinite, yet
    its [x; f] block [[2, 1], [1, 2]] is positive definite, and so is H on the directions the data
    excite when they never excite p; once p is excited the negative entry is seen."""
    from toolkit.critics.self_tuning_checks import excited_basis, excited_definite, regulator_definite

    H = np.array([[2.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 2.0]])
    work = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    assert regulator_definite(H, 2, 1, work[0], work[1])
    assert not regulator_definite(np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 0.0], [2.0, 0.0, 1.0]]), 2, 1, *work[:2])
    no_p = np.diag([1.0, 1e-9, 1.0])  # x and f excited, p at 1e-9 of them
    assert excited_basis(no_p, 1e-4, work[2]) == 2
    assert excited_definite(H, work[2], 2, work[0], work[1])
    assert excited_basis(np.diag([1.0, 0.5, 1.0]), 1e-4, work[2]) == 3
    assert not excited_definite(H, work[2], 3, work[0], work[1])


def test_two_coupled_axes_learn_where_the_whole_h_is_indefinite():
    """A two-axis task of the tuning family (family5-task15, two_axis_fraction 1): the whole estimated H
    is indefinite on nearly every step (its p rows, which the decaying reference leaves unexcited), so
    asking Lemma 2 of all of H (h_test 0, the guard's full test) refuses every gain step: K stays K0 and
    its K1 error is 100 %. Asking it of the [x; f] block and of the excited directions (the default)
    learns the gain: K1 median 0.48 %, cost ratio 1.012 when written; the gates are the family's."""
    task = draw_tasks(TaskFamily(two_axis_fraction=1.0), 5, 16)[15]
    sc = task.scenario()
    full = run(sc, "self-tuning", seeds=[task.noise_seed], params={"h_test": 0}, traces=False)
    assert case_statistics(full)["K1_median"] == pytest.approx(1.0)
    assert full.diagnostics[0]["rejected_updates"] > 5000
    learnt = run(sc, "self-tuning", seeds=[task.noise_seed], traces=False)
    stats = case_statistics(learnt)
    assert stats["K1_median"] <= 0.01 and stats["K1_p95"] <= 0.05 and stats["cost_ratio"] <= 1.05, stats
    assert learnt.diagnostics[0]["h_test"] == "regulator-excited"


def test_the_model_that_predicts_better_drives_the_gain():
    """Prequential selection between the drift model and the frozen one (docs/studies/self-tuning.md,
    section 15). On (53) at R1 = 0.01 (seed 1027, a tuning seed), whose environment varies slowly, the drift
    model's p extra unknowns over a window of 6 samples only add noise: following it always overshoots to a
    gain 31 % off at step 12, every later step fails Lemma 2 for 120 steps, and the worst 5 % of the steps are
    30 % off (with ``withdraw`` off: the withdrawal of the refused gain, section 18, rescues that run too). The
    frozen model predicts the samples better there and drives most steps; on a tuning task whose damping
    varies with a period of 1 679 steps the drift model does."""
    from toolkit.model.scenarios import build_scenario
    from toolkit.study.verify import CASES

    case = CASES["paper_S1-1_R1-0.01"]
    sc = build_scenario(case.scenario, S1=case.S1, R1=case.R1)
    always = run(sc, "self-tuning", seeds=[1027], params={"select": False, "withdraw": False}, traces=False)
    chosen = run(sc, "self-tuning", seeds=[1027], traces=False)
    assert case_statistics(always)["K1_p95"] > 0.2
    assert case_statistics(chosen)["K1_p95"] <= 0.05
    assert always.diagnostics[0]["drift_model_steps"] > 0.9 * sc.steps
    assert chosen.diagnostics[0]["drift_model_steps"] < 0.5 * sc.steps
    task = draw_tasks(TaskFamily(), 13, 61)[60]
    fast = run(task.scenario(), "self-tuning", seeds=[task.noise_seed], traces=False)
    assert fast.diagnostics[0]["drift_model_steps"] > 0.9 * task.scenario().steps


def test_h_test_is_checked():
    with pytest.raises(InputError, match="h_test"):
        SelfTuningCritic(2, 1, 1, h_test=5)
    assert SelfTuningCritic(2, 1, 1, require_h_pd=False).settings.h_test == 1  # H_ff only, as the guard's option
    assert not SelfTuningCritic(2, 1, 1).settings.require_h_pd  # the guard leaves the test to h_test


def test_a_gain_the_data_refuse_is_withdrawn():
    """Tuning task family12-task86 (one axis): the first gain step, from 7 samples, has the wrong sign. The
    loop then diverges by under 1 % a step, too slowly for the growth monitor, and ``h_test`` refuses every
    later step. With the option ``withdraw`` the gain returns to the one the guard certified, after a memory
    of refused steps (docs/studies/self-tuning.md, section 18): 94 unstable steps and a cost ratio of 1.41
    without it, 6 and 1.014 with it."""
    task = draw_tasks(TaskFamily(), 12, 87)[86]  # a tuning family seed
    sc = task.scenario()
    on = run(sc, "self-tuning", seeds=[task.noise_seed], params={"withdraw": True}, traces=False)
    off = run(sc, "self-tuning", seeds=[task.noise_seed], traces=False)  # the default: off
    s_on, s_off = case_statistics(on), case_statistics(off)
    assert on.diagnostics[0]["gains_withdrawn"] >= 1 and off.diagnostics[0]["gains_withdrawn"] == 0
    assert s_off["unstable_all"] > 20 and s_on["unstable_all"] <= 20
    assert s_on["cost_ratio"] < 1.05 < s_off["cost_ratio"]

"""The task family (toolkit/model/tasks.py), ``occ bench generalise`` and the family case of ``occ verify``
(issue 20: learn on tasks nobody tuned for)."""

from dataclasses import replace

import numpy as np
import pytest

from toolkit.cli import main
from toolkit.errors import InputError
from toolkit.model.environment import paper_profile
from toolkit.model.tasks import NOISE_SEED_BASE, TaskFamily, draw_task, draw_tasks, with_options
from toolkit.study import generalise as gen
from toolkit.study.run import run
from toolkit.study.verify import CASES, Case, load_cases, verify_case

SMALL = TaskFamily(steps=600, warmup=100)
"""Short tasks for the runs of these tests (the default is 6000 steps)."""


def test_paper_profile_53_is_a_member_of_the_family():
    """d0 = 0.11, a = 1/1.1, T = 2 pi / 5e-4, no drift/step/ramp, s = g = 1 gives (53) exactly."""
    t = replace(draw_task(TaskFamily(), 100, 0), n=1, period=(2 * np.pi / 5e-4,), amplitude=(1 / 1.1,), phase=(0.0,),
                drift=(0.0,), stiffness=(1.0,), force_gain=(1.0,), step_at=None, step_factor=1.0, ramp_start=None,
                ramp_factor=1.0, p0=(0.4,))
    env, paper = t.environment(), paper_profile(6000)
    np.testing.assert_allclose(env.Ae, paper.Ae, rtol=0, atol=1e-15)
    np.testing.assert_allclose(env.Be, paper.Be, rtol=0, atol=1e-15)


def test_a_task_is_a_function_of_family_seed_and_index_only():
    np.random.seed(1)
    a = draw_task(TaskFamily(), 123, 7)
    np.random.seed(2)  # the global generator plays no part
    draw_task(TaskFamily(), 123, 6)  # nor the other tasks drawn before
    b = draw_task(TaskFamily(), 123, 7)
    assert a.record() == b.record()
    np.testing.assert_array_equal(a.environment().Ae, b.environment().Ae)
    assert draw_task(TaskFamily(), 124, 7).record() != a.record()
    assert draw_task(TaskFamily(), 123, 8).record() != a.record()


def test_the_draws_cover_the_ranges_and_keep_the_contact_passive():
    fam = TaskFamily()
    tasks = draw_tasks(fam, 100, 300)
    flat = lambda key: np.concatenate([np.atleast_1d(getattr(t, key)) for t in tasks])  # noqa: E731
    for key in ("period", "amplitude", "drift", "stiffness", "force_gain"):
        v, (low, high) = flat(key), getattr(fam, key)
        assert low <= v.min() and v.max() <= high
        assert v.min() < low + 0.1 * (high - low) and v.max() > high - 0.1 * (high - low)  # the ends are reached
    for key in ("S1", "R1"):
        v, (low, high) = flat(key), getattr(fam, key)
        assert low <= v.min() < low * 1.3 and high / 1.3 < v.max() <= high  # log-uniform: both ends reached
    steps = [t for t in tasks if t.step_at is not None]
    assert 0.4 < len(steps) / len(tasks) < 0.6  # step_probability 0.5
    assert all(0.3 <= t.step_factor <= 3 for t in steps) and min(t.step_factor for t in steps) < 0.4
    assert all(t.step_factor == 1.0 for t in tasks if t.step_at is None)
    assert 0.15 < np.mean([t.ramp_start is not None for t in tasks]) < 0.35  # ramp_probability 0.25
    two = [t for t in tasks if t.n == 2]
    assert 0.15 < len(two) / len(tasks) < 0.35 and all(t.coupling != 0 for t in two)
    for t in tasks[:40]:
        eig = np.linalg.eigvals(t.environment().Ae)
        assert np.all(np.abs(eig.imag) < 1e-12) and eig.real.min() >= fam.ae_floor and eig.real.max() < 1.0
    assert {t.noise_seed for t in tasks} >= {t.noise_seed for t in tasks[:2]} and min(t.noise_seed for t in tasks) >= NOISE_SEED_BASE


def test_a_two_axis_task_has_coupled_axes():
    t = next(t for t in draw_tasks(TaskFamily(), 100, 40) if t.n == 2)
    env = t.environment()
    assert env.Ae.shape == (6000, 2, 2) and env.Be.shape == (6000, 2, 2)
    assert np.all(np.abs(env.Ae[:, 0, 1]) > 0) and np.all(np.abs(env.Be[:, 0, 1]) > 0)


@pytest.mark.parametrize("options, name", [
    ({"steps": 1}, "steps"), ({"warmup": 600}, "warmup"), ({"two_axis_fraction": 1.5}, "two_axis_fraction"),
    ({"period": (0.0, 10.0)}, "period"), ({"amplitude": (0.5, 1.0)}, "amplitude"), ({"R1": (1.0, 0.1)}, "R1"),
    ({"coupling": (-1.0, 0.5)}, "coupling"), ({"S1": "big"}, "S1"), ({"ae_floor": 1.0}, "ae_floor"),
    ({"step_at": (0.2, 1.5)}, "step_at"), ({"ramp_length": (0.5, 100)}, "ramp_length"),
])
def test_bad_family_parameters_are_refused_by_name(options, name):
    with pytest.raises(InputError, match=f"TaskFamily.{name}"):
        TaskFamily(**{"steps": 1000, **options} if name != "steps" else options)


def test_bad_seeds_and_unknown_options_are_refused():
    with pytest.raises(InputError, match="family_seed"):
        draw_task(TaskFamily(), -1, 0)
    with pytest.raises(InputError, match="index"):
        draw_task(TaskFamily(), 100, 1.5)
    with pytest.raises(InputError, match="unknown parameters.*noise_level"):
        with_options(noise_level=2)
    with pytest.raises(InputError, match="ae_floor"):  # a family with no passive contact left says so
        draw_task(TaskFamily(stiffness=(50.0, 60.0), max_draws=3), 100, 0)


@pytest.mark.parametrize("n", [1, 2])
def test_the_lqr_method_runs_a_task_at_the_optimum(n):
    task = next(t for t in draw_tasks(SMALL, 100, 30) if t.n == n)
    res = run(task.scenario(), "lqr", seeds=[task.noise_seed], noise=0.0, traces=False)
    m = res.metrics[0]
    assert m["K1_relerr_median"] == 0.0 and m["unstable_steps"] == 0
    assert m["cost_ratio"] == pytest.approx(1.0, rel=1e-9)  # the noise-free optimum is what it measures against


def test_wilson_interval_closed_forms():
    assert gen.wilson_interval(0, 10)[0] == 0.0 and gen.wilson_interval(10, 10)[1] == 1.0
    low, high = gen.wilson_interval(5, 10)  # symmetric around 1/2: 0.5 -+ z sqrt(0.25/10 + z^2/400) / (1 + z^2/10)
    z = gen.WILSON_Z
    half = z * np.sqrt(0.025 + z * z / 400) / (1 + z * z / 10)
    assert low == pytest.approx(0.5 - half) and high == pytest.approx(0.5 + half)
    with pytest.raises(InputError, match="passed"):
        gen.wilson_interval(11, 10)


def test_family_seeds_are_kept_apart_by_rule():
    assert gen.check_family_seed(100, "evaluate") == 100 and gen.check_family_seed(3, "tune") == 3
    with pytest.raises(InputError, match="tuning family seeds"):
        gen.check_family_seed(3, "evaluate")
    with pytest.raises(InputError, match="kept for judging"):
        gen.check_family_seed(100, "tune")


def test_a_family_case_on_a_tuning_family_seed_is_refused(tmp_path):
    path = tmp_path / "cases.toml"
    path.write_text('[[case]]\nname = "f"\nscenario = "family"\nfamily_seed = 5\ntasks = 3\nseeds = 1\n'
                    'tolerances = {fail_fraction = 1.0}\n')
    with pytest.raises(InputError, match="case 'f'.*tuning family seeds"):
        load_cases(path)
    with pytest.raises(InputError, match="tuning family seeds"):
        verify_case(Case("g", scenario="family", family_seed=42, tasks=2, seeds=1))
    family = [c for c in CASES.values() if c.scenario == "family"]
    assert family and all(c.family_seed not in gen.TUNING_FAMILY_SEEDS for c in family)


def test_parse_method_and_family_options():
    c = gen.parse_method("indirect:noise=0.0053,forgetting=0.5")
    assert (c.method, c.noise, c.params) == ("indirect", 0.0053, {"forgetting": 0.5})
    with pytest.raises(InputError, match="method"):
        gen.parse_method("nonsense")
    with pytest.raises(InputError, match="KEY=NUMBER"):
        gen.parse_method("lstdq:forgetting")
    assert gen.parse_method("lstdq:fallback=true").params == {"fallback": True}  # a flag of the method
    with pytest.raises(InputError, match="KEY=NUMBER"):
        gen.parse_method("lstdq:noise=true")
    assert gen.parse_family_options(["steps=600", "R1=[0.1, 1]"]) == {"steps": 600, "R1": (0.1, 1)}


def test_generalise_runs_on_three_tiny_tasks(tmp_path, capsys):
    """The command end to end: the pass fraction with its interval, the files and the three figures."""
    code = main(["bench", "generalise", "--tasks", "3", "--family-seed", "100", "--method", "lqr:noise=0",
                 "--method", "time-invariant:noise=0", "--family-option", "steps=400", "--family-option", "warmup=50",
                 "--regret-seeds", "4", "--out", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0
    assert "lqr:noise=0: 3 / 3 tasks pass (100 %; 95 % Wilson interval 43.9 %-100 %)" in out
    assert "median cost ratio 1" in out and "worst task family100-task" in out
    for name in ("tasks.csv", "summary.json", "pass_fail.png", "cost_ratio_cdf.png", "regret.png"):
        assert (tmp_path / name).stat().st_size > 0
    rows = (tmp_path / "tasks.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 3  # header, then each method on each task

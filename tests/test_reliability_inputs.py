"""Issue 12, classes A and F: every value from outside is checked where it enters (a valid result, or
an InputError / exit 2 naming the argument; never a traceback, never NaN in an output file), and
objects own their data.

The property-based tests use hypothesis with ``derandomize=True`` (the same examples on every run, so
CI is repeatable), no example database, and bounded ``max_examples``; runs are a few steps long.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from toolkit.cli import main
from toolkit.errors import InputError

SETTINGS = dict(derandomize=True, database=None, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

# the names an error message may cite (options, fields, matrices, files); a message naming none fails
ARGUMENT_NAMES = ("--steps", "steps", "--seed", "seed", "--seeds", "--noise", "noise", "--forgetting", "forgetting",
                  "--rho0", "rho0", "--rho1", "rho1", "--param", "--warmup", "warmup", "--retrigger", "retrigger",
                  "--sample-time", "sample_time", "--out", "S1", "R1", "x0", "p0", "U", "G", "Ae", "Be",
                  "env-file", "--env-file", "--method", "method", "--case", "--case-file", "--scenario",
                  "--workers", "--config", "grid", "block", "params", "reg", "max_gain_step", "gain_limit",
                  "watchdog", "H0", "argument", "--batch", "which", "(U, G)", "scenario")


def _occ(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue()


def _no_nan_in(folder: Path) -> None:
    for file in folder.rglob("*"):
        if file.suffix in (".csv", ".json"):
            tokens = file.read_text().replace(",", " ").replace('"', " ").split()
            assert "nan" not in tokens and "NaN" not in tokens, f"NaN in {file}"


def _check_outcome(code: int, err: str, out: Path | None = None) -> None:
    """The property: exit 0 (a complete set without NaN), 2 (a message naming an argument) or 3 (a
    diverged run, its summary marked so); never 1 and never a traceback."""
    assert "Traceback" not in err, err
    assert code in (0, 2, 3), (code, err)
    if code == 2:
        assert "error" in err and any(name in err for name in ARGUMENT_NAMES), err
    if out is not None and out.exists():
        _no_nan_in(out)
        status = json.loads((out / "summary.json").read_text())["status"]
        assert status == {0: "complete", 3: "diverged", 2: "failed"}[code] or (code == 2 and status), status


# --------------------------------------------------------------------------------------------------
# the examples

def test_S1_zero_is_refused_naming_S1(tmp_path):
    """Was: exit 0 with frozen_subopt = nan on every row (the optimum J(K_dare) = 0 makes it 0/0)."""
    code, err = _occ(["simulate", "--method", "lqr", "--S1", "0", "--steps", "50", "--out", str(tmp_path / "o"),
                      "--no-progress"])
    assert code == 2 and "S1" in err and "0/0" in err
    assert not (tmp_path / "o").exists()


def test_S1_zero_matrix_is_refused_but_a_singular_nonzero_one_runs(tmp_path):
    env = tmp_path / "e.csv"
    env.write_text("Ae_1_1,Ae_1_2,Ae_2_1,Ae_2_2,Be_1_1,Be_2_1\n" + "0.9,0,0,0.8,-0.1,-0.2\n" * 8)
    base = ["simulate", "--method", "lqr", "--env-file", str(env), "--x0", "[0.4, 0.4]", "--p0", "[0.4]",
            "--G", "[[1], [1]]", "--no-progress"]
    code, err = _occ(base + ["--S1", "[[0, 0], [0, 0]]", "--out", str(tmp_path / "a")])
    assert code == 2 and "S1" in err
    code, err = _occ(base + ["--S1", "[[1, 0], [0, 0]]", "--out", str(tmp_path / "b")])
    assert code == 0, err
    _no_nan_in(tmp_path / "b")


def test_Be_zero_at_a_step_is_refused_naming_Be(tmp_path):
    env = tmp_path / "e.csv"
    env.write_text("Ae,Be\n0.9,-0.1\n0.9,0\n0.9,-0.1\n")
    code, err = _occ(["simulate", "--method", "lqr", "--env-file", str(env), "--out", str(tmp_path / "o"),
                      "--no-progress"])
    assert code == 2 and "Be" in err and "the first 1" in err


def test_verify_seeds_zero_is_refused():
    """Was: ``occ verify --seeds 0`` ran each case's 20 seeds and exited 0."""
    code, err = _occ(["verify", "--seeds", "0"])
    assert code == 2 and "--seeds" in err


def test_param_noise_is_refused_also_empty():
    for value in ("noise=0.5", "noise=", " noise =1"):
        code, err = _occ(["simulate", "--param", value, "--steps", "5", "--out", "/nonexistent/never"])
        assert code == 2 and "noise" in err and "--noise" in err, (value, err)


def test_steps_beside_an_env_file_is_refused(tmp_path):
    """Was: --steps silently ignored (the file's rows set the steps)."""
    env = tmp_path / "e.csv"
    env.write_text("Ae,Be\n" + "0.96,-0.09\n" * 30)
    code, err = _occ(["simulate", "--method", "lqr", "--env-file", str(env), "--steps", "10",
                      "--out", str(tmp_path / "o"), "--no-progress"])
    assert code == 2 and "steps" in err and "30 rows" in err
    code, err = _occ(["simulate", "--method", "lqr", "--env-file", str(env), "--steps", "30",
                      "--out", str(tmp_path / "o"), "--no-progress"])
    assert code == 0, err


def test_sweep_grid_steps_beside_env_is_refused(tmp_path):
    """Was: steps = [10, 20] beside env = ["e.csv"] ran the file's 100 rows twice, labelled 10 and 20."""
    (tmp_path / "e.csv").write_text("Ae,Be\n" + "0.96,-0.09\n" * 100)
    (tmp_path / "s.toml").write_text('scenario = "paper"\nmethod = "lqr"\nseeds = 1\n'
                                     '[grid]\nsteps = [10, 20]\nenv = ["e.csv"]\n')
    code, err = _occ(["sweep", "--config", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--workers", "1",
                      "--no-progress", "--no-figures"])
    assert code == 2 and "steps" in err and "env" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args, name", [
    (["--seed", "-1"], "--seed"),
    (["--p0", '"abc"'], "p0"),
    (["--x0", "true"], "x0"),
    (["--S1", "[]"], "S1"),
    (["--R1", '{"a": 1}'], "R1"),
    (["--U", "[[0.9], [0.5, 1]]"], "U"),
])
def test_more_bad_simulate_values_exit_2_naming_them(tmp_path, args, name):
    code, err = _occ(["simulate", "--method", "lqr", "--steps", "5", *args, "--out", str(tmp_path / "o"),
                      "--no-progress"])
    assert code == 2 and name in err and "Traceback" not in err, err


@pytest.mark.parametrize("content, needle", [
    ('[[case]]\nname = "a"\nparams = 3\n', "params"),
    ('[[case]]\nname = "a"\ntolerances = 3\n', "tolerances"),
    ('[[case]]\nname = "a"\ntolerances = {K1_median = -1}\n', "K1_median"),
    ('[[case]]\nname = "a"\n[[case]]\nname = "a"\n', "twice"),
    ('[[case]]\nname = 3\n', "name"),
])
def test_bad_case_file_fields_exit_2(tmp_path, content, needle):
    f = tmp_path / "c.toml"
    f.write_text(content)
    code, err = _occ(["verify", "--case-file", str(f)])
    assert code == 2 and needle in err, err


@pytest.mark.parametrize("content, needle", [
    ("Ae,Be,Ae\n0.9,-0.1,0.8\n", "more than once"),
    ("Ae,Be\n0.9,-0.1,5\n", "row 2"),
    ("Ae_0_1,Be_1_1\n0.9,-0.1\n", "from 1"),
])
def test_more_bad_env_files_exit_2(tmp_path, content, needle):
    env = tmp_path / "e.csv"
    env.write_text(content)
    code, err = _occ(["simulate", "--env-file", str(env), "--out", str(tmp_path / "o"), "--no-progress"])
    assert code == 2 and needle in err, err


# --------------------------------------------------------------------------------------------------
# generated argument lists, per subcommand

_number_text = st.one_of(st.sampled_from(["0", "-1", "1", "0.2", "1e300", "nan", "inf", "-inf", "true", '"x"',
                                          "[]", "[[1, 0], [0, 2]]", "[[1, 2], [3, 4]]", "[1, 2]", "{}", "abc", ""]),
                         st.floats(-3, 3, allow_nan=False).map(repr), st.integers(-3, 40).map(str))

_simulate_option = st.one_of(
    st.tuples(st.just("--steps"), st.integers(-2, 25).map(str)),
    st.tuples(st.just("--seed"), st.sampled_from(["-1", "0", "3", "x", "1.5"])),
    st.tuples(st.sampled_from(["--S1", "--R1", "--x0", "--p0", "--U", "--G"]), _number_text),
    st.tuples(st.sampled_from(["--noise", "--forgetting", "--rho0", "--rho1", "--sample-time"]), _number_text),
    st.tuples(st.sampled_from(["--warmup", "--retrigger"]), st.integers(-2, 30).map(str)),
    st.tuples(st.just("--param"), st.sampled_from(["reg=1e-6", "reg=-1", "reg=nan", "reg=NaN", "reg", "=1",
                                                   "bogus=1", "max_gain_step=0", "noise=1", "H0=[[1]]",
                                                   "watchdog=1e3", "gain_limit=true", "forgetting=2"])),
    st.tuples(st.just("--scenario"), st.sampled_from(["paper", "episodic", "nope"])),
)


@settings(max_examples=45, **SETTINGS)
@given(method=st.sampled_from(["critic", "lstdq", "paper", "lqr", "time-invariant", "indirect", "nope"]),
       options=st.lists(_simulate_option, max_size=4))
def test_generated_simulate_arguments(tmp_path_factory, method, options):
    out = tmp_path_factory.mktemp("sim") / "out"
    argv = ["simulate", "--method", method, "--out", str(out), "--no-progress"]
    for name, value in options:
        argv += [name, value]
    if not any(name == "--steps" for name, _ in options):
        argv += ["--steps", "8"]  # keep generated runs tiny (episodic would be 26000 steps)
    _check_outcome(*_occ(argv), out)


_verify_option = st.one_of(
    st.tuples(st.just("--seeds"), st.sampled_from(["-1", "0", "1", "x", "1.5"])),
    st.tuples(st.just("--case"), st.sampled_from(["paper_S1-1_R1-0.2", "bogus", "all"])),
    st.tuples(st.just("--method"), st.sampled_from(["lqr", "nope", "time-invariant"])),
    st.tuples(st.just("--param"), st.sampled_from(["reg=1", "bogus=1", "noise=1", "x"])),
)


@pytest.mark.slow  # 25 generated command lines, the valid ones a verify run each: about a minute warm
@settings(max_examples=25, **SETTINGS)
@given(options=st.lists(_verify_option, max_size=3))
def test_generated_verify_arguments(options):
    argv = ["verify"]
    for name, value in options:
        argv += [name, value]
    if not any(name == "--seeds" for name, _ in options):
        argv += ["--seeds", "1"]
    if not any(name == "--case" for name, _ in options):
        argv += ["--case", "bogus"]  # the valid runs are paper_S1-1_R1-0.2 only: a second each
    code, err = _occ(argv)
    assert "Traceback" not in err and code in (0, 1, 2), (code, err)  # 1: a tolerance failed (lqr may pass)
    if code == 2:
        assert any(name in err for name in ARGUMENT_NAMES), err


@settings(max_examples=15, **SETTINGS)
@given(seeds=st.sampled_from(["-1", "0", "1", "x"]), methods=st.lists(st.sampled_from(["lqr", "nope",
                                                                                       "time-invariant"]), max_size=2))
def test_generated_compare_arguments(seeds, methods):
    argv = ["compare", "--scenario", "paper", "--seeds", seeds]
    for m in methods:
        argv += ["--method", m]
    if not methods:
        argv += ["--method", "lqr"]
    code, err = _occ(argv)
    assert "Traceback" not in err and code in (0, 2), (code, err)
    assert (code == 0) == (seeds == "1" and "nope" not in methods), (code, err)


@settings(max_examples=15, **SETTINGS)
@given(which=st.sampled_from(["core", "longrun", "ensemble", "dimension", "nope"]),
       steps=st.sampled_from(["0", "-1", "x", "1.5"]), batch=st.sampled_from([None, "0", "-3"]))
def test_generated_bench_arguments_are_refused_before_any_work(which, steps, batch):
    """Only invalid values (a valid benchmark takes seconds to minutes): each is refused with exit 2."""
    argv = ["bench", which, "--steps", steps] + ([] if batch is None else ["--batch", batch])
    code, err = _occ(argv)
    assert code == 2 and "Traceback" not in err and any(n in err for n in ("--steps", "--batch", "argument")), err


@settings(max_examples=8, **SETTINGS)
@given(out_kind=st.sampled_from(["file", "foreign", "missing"]))
def test_generated_reproduce_outputs_are_refused_before_any_work(tmp_path_factory, out_kind):
    """Only invalid outputs (a valid reproduce takes a minute: tests/test_report.py runs it)."""
    root = tmp_path_factory.mktemp("rep")
    if out_kind == "file":
        (root / "o").write_text("x")
        argv = ["reproduce", "--out", str(root / "o"), "--no-progress"]
    elif out_kind == "foreign":
        (root / "o").mkdir()
        (root / "o" / "thesis.tex").write_text("mine")
        argv = ["reproduce", "--out", str(root / "o"), "--no-progress"]
    else:
        argv = ["reproduce", "--no-progress"]
    code, err = _occ(argv)
    assert code == 2 and "--out" in err and "Traceback" not in err, err
    if out_kind == "foreign":
        assert (root / "o" / "thesis.tex").read_text() == "mine"


_toml_value = st.one_of(st.integers(-2, 3), st.floats(-1, 2, allow_nan=False), st.booleans(),
                        st.sampled_from(['"paper"', '"x"', '"lqr"', '"critic"', '"nope"', "[]", "[1]", '["lqr"]',
                                         "[0.1, 0.1]", '["e.csv"]', '["missing.csv"]', "{a = 1}", "nan", "[[1]]"]))
_toml_key = st.sampled_from(["scenario", "method", "steps", "seeds", "block", "bogus"])
_grid_key = st.sampled_from(["noise", "forgetting", "env", "steps", "S1", "method", "reg", "bogus", "retrigger"])


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if not isinstance(v, str) else v


@settings(max_examples=30, **SETTINGS)
@given(top=st.dictionaries(_toml_key, _toml_value, max_size=3), grid=st.dictionaries(_grid_key, _toml_value,
                                                                                      max_size=2))
def test_generated_sweep_files(tmp_path_factory, top, grid):
    root = tmp_path_factory.mktemp("sweep")
    (root / "e.csv").write_text("Ae,Be\n" + "0.96,-0.09\n" * 6)
    top = {"scenario": '"paper"', "method": '"lqr"', "seeds": 1, "steps": 6, **top}
    lines = [f"{k} = {_toml(v)}" for k, v in top.items()]
    if isinstance(top.get("seeds"), int) and top["seeds"] > 2 or top.get("scenario") != '"paper"':
        lines = [ln for ln in lines if not ln.startswith(("seeds", "scenario"))] + ["seeds = 1",
                                                                                     'scenario = "paper"']
    lines.append("[grid]")
    lines += [f"{k} = {_toml(v)}" for k, v in grid.items()]
    (root / "s.toml").write_text("\n".join(lines) + "\n")
    out = root / "out"
    code, err = _occ(["sweep", "--config", str(root / "s.toml"), "--out", str(out), "--workers", "1",
                      "--no-progress", "--no-figures"])
    assert "Traceback" not in err and code in (0, 2), (code, err, lines)
    if code == 2:
        assert any(name in err for name in ARGUMENT_NAMES) or "s.toml" in err, err
    else:
        assert json.loads((out / "sweep.json").read_text())["status"] == "complete"


# --------------------------------------------------------------------------------------------------
# generated environment files

_cell = st.one_of(st.sampled_from(["0.9", "-0.1", "", "nan", "inf", "1e10", "abc", "0", " 0.5 ", "1e400"]),
                  st.floats(-2, 2, allow_nan=False, allow_infinity=False).map(repr))
_column = st.sampled_from(["Ae", "Be", "Ae_1_1", "Be_1_1", "Ae_1_2", "Ae_2_1", "Ae_2_2", "Be_2_1", "Be_1_2",
                           "Ae_0_1", "Ae_x_1", "x", " Ae", "Be "])


@settings(max_examples=60, **SETTINGS)
@given(header=st.lists(_column, min_size=1, max_size=6), rows=st.lists(st.lists(_cell, min_size=0, max_size=7),
                                                                       max_size=6))
def test_generated_env_files(tmp_path_factory, header, rows):
    from toolkit.model.environment import Environment, from_csv

    root = tmp_path_factory.mktemp("env")
    f = root / "e.csv"
    f.write_text(",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows))
    try:
        env = from_csv(f)
    except InputError as exc:
        assert "env-file" in str(exc)
    else:
        assert isinstance(env, Environment) and np.all(np.isfinite(env.Ae)) and np.all(np.isfinite(env.Be))
        assert env.steps == len(rows)
    out = root / "out"
    code, err = _occ(["simulate", "--method", "lqr", "--env-file", str(f), "--out", str(out), "--no-progress"])
    _check_outcome(code, err, out)


# --------------------------------------------------------------------------------------------------
# generated arrays for the Python constructors

_shape = st.lists(st.integers(0, 3), min_size=0, max_size=4).map(tuple)
_array = st.one_of(
    st.builds(lambda shape, fill: np.full(shape, fill), _shape,
              st.sampled_from([0.5, -0.1, 0.0, np.nan, np.inf, 1e308])),
    st.builds(lambda shape: np.ones(shape, dtype=int), _shape),
    st.builds(lambda shape: np.ones(shape, dtype=bool), _shape),
    st.sampled_from([None, "abc", [1, [2, 3]], {"a": 1}, 0.3, [[0.9]], [[1.0, 0.0], [0.0, 2.0]]]),
)


@settings(max_examples=120, **SETTINGS)
@given(a=_array, b=_array, c=_array)
def test_generated_arrays_for_the_constructors(a, b, c):
    from toolkit.critics.baselines import IndirectMethod
    from toolkit.critics.lstdq import LSTDQCritic
    from toolkit.critics.paper import PaperCritic
    from toolkit.model.augmented import Weights
    from toolkit.model.environment import Environment
    from toolkit.model.reference import Reference

    for build in (lambda: Environment(a, b), lambda: Reference(U=a, G=b, p0=c), lambda: Weights(S1=a, R1=b),
                  lambda: LSTDQCritic(2, 1, H0=a), lambda: PaperCritic(2, 1, H0=b)):
        try:
            obj = build()
        except InputError as exc:
            assert str(exc).split(":")[0].strip(), exc  # a message that starts with the argument's name
        else:
            for value in vars(obj).values():
                if isinstance(value, np.ndarray) and value.dtype.kind == "f":
                    assert np.all(np.isfinite(value))
    if isinstance(a, np.ndarray) and a.shape == (1, 1):
        IndirectMethod(1, 1, a, np.eye(2), np.eye(1))


# --------------------------------------------------------------------------------------------------
# F: objects own their data

def test_environment_copies_a_1d_input():
    """Was: Environment(a, b) kept a view of the caller's 1-D array; editing it put NaN past validation."""
    from toolkit.model.environment import Environment

    a, b = np.array([0.9, 0.8]), np.array([-0.1, -0.2])
    env = Environment(a, b)
    a[0] = np.nan
    assert np.all(np.isfinite(env.Ae)) and env.Ae[0, 0, 0] == 0.9


def test_environment_leaves_a_3d_input_writable():
    """Was: a 3-D input was kept as is and made read-only, in the caller's hands too."""
    from toolkit.model.environment import Environment

    a, b = np.full((3, 1, 1), 0.9), np.full((3, 1, 1), -0.1)
    env = Environment(a, b)
    assert a.flags.writeable and b.flags.writeable
    a[:] = 5.0
    assert np.all(env.Ae == 0.9) and not env.Ae.flags.writeable


def test_every_model_constructor_copies_what_it_keeps():
    from toolkit.critics.baselines import IndirectMethod, LQRMethod
    from toolkit.critics.lstdq import LSTDQCritic
    from toolkit.model.augmented import AugmentedProblem, Weights
    from toolkit.model.reference import Reference
    from toolkit.model.scenarios import build_scenario

    U, G, p0 = np.array([[0.99]]), np.array([[1.0]]), np.array([0.4])
    ref = Reference(U=U, G=G, p0=p0)
    S1, R1 = np.array([[1.0]]), np.array([[0.2]])
    w = Weights(S1=S1, R1=R1)
    A, B, S, R = np.ones((2, 2, 2)), np.ones((2, 2, 1)), np.eye(2), np.eye(1)
    pb = AugmentedProblem(A=A, B=B, S=S, R=R, n=1)
    x0 = np.array([0.4])
    sc = build_scenario("paper", steps=5, x0=x0, p0=p0)
    K = np.zeros((5, 1, 2))
    lqr = LQRMethod(K)
    H0 = np.eye(3)
    critic = LSTDQCritic(2, 1, H0=H0)
    Ui, Si, Ri = np.array([[0.99]]), np.eye(2), np.eye(1)
    ind = IndirectMethod(1, 1, Ui, Si, Ri)
    for arr in (U, G, p0, S1, R1, A, B, S, R, x0, K, H0, Ui, Si, Ri):
        assert arr.flags.writeable
        arr[...] = 7.0
    assert ref.U[0, 0] == 0.99 and ref.G[0, 0] == 1.0 and ref.p0[0] == 0.4
    assert w.S1[0, 0] == 1.0 and w.R1[0, 0] == 0.2
    assert pb.A[0, 0, 0] == 1.0 and pb.S[0, 1] == 0.0 and pb.R[0, 0] == 1.0
    assert sc.x0[0] == 0.4 and sc.ref.p0[0] == 0.4
    assert np.all(lqr.state.K == 0.0)
    assert np.allclose(critic.state.K, 0.0) and not np.any(critic.theta == 7.0)
    assert ind.U[0, 0] == 0.99 and ind.S[0, 0] == 1.0 and ind.R[0, 0] == 1.0


def test_no_nan_reaches_an_output_file_through_a_default_run(tmp_path):
    code, err = _occ(["simulate", "--steps", "20", "--out", str(tmp_path / "o"), "--no-progress"])
    assert code == 0, err
    _no_nan_in(tmp_path / "o")
    assert math.isfinite(json.loads((tmp_path / "o" / "summary.json").read_text())["cost"])

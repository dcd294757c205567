"""``occ simulate`` interpreted (no compile: the kernels as plain Python) gives the compiled run's numbers:
the same trace.csv, byte for byte, and the same summary.json but for the wall time."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

slow = pytest.mark.slow


def _occ(out, *args, engine=None, env=None):
    cmd = [sys.executable, "-m", "toolkit", "simulate", *args, "--out", str(out)]
    if engine:
        cmd += ["--engine", engine]
    full_env = {**os.environ, **(env or {})}
    full_env.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.run(cmd, capture_output=True, text=True, env=full_env, timeout=900)


def _summary(path):
    data = json.loads(path.read_text())
    data.pop("wall_s", None)
    for result in data.get("results", []):
        result.pop("wall_s", None)
    return data


def _same(tmp_path, *args):
    a, b = tmp_path / "interpreted", tmp_path / "compiled"
    ra = _occ(a, *args, engine="interpreted")
    rb = _occ(b, *args, "--no-progress", engine="compiled")
    assert ra.returncode == 0 and rb.returncode == 0, (ra.stderr, rb.stderr)
    assert "the kernels interpreted" in ra.stderr and "interpreted" not in rb.stderr
    assert (a / "trace.csv").read_bytes() == (b / "trace.csv").read_bytes()
    assert _summary(a / "summary.json") == _summary(b / "summary.json")


def test_the_default_critic_interpreted_equals_compiled(tmp_path):
    _same(tmp_path, "--scenario", "paper", "--method", "critic", "--steps", "120")


@slow
@pytest.mark.parametrize("method", ["lstdq", "paper", "indirect", "lqr", "time-invariant", "self-tuning"])
def test_every_method_interpreted_equals_compiled(tmp_path, method):
    _same(tmp_path, "--scenario", "episodic", "--method", method, "--steps", "400")


@slow
def test_the_robot_in_the_loop_interpreted_equals_compiled(tmp_path):
    _same(tmp_path, "--scenario", "paper", "--method", "critic", "--robot", "planar2", "--steps", "60")


def test_auto_interprets_a_short_run_and_compiles_a_long_one(tmp_path):
    short = _occ(tmp_path / "short", "--method", "lqr", "--steps", "50")
    assert short.returncode == 0, short.stderr
    assert "the kernels interpreted" in short.stderr
    env = _occ(tmp_path / "env", "--method", "lqr", "--steps", "50", env={"OCC_ENGINE": "compiled"})
    assert env.returncode == 0 and "interpreted" not in env.stderr, env.stderr


def test_a_bad_engine_is_refused_by_name(tmp_path):
    bad = _occ(tmp_path / "bad", "--steps", "50", env={"OCC_ENGINE": "fast"})
    assert bad.returncode == 2 and "OCC_ENGINE" in bad.stderr and "'fast'" in bad.stderr
    flag = _occ(tmp_path / "flag", "--steps", "50", engine="fast")
    assert flag.returncode == 2 and "--engine" in flag.stderr


@pytest.mark.skipif(__import__("toolkit.jit").jit.interpreted(), reason="nothing compiles")
def test_a_compile_says_what_it_compiles_and_how_long_it_took():
    import io

    from numba import njit

    from toolkit.study.compile_notice import compile_notice

    def slow_to_compile(x):
        return x + 1

    out = io.StringIO()
    with compile_notice(stream=out), __import__("unittest.mock").mock.patch(
            "toolkit.study.compile_notice.QUIET_S", 0.0):
        assert njit(slow_to_compile)(1) == 2
    text = out.getvalue()
    assert "compiling" in text and "slow_to_compile" in text and "compiled" in text and " s\n" in text
    quiet = io.StringIO()
    with compile_notice(stream=quiet):
        assert njit(slow_to_compile)(2) == 3  # a fraction of a second: no line
    assert quiet.getvalue() == ""


def test_no_record_field_is_shadowed_by_an_attribute_of_numpys_record():
    """Interpreted, a kernel reads ``rec.field`` from NumPy's record view, where an attribute of
    ``np.record`` (``base``, ``size``, ``shape``, ...) wins over a field of the same name."""
    import numpy as np

    from toolkit.critics import baselines, drift, guard, paper, self_tuning
    from toolkit.engine import score

    attributes = set(dir(np.record))
    for dtype in (guard.GUARD, drift.TRACK, paper.SCHEDULE, baselines.INDIRECT_TRACK, self_tuning.TRACK, score.SUMMARY):
        assert not set(dtype.names) & attributes, sorted(set(dtype.names) & attributes)
